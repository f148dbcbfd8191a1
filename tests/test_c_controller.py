"""The compiled controller (``designer controller MODEL --language c``): C sources that build with
gcc, a demo that runs the closed loop without Python, and inputs that are the library's."""

from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pytest

from designer import design, load_model
from designer.cli import main
from designer.model import model_from_strings
from designer.products import c_controller
from designer.products.c_controller import C_FILES, write_c_controller

pytestmark = pytest.mark.skipif(
    shutil.which("gcc") is None or shutil.which("make") is None,
    reason="the C controller is built with gcc and make (apt-get install gcc make)",
)

#: A model name that would break a C string or comment, or run as code, if pasted.
HOSTILE = 'car */ "; system("touch pwned"); /* ??= \\ \n\tθ'
#: The generated code compiles at -O0 in the tests (faster to build; the same results).
MAKE = ["make", "-s", "GENERATED_CFLAGS=-O0"]


def _build(folder) -> None:
    done = subprocess.run([*MAKE, "-C", str(folder)], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]


def _demo(folder, *args, stdin=None):
    return subprocess.run([str(folder / "mpc_demo"), *args], input=stdin, capture_output=True, text=True, timeout=120)


def _states(text: str, label: str) -> np.ndarray:
    line = next(ln for ln in text.splitlines() if ln.startswith(label + ":"))
    return np.array([float(part.split("=")[1]) for part in line.split(":", 1)[1].split(",")])


def _lines(X) -> str:
    return "".join(" ".join(repr(float(v)) for v in x) + "\n" for x in X)


def _solved(stdout: str, m: int):
    rows = [ln.split() for ln in stdout.splitlines()]
    return [r[0] for r in rows], np.array([[float(v) for v in r[1:1 + m]] for r in rows])


@pytest.fixture(scope="module")
def diffdrive(tmp_path_factory):
    """The differential drive at N = 20, written by the command line and built with make."""
    folder = tmp_path_factory.mktemp("c") / "diffdrive"
    code = main(["controller", "diffdrive", "--language", "c", "--out", str(folder), "--horizon", "20",
                 "--no-progress"])
    assert code == 0
    _build(folder)
    return design(load_model("diffdrive"), {"horizon": 20, "certify": False}), folder


def test_the_folder_holds_the_sources_a_makefile_and_the_manifest(diffdrive):
    d, folder = diffdrive
    optional = {c_controller.STAGES_FILE, *c_controller.WARM_FILES}
    expected = {*C_FILES, ".designer-manifest.json", "mpc_demo", "libmpc.so"} - optional
    assert {p.name for p in folder.iterdir()} >= expected
    text = (folder / "mpc_casadi.c").read_text()
    # the solver itself is generated (its C interface called, or the whole SQP), not only the functions
    calls = {"ipopt": "IpoptSolve(", "fatrop": "fatrop_ocp_c_solve(", "sqpmethod": "casadi_qrqp_factorize("}
    assert calls[d.settings.controller.solver] in text and "mpc_solve_cold" in text
    header = (folder / "mpc.h").read_text()
    assert "#define MPC_N 20" in header and "#define MPC_NX 5" in header and "x[2]  theta" in header


def test_the_demo_runs_the_closed_loop_of_the_library(diffdrive):
    """The C closed loop (controller and RK4 plant in C) ends where the library's does."""
    d, folder = diffdrive
    done = _demo(folder, "--duration", "2")
    # 2 s of the 40 s it takes: every step solved, and exit 3 says it did not park
    assert done.returncode == 3 and "did not park in 2 s" in done.stderr, done.stderr
    assert "failed steps: 0 of 20" in done.stdout and "worst" in done.stdout and "not parked" in done.stdout
    x_c = _states(done.stdout, "final state")
    assert np.allclose(_states(done.stdout, "start"), [-1.5, 0.75, 0, 0, 0])
    result = d.simulate(duration=2, plant="rk4", progress=False)
    assert result.success.all()
    np.testing.assert_allclose(x_c, result.x[-1], atol=1e-9)
    assert np.max(np.abs(x_c - result.x[0])) > 0.05  # it moved


