"""Outputs and interrupts (issue "Hardening", points 3, 4 and the bad ``--out`` of 6).

* A command writes only into a new or empty folder or one designer wrote before (its
  manifest), refuses other folders naming the files in the way (exit 2, ``--force``), and
  replaces a single file only when designer generated it (the marker line).
* A bad ``--out`` is one line with exit 2 before any work.
* Every file is renamed into place whole: nothing half-written, no temporary file left.
* Ctrl-C stops a closed loop (also inside an Ipopt solve), saves the partial run and exits
  130 with one line; a second Ctrl-C exits at once.
* Ctrl-C during the C compile of ``jit`` stops the compiler and the command (130), also when
  the signal reaches the designer process alone.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from designer.cli import main
from designer.errors import OutputError
from designer.products._files import MANIFEST, MARKER, OutputFile, OutputFolder, atomic_write_text

SIM = ["simulate", "diffdrive", "--duration", "0.1", "--no-progress"]
SIM_FILES = {"result.npz", "result.csv", "states.png", "path.png", "value.png"}


def _leftovers(folder: Path) -> list[str]:
    """Temporary files or staging folders anywhere under ``folder`` (hidden ones included)."""
    return [str(p) for p in folder.rglob("*") if p.name.endswith(".tmp")]


def _manifest(folder: Path) -> set[str]:
    return set(json.loads((folder / MANIFEST).read_text())["files"])


def _no_work(monkeypatch, *modules: str) -> None:
    """Fail the test if a command starts designing: a bad --out must be refused first."""
    def work(*args, **kwargs):
        raise AssertionError("the design started before --out was checked")

    for name in modules:
        monkeypatch.setattr(f"designer.cli.{name}.make_design", work)
    monkeypatch.setattr("designer.paper.run_scenario", work)


# ------------------------------------------------------------------------------ folders
def test_a_new_and_an_empty_folder_are_written_with_a_manifest(tmp_path, capsys):
    new = tmp_path / "a" / "new"
    assert main([*SIM, "--out", str(new)]) == 3  # 0.1 s does not park it
    assert {p.name for p in new.iterdir()} == SIM_FILES | {MANIFEST}
    assert _manifest(new) == SIM_FILES
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main([*SIM, "--out", str(empty)]) == 3
    assert _manifest(empty) == SIM_FILES
    assert not _leftovers(tmp_path)
    assert "Traceback" not in capsys.readouterr().err


def test_foreign_files_are_refused_with_their_names(tmp_path, capsys, monkeypatch):
    _no_work(monkeypatch, "simulate", "design", "horizon", "proof")
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("my notes")
    (out / "result.csv").write_text("my,data\n")
    for command in (SIM, ["design", "diffdrive"], ["horizon", "diffdrive"], ["proof", "diffdrive"], ["paper"]):
        assert main([*command, "--out", str(out)]) == 2, command
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "Traceback" not in err
        assert "notes.txt" in err and "result.csv" in err and "--force" in err
    # nothing touched, nothing added
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt", "result.csv"]
    assert (out / "result.csv").read_text() == "my,data\n"


def test_force_writes_into_a_foreign_folder(tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("my notes")
    (out / "result.csv").write_text("my,data\n")
    assert main([*SIM, "--out", str(out), "--force"]) == 3
    assert (out / "notes.txt").read_text() == "my notes"  # other files stay
    assert (out / "result.csv").read_text().startswith("t,x,y")  # a file of the same name is replaced
    assert _manifest(out) == SIM_FILES  # the user's notes are not claimed
    assert not _leftovers(out)


def test_a_rerun_into_the_tools_own_folder_is_allowed(tmp_path, capsys):
    out = tmp_path / "run"
    assert main([*SIM, "--out", str(out)]) == 3
    (out / "notes.txt").write_text("beside the run")  # a file of another name is not in the way
    before = (out / "result.npz").stat().st_mtime_ns
    assert main([*SIM, "--out", str(out)]) == 3
    assert (out / "result.npz").stat().st_mtime_ns >= before
    assert (out / "notes.txt").read_text() == "beside the run"
    assert not _leftovers(out)


def test_in_the_tools_folder_a_foreign_file_of_a_product_name_is_in_the_way(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / MANIFEST).write_text(json.dumps({"written_by": "designer", "files": ["result.npz"]}))
    (out / "value.png").write_bytes(b"not designer's")
    (out / "notes.txt").write_text("fine")
    with pytest.raises(OutputError, match=r"did not write: value\.png; .*--force") as info:
        OutputFolder(out, writes=SIM_FILES)
    assert "notes.txt" not in str(info.value)
    OutputFolder(out, writes=SIM_FILES, force=True)  # --force
    OutputFolder(out, writes=("result.*",))  # another command's names: not in its way


def test_a_damaged_manifest_does_not_make_a_folder_designers(tmp_path):
    (tmp_path / MANIFEST).write_text("{ not json")
    (tmp_path / "thesis.tex").write_text("...")
    with pytest.raises(OutputError, match="thesis.tex"):
        OutputFolder(tmp_path)


# ------------------------------------------------------------------------------ bad --out
@pytest.mark.parametrize("command", [SIM, ["design", "diffdrive"], ["horizon", "diffdrive"], ["proof", "diffdrive"],
                                     ["paper"]])
def test_a_bad_out_is_one_line_before_any_work(tmp_path, capsys, monkeypatch, command):
    _no_work(monkeypatch, "simulate", "design", "horizon", "proof")
    a_file = tmp_path / "file.txt"
    a_file.write_text("x")
    cases = {
        str(a_file): "is a file, and a folder is needed",
        str(a_file / "sub"): "is a file, so no folder can be made under it",
    }
    if Path("/proc/self").exists():  # Linux: no file can be made in /proc, whoever runs the tests
        cases["/proc"] = "cannot write into this folder"
        cases["/proc/designer-out"] = "cannot create it in /proc"
    for out, message in cases.items():
        assert main([*command, "--out", out]) == 2, out
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "Traceback" not in err, err
        assert err.startswith("designer: error: --out ") and message in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file.txt"]


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0, reason="root ignores permissions")
def test_a_read_only_folder_is_refused_before_any_work(tmp_path, capsys, monkeypatch):
    _no_work(monkeypatch, "simulate")
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        assert main([*SIM, "--out", str(ro)]) == 2
        assert main([*SIM, "--out", str(ro / "sub")]) == 2
    finally:
        ro.chmod(0o700)
    err = capsys.readouterr().err
    assert "cannot write into this folder" in err and "cannot create it in" in err and "Traceback" not in err


def test_controller_out_refuses_a_foreign_module_and_bad_paths(tmp_path, capsys, monkeypatch):
    mine = tmp_path / "mine.py"
    mine.write_text("print('my code')\n")
    a_file = tmp_path / "file.txt"
    a_file.write_text("x")
    with monkeypatch.context() as m:
        _no_work(m, "controller")
        for out, message in ((mine, "designer did not write it"), (tmp_path, "is a folder"),
                             (a_file / "c.py", "is a file, so no file can be made under it")):
            assert main(["controller", "diffdrive", "--out", str(out)]) == 2
            err = capsys.readouterr().err.strip()
            assert len(err.splitlines()) == 1 and message in err and "Traceback" not in err, err
            assert out != mine or "--force" in err
    assert mine.read_text() == "print('my code')\n"
    # a module's name ends in .py: a trial's --out out/ctl3/ wrote a file named ctl3, which python cannot import
    for out, hint in (("ctl3/", "ctl3/controller.py"), ("ctl3", "ctl3/controller.py"), ("ctl3.txt", "ctl3.py")):
        assert main(["controller", "diffdrive", "--out", str(tmp_path / out)]) == 2
        err = capsys.readouterr().err.strip()
        assert "the Python controller is one module, FILE.py; give e.g. --out " + str(tmp_path / hint) in err, err
    # a new file, then again onto the file designer generated: both fine
    gen = tmp_path / "gen.py"
    assert main(["controller", "diffdrive", "--out", str(gen), "--no-progress"]) == 0
    assert gen.read_text().splitlines()[0].startswith(MARKER)
    assert main(["controller", "diffdrive", "--out", str(gen), "--no-progress"]) == 0
    # --force replaces the foreign one
    assert main(["controller", "diffdrive", "--out", str(mine), "--no-progress", "--force"]) == 0
    assert mine.read_text().startswith(MARKER) and "class Controller" in mine.read_text()
    assert not _leftovers(tmp_path)


def test_output_file_rules(tmp_path):
    user = tmp_path / "user.py"
    user.write_text("x = 1\n")
    with pytest.raises(OutputError, match=r"designer did not write it .*--force"):
        OutputFile(user)
    OutputFile(user, force=True).write_text(f"{MARKER} test\n")
    OutputFile(user)  # now designer's
    with pytest.raises(OutputError, match="is a folder"):
        OutputFile(tmp_path)


# ------------------------------------------------------------------------------ whole files only
def test_a_stopped_write_leaves_the_old_file_and_no_temporary(tmp_path):
    folder = OutputFolder(tmp_path / "out")
    folder.write_text("report.txt", "first\n")

    def half(stage: Path) -> None:
        (stage / "report.txt").write_text("half of the sec")
        raise KeyboardInterrupt  # Ctrl-C in the middle of writing

    with pytest.raises(KeyboardInterrupt):
        folder.write(["report.txt"], half)
    assert (tmp_path / "out" / "report.txt").read_text() == "first\n"
    assert not _leftovers(tmp_path)


def test_atomic_write_text_keeps_the_old_file_when_the_rename_fails(tmp_path, monkeypatch):
    target = tmp_path / "a.py"
    target.write_text("old\n")

    def fail(*args):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", fail)
    with pytest.raises(OSError, match="disk full"):
        atomic_write_text(target, "new\n")
    assert target.read_text() == "old\n" and sorted(p.name for p in tmp_path.iterdir()) == ["a.py"]


def test_write_design_refuses_a_foreign_folder(tmp_path):
    from designer import load_model
    from designer._design import design, write_design

    (tmp_path / "report.txt").write_text("the user's report")
    d = design(load_model("unicycle"), {"certify": False})
    with pytest.raises(OutputError, match=r"report\.txt.*force=True"):
        write_design(d, tmp_path, simulate=False)
    assert (tmp_path / "report.txt").read_text() == "the user's report"
    files = write_design(d, tmp_path, simulate=False, force=True)
    assert files.files["report"].read_text() != "the user's report"
    assert {"report.txt", "analysis.json", "controller.py"} <= _manifest(tmp_path)
    assert not _leftovers(tmp_path)


# ------------------------------------------------------------------------------ Ctrl-C
def test_an_interrupt_swallowed_inside_a_step_still_ends_the_loop():
    """CasADi's Ipopt interface catches the KeyboardInterrupt of a Ctrl-C inside a solve and
    returns as from a failed one; the closed loop stops after that step all the same."""
    from designer import load_model
    from designer._design import design

    d = design(load_model("unicycle"), {"certify": False, "duration": 1.0})
    ctrl = d.controller
    solve = ctrl.solve

    def swallowing(x, **kw):
        sol = solve(x, **kw)
        try:
            os.kill(os.getpid(), signal.SIGINT)
            for _ in range(10_000):  # the handler runs between bytecodes
                pass
        except KeyboardInterrupt:
            pass  # what CasADi does with it
        return sol

    ctrl.solve = swallowing
    before = signal.getsignal(signal.SIGINT)
    res = d.simulate(progress=False)
    assert res.interrupted and res.u.shape == (1, 2) and res.failures == 0
    assert signal.getsignal(signal.SIGINT) is before  # the handler is restored


def test_ctrl_c_inside_an_ipopt_solve_raises_after_it(monkeypatch):
    """A long solve is stopped by Ctrl-C and raises KeyboardInterrupt instead of returning a
    failed step, and CasADi's warning about it does not reach stderr."""
    import io
    import threading

    from designer import load_model
    from designer._design import design

    d = design(load_model("unicycle"), {"certify": False, "horizon": 300})
    ctrl = d.controller
    x = [-1.5, 0.75, 0, 0, 0]
    ctrl.solve(x)  # builds the solver
    ctrl.reset()
    err = io.StringIO()
    monkeypatch.setattr(sys, "stderr", err)
    timer = threading.Timer(0.05, lambda: os.kill(os.getpid(), signal.SIGINT))
    timer.start()
    returned = False
    with pytest.raises(KeyboardInterrupt):
        ctrl.solve(x)
        returned = True
    timer.join()
    assert not returned  # raised by the solve (Ipopt stopped), not a failed step returned
    assert "KeyboardInterruptException" not in err.getvalue()
    assert ctrl.solve(x).success  # the controller still works