def test_the_inputs_are_the_python_controller_s(diffdrive):
    """State by state, warm start carried over as in ``controller.solve``: 1e-6."""
    d, folder = diffdrive
    X = d.simulate(duration=0.6, plant="rk4", progress=False).x
    controller = d.controller
    controller.reset()
    u_py = np.array([controller.solve(x).u for x in X])
    done = _demo(folder, "--solve", stdin=_lines(X))
    assert done.returncode == 0, done.stderr
    status, u_c = _solved(done.stdout, controller.m)
    assert status == ["solved"] * len(X)
    np.testing.assert_allclose(u_c, u_py, atol=1e-6, rtol=0)
    # cold solves from states of another region (some inputs at their bounds)
    rng = np.random.default_rng(1)
    Y = np.column_stack([rng.uniform(-1, 1, (4, 3)), rng.uniform(-0.1, 0.1, (4, 2))])
    u_py = []
    for y in Y:
        controller.reset()
        u_py.append(controller.solve(y).u)
    controller.reset()
    done = _demo(folder, "--solve", "--cold", stdin=_lines(Y))
    assert done.returncode == 0, done.stderr
    np.testing.assert_allclose(_solved(done.stdout, controller.m)[1], np.array(u_py), atol=1e-6, rtol=0)


def test_a_bad_state_is_refused_and_said(diffdrive):
    _, folder = diffdrive
    done = _demo(folder, "--solve", stdin="1 2 3\nnan 0 0 0 0\n")
    assert done.returncode == 2
    assert "expected 5 numbers" in done.stderr and "theta" in done.stderr
    # one output line per input line, so that a program pairing them stays in step
    assert [line.split()[0] for line in done.stdout.splitlines()] == ["bad-input", "bad-state"]
    assert "not finite" in done.stderr and 'got "1 2 3"\n' in done.stderr  # the line end is not quoted
    bad = _demo(folder, "--duration", "-1")
    assert bad.returncode == 2 and "positive number" in bad.stderr
    assert _demo(folder, "--bogus").returncode == 2


def test_a_failed_solve_makes_the_demo_exit_non_zero(tmp_path):
    """Ipopt stopped after one iteration: every step reports it, the run follows the shifted plan as
    the library's does, and the demo exits 3.  The model's name is hostile to C."""
    model = model_from_strings(HOSTILE, ["_", "__class__", "θ"], ["v1", "v2"],
                               G=[["cos(θ)", 0], ["sin(θ)", 0], [0, 1]],
                               actuation={"D": [2, "1/2"], "inputs": ["u1", "u2"]})
    # without the fallback plans of the Python controllers, which the C controller does not have
    d = design(model, {"certify": False, "horizon": 5, "dt": 0.1, "max_iterations": 1, "cold_max_iterations": 1,
                       "input_bounds": {"u1": 1, "u2": 1}, "fallbacks": False})
    files = write_c_controller(d.controller, tmp_path / "failing", start=dict(d.start), duration=0.3)
    assert not files.notes
    assert files.solver == "ipopt"
    _build(tmp_path / "failing")
    done = _demo(tmp_path / "failing")
    assert not (tmp_path / "failing" / "pwned").exists()
    assert done.returncode == 3
    assert "stopped at its iteration or time limit" in done.stderr and "3 of 3 solves did not converge" in done.stderr
    assert f"closed loop of {d.control_model.name} (ipopt)" in done.stdout
    assert "state: _ = " in done.stdout and "__class__ = " in done.stdout and "θ = " in done.stdout
    # the library's failed steps apply the same inputs
    result = d.simulate(duration=0.3, plant="rk4", progress=False)
    assert not result.success.any()
    np.testing.assert_allclose(_states(done.stdout, "final state"), result.x[-1], atol=1e-9)


@pytest.mark.parametrize("changes", [
    # plain C: no library to link, and the controller checks the KKT residuals itself
    {"solver": "sqpmethod", "tolerance": 1e-10},
    # the NLP of compiled stage functions (mpc_stages.c), the objective scaled by each guess's
    # value, primal-dual warm start with its own (warm) solver
    {"jit": True, "objective_scale": "value", "warm_start": "primal-dual", "warm_mu_init": 1e-6},
    # without jit: the controller's NLP in its MX form (one mapped call of the interval map)
    {"jit": False, "warm_start": "primal", "warm_mu_init": None},
    # plans that end at rest: the last state's bounds hold the velocities at 0
    {"jit": False, "warm_start": "primal", "warm_mu_init": None, "terminal_rest": True},
    # the variables divided by the dilation's sizes, started near the setpoint (sizes below 1):
    # the sizes computed in C, the plan and multipliers turned back, with both NLP forms
    {"jit": True, "objective_scale": "value", "warm_start": "primal-dual", "variable_scaling": "dilation",
     "start": {"x": -0.02, "y": 0.01}},
    {"jit": False, "warm_start": "primal", "warm_mu_init": None, "variable_scaling": "dilation",
     "start": {"x": -0.02, "y": 0.01}},
], ids=["sqpmethod", "stages", "mapped", "terminal-rest", "dilation-stages", "dilation-mapped"])
def test_other_solvers_and_settings_give_the_library_s_inputs(tmp_path, changes):
    # one iteration limit for the cold and the warm solves: where nothing else differs, one solver
    d = design(load_model("diffdrive"), {"certify": False, "horizon": 5, "solver": "ipopt", "cold_max_iterations": None,
                                         **changes})
    files = write_c_controller(d.controller, tmp_path / "c", start=dict(d.start), duration=0.5)
    names = {p.name for p in files.files}
    makefile = (tmp_path / "c" / "Makefile").read_text()
    if changes.get("solver") == "sqpmethod":
        assert files.casadi_dir is None and "-lipopt" not in makefile and c_controller.STAGES_FILE not in names
    elif changes["jit"]:
        assert "-lipopt" in makefile and c_controller.STAGES_FILE in names
        assert "mpc_solve_warm" in (tmp_path / "c" / "mpc_casadi_warm.h").read_text()
    else:
        assert "-lipopt" in makefile and not names & {c_controller.STAGES_FILE, *c_controller.WARM_FILES}
    _build(tmp_path / "c")
    X = d.simulate(duration=0.5, plant="rk4", progress=False).x
    d.controller.reset()
    u_py = np.array([d.controller.solve(x).u for x in X])
    done = _demo(tmp_path / "c", "--solve", stdin=_lines(X))
    assert done.returncode == 0, done.stderr
    np.testing.assert_allclose(_solved(done.stdout, 2)[1], u_py, atol=1e-6, rtol=0)
    if "variable_scaling" in changes:  # the C solves divide by the library's sizes, below 1 here
        d.controller.reset()
        done = _demo(tmp_path / "c", "--solve", "--cold", stdin=_lines(X))
        sizes_c = np.array([[float(v) for v in ln.split()[4:]] for ln in done.stdout.splitlines()])
        sizes_py = np.array([d.controller.sizes(x, d.controller._cold_guess(x)) for x in X])
        np.testing.assert_allclose(sizes_c, sizes_py, rtol=1e-12, atol=0)
        assert np.all(sizes_py < 1) and sizes_py.min() < 0.05


def test_bad_combinations_are_refused_before_any_work(tmp_path, capsys):
    (tmp_path / "file").write_text("mine")
    (tmp_path / "folder").mkdir()
    (tmp_path / "folder" / "notes.txt").write_text("mine")
    cases = {
        (str(tmp_path / "ctl.py"),): "names a file",
        (str(tmp_path / "file"),): "a folder is needed",
        (str(tmp_path / "folder"),): "notes.txt",
        (str(tmp_path / "new"), "--integrator", "cvodes"): "--integrator rk4",
        (str(tmp_path / "new"), "--demo-duration", "0"): "positive",
    }
    for (out, *rest), message in cases.items():
        assert main(["controller", "diffdrive", "--language", "c", "--out", out, *rest, "--no-progress"]) == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, err
    assert (tmp_path / "folder" / "notes.txt").read_text() == "mine" and not (tmp_path / "new").exists()


def test_writing_again_removes_the_earlier_generation_s_optional_files_only(tmp_path, capsys):
    """``jit`` on writes ``mpc_stages.c``; the same folder written again with ``jit`` off holds
    no ``mpc_stages.c`` of the earlier generation, and its manifest no longer lists it. A file of
    that name which designer did not write (``--force``) is the user's and stays."""
    import json

    folder = tmp_path / "c"
    argv = ["controller", "diffdrive", "--language", "c", "--out", str(folder), "--horizon", "5", "--no-progress"]
    manifest = folder / ".designer-manifest.json"
    assert main(argv) == 0
    assert (folder / c_controller.STAGES_FILE).exists()
    assert c_controller.STAGES_FILE in json.loads(manifest.read_text())["files"]
    capsys.readouterr()
    (folder / "notes.txt").write_text("mine")  # not a name the writer makes: never touched
    assert main([*argv, "--no-jit"]) == 0
    assert "removed mpc_stages.c: written there by an earlier generation" in capsys.readouterr().out
    assert not (folder / c_controller.STAGES_FILE).exists()
    assert c_controller.STAGES_FILE not in json.loads(manifest.read_text())["files"]
    assert (folder / "notes.txt").read_text() == "mine"
    assert "mpc_stages" not in (folder / "Makefile").read_text()
    # the user's own file of that name, in a folder designer did not write (--force): kept
    other = tmp_path / "other"
    other.mkdir()
    (other / c_controller.STAGES_FILE).write_text("/* mine */")
    mine = ["controller", "diffdrive", "--language", "c", "--out", str(other), "--horizon", "5", "--no-progress",
            "--no-jit"]
    assert main(mine) == 2 and "mpc_stages.c" in capsys.readouterr().err  # without --force: refused
    assert main([*mine, "--force"]) == 0
    assert "removed" not in capsys.readouterr().out
    assert (other / c_controller.STAGES_FILE).read_text() == "/* mine */"