def _start(out: Path):
    """``designer simulate`` in a subprocess, returned once its closed loop is running.

    The progress bar on stderr says when the loop has started (a fixed sleep would race the
    start-up on a loaded machine); the returned ``read()`` gives the rest of stderr.
    """
    import threading

    code = "import sys; from designer.cli import main; sys.exit(main())"
    proc = subprocess.Popen(
        [sys.executable, "-c", code, "simulate", "diffdrive", "--duration", "60", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    chunks: list[str] = []
    running = threading.Event()

    def pump() -> None:
        while True:
            piece = proc.stderr.read(1)
            if not piece:
                return
            chunks.append(piece)
            if not running.is_set() and "step" in "".join(chunks[-400:]) and "/600" in "".join(chunks[-400:]):
                running.set()

    reader = threading.Thread(target=pump, daemon=True)
    reader.start()
    assert running.wait(120), "the closed loop did not start: " + "".join(chunks)
    time.sleep(1.0)  # a few steps into the loop

    def read(timeout: float) -> str:
        proc.wait(timeout=timeout)
        reader.join(5)
        return "".join(chunks)

    return proc, read


def _lines(err: str) -> list[str]:
    """stderr without the progress bar (tqdm redraws it with carriage returns)."""
    return [ln.strip() for ln in err.replace("\r", "\n").splitlines() if ln.strip().startswith(("designer", "Traceback"))]


def test_ctrl_c_stops_simulate_and_saves_the_partial_run(tmp_path):
    from designer.control.simulation import SimulationResult

    out = tmp_path / "run"
    proc, read = _start(out)
    proc.send_signal(signal.SIGINT)
    err = read(timeout=30)  # the partial run is saved and plotted first
    assert proc.returncode == 130, err
    lines = _lines(err)
    assert len(lines) == 1 and "interrupted" in lines[0] and "Traceback" not in err, err
    res = SimulationResult.load(out / "result.npz")
    assert res.interrupted and 0 < res.u.shape[0] < 600
    assert res.failures == 0  # the interrupted solve is not recorded as a failed step
    assert (out / "value.png").exists() and not _leftovers(out)


def test_a_second_ctrl_c_exits_at_once(tmp_path):
    proc, read = _start(tmp_path / "run")
    proc.send_signal(signal.SIGINT)
    time.sleep(0.1)
    proc.send_signal(signal.SIGINT)
    err = read(timeout=5)
    assert proc.returncode == 130, err
    # "interrupted again; stopped at once", after the first one's line if that was printed already
    lines = _lines(err)
    assert "Traceback" not in err and 1 <= len(lines) <= 2 and all(ln.startswith("designer: interrupted") for ln in lines), err


def test_the_cli_maps_interrupts_only(monkeypatch, capsys):
    """A RuntimeError or SystemError that an interrupt caused is one line and 130; any other
    is a bug and keeps its traceback."""
    import designer.cli.models as models

    def raising(exc):
        def run(args):
            raise exc
        return run

    casadi = RuntimeError('.../ipopt_nlp.cpp:132: WARNING("KeyboardInterruptException")')
    callback = SystemError("<built-in function x> returned a result with an exception set")
    callback.__context__ = KeyboardInterrupt()
    compile_ = RuntimeError('shell_compiler.cpp:245: Compilation failed. Tried "gcc -O2 -fPIC -c /tmp/jit.c"')
    for exc in (casadi, callback, compile_):
        monkeypatch.setattr(models, "run", raising(exc))
        assert main(["models"]) == 130
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and "interrupted" in err
    monkeypatch.setattr(models, "run", raising(RuntimeError("a real bug")))
    with pytest.raises(RuntimeError, match="a real bug"):
        main(["models"])


# -- Ctrl-C during the C compile of jit -------------------------------------------------------------
def _descendants(pid: int) -> list[int]:
    """The processes below ``pid`` (Linux ``/proc``)."""
    found, todo = [], [pid]
    while todo:
        for task in Path(f"/proc/{todo.pop()}/task").glob("*"):
            try:
                children = [int(c) for c in (task / "children").read_text().split()]
            except OSError:
                continue
            found += children
            todo += children
    return found


def _running(pid: int) -> bool:
    """Alive and not a zombie waiting to be reaped."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _name(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/comm").read_text().strip()
    except OSError:
        return ""


COMPILER = ("gcc", "cc1", "as", "ld", "collect2")
needs_gcc_and_proc = pytest.mark.skipif(
    not (Path("/proc/self/task").is_dir() and __import__("shutil").which("gcc")), reason="needs gcc and Linux /proc"
)


@needs_gcc_and_proc
def test_ctrl_c_stops_the_compile_at_once():
    """The compiler is a child designer waits for in Python: a SIGINT raises at once, and the
    compiler with everything it started (gcc's cc1, as, ld) is stopped. (CasADi's own JIT runs
    it under ``system()``, which ignores SIGINT in the process: the signal was lost.)"""
    import threading

    from designer.control._transcription import _compile

    started: list[int] = []

    def interrupt() -> None:  # once the "compiler" and its own children run, as a kernel's interrupt
        for _ in range(4000):
            started[:] = [p for p in _descendants(os.getpid()) if _name(p) == "sleep"]
            if len(started) == 2:
                break
            time.sleep(0.005)
        os.kill(os.getpid(), signal.SIGINT)

    timer = threading.Thread(target=interrupt)
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            _compile(["sh", "-c", "sleep 30 & sleep 31; wait"])  # a driver with two children
    finally:
        timer.join()
    assert len(started) == 2, started
    # killed at once; on a loaded machine the kernel may take a moment to end them
    for _ in range(100):
        if not [p for p in started if _running(p)]:
            break
        time.sleep(0.05)
    assert not [p for p in started if _running(p)]


@needs_gcc_and_proc
def test_compiled_interval_map_and_its_derivatives_match_and_leave_no_files(tmp_path, monkeypatch):
    import casadi as ca
    import numpy as np

    from designer.control._transcription import compiled

    monkeypatch.setenv("TMPDIR", str(tmp_path))
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", None)  # read TMPDIR again
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    F = ca.Function("F", [x, u], [ca.vertcat(x[0] + ca.sin(x[1]) * u, x[1] + u**3), x[0] ** 4 + u**2], ["x", "u"],
                    ["xf", "qf"])
    G = compiled(F)
    assert list(tmp_path.iterdir()) == []  # the C file and the library are gone, the library stays loaded
    point = (np.array([0.3, -0.7]), 0.4)
    for a, b in zip(G(*point), F(*point)):
        assert np.allclose(np.array(a), np.array(b), rtol=1e-15, atol=1e-15)
    # the derivatives the NLP takes: Jacobian, gradient (reverse) and Hessian (Jacobian of the reverse)
    for derivative in (lambda f: f.jacobian(), lambda f: f.reverse(1), lambda f: f.reverse(1).jacobian()):
        dG, dF = derivative(G), derivative(F)
        args = [np.ones(dF.size_in(i)) * (0.1 * (i + 1)) for i in range(dF.n_in())]
        for a, b in zip(dG(*args), dF(*args)):
            assert np.allclose(np.array(a), np.array(b), rtol=1e-14, atol=1e-14)


def test_a_failing_compile_is_one_settings_error(monkeypatch):
    import casadi as ca

    from designer.control import _transcription
    from designer.errors import SettingsError

    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    F = ca.Function("F", [x, u], [x + u, x * x], ["x", "u"], ["xf", "qf"])
    monkeypatch.setattr("shutil.which", lambda name: "/bin/false" if name == "gcc" else None)
    with pytest.raises(SettingsError, match=r"jit=True: the C compile of the interval map failed \(exit code 1\); use "
                                            r"jit=False \(--no-jit\)") as info:
        _transcription.compiled(F)
    assert info.value.field == "jit"


@needs_gcc_and_proc
def test_ctrl_c_during_the_compile_of_simulate_exits_130(tmp_path):
    """``designer simulate car`` (jit = true in the car's file), SIGINT to the process alone
    while gcc runs: one line, 130, within seconds, no compiler left running."""
    code = "import sys; from designer.cli import main; sys.exit(main())"
    env = {**os.environ, "TMPDIR": str(tmp_path)}
    proc = subprocess.Popen(
        [sys.executable, "-c", code, "simulate", "car", "--duration", "1", "--no-progress", "--out", str(tmp_path / "run")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
    )
    compiler: list[int] = []
    deadline = time.monotonic() + 300
    while not compiler and proc.poll() is None and time.monotonic() < deadline:
        compiler = [p for p in _descendants(proc.pid) if _name(p) in COMPILER]
        time.sleep(0.02)
    assert compiler, "the compile never started"
    proc.send_signal(signal.SIGINT)
    try:
        out, err = proc.communicate(timeout=30)  # before: the closed loop went on for minutes
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        raise AssertionError("simulate went on after the SIGINT: " + err[-500:]) from None
    assert proc.returncode == 130, err
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("note:")]
    assert lines == ["designer: interrupted"], err
    time.sleep(0.2)
    assert not [p for p in compiler if _running(p)]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith("designer-jit-")]


def test_a_design_rewritten_without_its_run_keeps_no_earlier_run(tmp_path, capsys):
    """The products of a folder are one run's: an earlier run's plots and result do not stay
    beside a report written without them, and the user's own files stay."""
    out = tmp_path / "design"
    assert main(["design", "unicycle", "--out", str(out), "--duration", "1", "--no-pdf", "--no-progress"]) == 3
    assert SIM_FILES <= {p.name for p in out.iterdir()}
    (out / "notes.txt").write_text("mine")
    capsys.readouterr()
    assert main(["design", "unicycle", "--out", str(out), "--no-simulation", "--no-pdf", "--no-progress"]) == 0
    err = capsys.readouterr().err
    assert not SIM_FILES & {p.name for p in out.iterdir()}
    assert "removed what an earlier run wrote here and this one did not: path.png, result.csv, result.npz" in err
    assert (out / "notes.txt").read_text() == "mine" and (out / "proof-unicycle.tex").exists()
    assert not SIM_FILES & _manifest(out)