def test_c_literals_keep_every_character(tmp_path):
    """A name through the C string filter, compiled and printed, is the name."""
    names = [HOSTILE, "plain", "??=??/", "\x00 nul", "\U0001F697 ß"]
    body = "".join(f"  fputs({c_controller._c_string(nm)}, stdout); fputs(\"\\n--\\n\", stdout);\n" for nm in names)
    comments = "".join(f"/* {c_controller._c_comment(nm)} */\n" for nm in names)
    (tmp_path / "t.c").write_text(f"#include <stdio.h>\n{comments}int main(void) {{\n{body}  return 0;\n}}\n")
    subprocess.run(["gcc", "-Wall", "-Werror", "-o", str(tmp_path / "t"), str(tmp_path / "t.c")], check=True)
    out = subprocess.run([str(tmp_path / "t")], capture_output=True, check=True).stdout.decode("utf-8")
    # fputs stops at a NUL, as C strings do: the rest of that name is cut, nothing else
    assert out.split("\n--\n")[:-1] == [nm.split("\x00")[0] for nm in names]


def test_what_the_c_controller_leaves_out_is_said(tmp_path):
    d = design(load_model("unicycle"), {"certify": False})  # the fallback plans proposed
    assert d.settings.controller.compares_plans
    files = write_c_controller(d.controller, tmp_path / "c", start=dict(d.start), duration=0.3)
    assert any("no restarts and no fallback plans" in note for note in files.notes)


@pytest.mark.parametrize("jit", [False, True])
def test_a_setpoint_away_from_the_origin_is_solved_as_the_library_does(tmp_path, jit):
    """The C controller's NLP is the library's, in deviations from the setpoint (the model moved
    there exactly): solved from absolute states instead, it drove a unicycle parked at (2, -1)
    facing north to x = -36.5 (uncompiled) or failed at its setpoint with a value of 2.5e40
    (compiled stages), while the Python controllers parked."""
    from pathlib import Path

    model = Path(__file__).parent / "models" / "north-unicycle.toml"
    folder = tmp_path / "c"
    code = main(["controller", str(model), "--language", "c", "--out", str(folder), "--jit" if jit else "--no-jit",
                 "--no-progress"])
    assert code == 0
    _build(folder)
    d = design(load_model(str(model)), {"certify": False, "jit": jit})
    controller = d.controller
    X = d.simulate(duration=1.0, plant="rk4", progress=False).x
    controller.reset()
    u_py = np.array([controller.solve(x).u for x in X])
    done = _demo(folder, "--solve", stdin=_lines(X))
    assert done.returncode == 0, done.stderr
    np.testing.assert_allclose(_solved(done.stdout, controller.m)[1], u_py, atol=1e-6, rtol=0)
    # at the setpoint: nothing to do, at no cost (it cost 2.5e40 solved from absolute states)
    done = _demo(folder, "--solve", "--cold", stdin=_lines([controller.setpoint]))
    status, u = _solved(done.stdout, controller.m)
    controller.reset()
    at_rest = controller.solve(controller.setpoint)
    assert status == ["solved"] and np.all(np.abs(u) < 1e-6)
    np.testing.assert_allclose(u[0], at_rest.u, atol=1e-6, rtol=0)
    assert abs(float(done.stdout.split()[1 + controller.m])) < 1e-9
    done = _demo(folder)  # the design's whole closed loop: it parks
    assert done.returncode == 0 and "parked: every state inside its tolerance" in done.stdout, done.stderr
