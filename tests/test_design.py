"""The main job: ``design`` / ``write_design`` / ``designer design MODEL --out DIR``."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from designer import load_model
from designer.cli import main
from designer._design import default_start, design, write_design
from designer.errors import SettingsError
from designer.control.simulation import SimulationResult


@pytest.fixture(scope="module")
def diffdrive_design():
    return design(load_model("diffdrive"), {"duration": 1.0})


def test_design_uses_the_papers_settings_and_certificate(diffdrive_design):
    d = diffdrive_design
    # Section 5: dt = 0.1 s, N = 60, |u1| <= 0.2, |u2| <= pi/5, start (-1.5, 0.75)
    c = d.settings.controller
    assert (c.dt, c.horizon) == (0.1, 60)
    assert c.input_bounds_dict["u2"] == pytest.approx((-np.pi / 5, np.pi / 5))
    assert d.settings.origin("dt").origin == "paper" and d.settings.origin("duration").origin == "argument"
    assert dict(d.start) == {"x": -1.5, "y": 0.75}
    x, y, theta, v1, v2, u1, u2 = sp.symbols("x y theta v1 v2 u1 u2")
    assert sp.expand(d.cost - (x**4 + y**2 + theta**4 + v1**4 + v2**4 + u1**4 + u2**4)) == 0
    assert d.certificate is not None and d.certificate.eta == 2
    doc = d.to_dict()
    json.dumps(doc)
    assert doc["residual"]["certificate"]["eta"] == 2
    assert doc["settings"]["controller"]["horizon"] == 60 and doc["closed_loop"]["start"] == {"x": -1.5, "y": 0.75}
    assert doc["settings"]["origins"]["horizon"]["origin"] == "paper"
    assert "Settings: controller (6), cost (7), closed loop" in d.report() and "rho = " in d.report()


def test_write_design_products(diffdrive_design, tmp_path):
    files = write_design(diffdrive_design, tmp_path, pdf=False, progress=False)
    for role in ("report", "analysis", "controller", "result", "value_plot", "path_plot", "states_plot", "tex"):
        assert files.files[role].exists() and files.files[role].stat().st_size > 0, role
    assert "pdf" not in files.files
    doc = json.loads(files.files["analysis"].read_text())
    assert doc["homogeneity"]["r"] == [1, 2, 1]
    # a stated horizon and duration are not changed: the 1 s run that did not park is the only one
    assert doc["closed_loop"]["reruns"] == [] and files.reruns == () and files.design is diffdrive_design
    res = SimulationResult.load(files.files["result"])
    assert res.t[-1] == pytest.approx(1.0)
    # the closed loop moves towards the target: the value falls over the first second
    assert res.V[-1] < res.V[0]
    assert files.summary["steps"] == 10
    assert r"\begin{document}" in files.files["tex"].read_text()


def test_generated_controller_of_the_design_runs(diffdrive_design, tmp_path):
    files = write_design(diffdrive_design, tmp_path, simulate=False, pdf=False)
    run = subprocess.run(
        [sys.executable, str(files.files["controller"]), "--duration", "0.3"],
        capture_output=True, text=True, timeout=300, cwd=tmp_path,
    )
    assert run.returncode == 0, run.stderr
    assert "x" in run.stdout
    # a part of the design's run, and said so (a trial's coin looked broken after 5 s of 60 s)
    whole = f"{diffdrive_design.duration:g}"
    assert f"(the first 0.3 s of the design's {whole} s closed loop: --duration {whole} runs all of it)" in run.stdout


def test_kinematics_without_actuation_get_the_unit_gain_extension(tmp_path):
    d = design(load_model("unicycle"), {"duration": 0.3})
    # the second-order extension (5) with vdot = u, said in the notes
    assert [s.name for s in d.control_model.states] == ["x", "y", "theta", "v1", "v2"]
    assert [u.name for u in d.control_model.inputs] == ["u1", "u2"]
    assert sp.Matrix(d.control_model.f)[3:, :] == sp.Matrix(sp.symbols("u1 u2"))
    assert any("unit" in n and "[actuation]" in n for n in d.notes)
    files = write_design(d, tmp_path, pdf=False, progress=False)
    assert files.files["controller"].exists() and files.files["tex"].exists()
    assert any("unit" in n for n in files.notes)


def test_default_start_for_other_models():
    assert default_start(load_model("car-trailer-1")) == (("x", -1.5), ("y", 0.75))
    assert default_start(load_model("boat")) == (("x1", -1.5), ("x2", 0.75))
    from designer import model_from_strings

    other = model_from_strings("plate", ["a", "b", "c"], ["v1", "v2"], G=[["1", "0"], ["0", "1"], ["b", "0"]],
                               setpoint={"a": "1/2"})
    assert default_start(other) == (("a", 1.0),)  # setpoint 1/2 plus 1/2


def test_bad_design_settings():
    with pytest.raises(SettingsError, match="duration must be a positive"):
        design(load_model("diffdrive"), {"duration": 0, "certify": False})
    with pytest.raises(SettingsError, match="'q' is not a state"):
        design(load_model("diffdrive"), {"start": {"q": 1.0}, "certify": False})
    with pytest.raises(SettingsError, match="unknown setting 'horizn'.*did you mean 'horizon'"):
        design(load_model("diffdrive"), {"horizn": 10})
    # 'bounds' means input bounds on the command line and state bounds in a model file: both named
    with pytest.raises(SettingsError, match="input bounds are 'input_bounds'.*state bounds 'state_bounds'"):
        design(load_model("diffdrive"), {"bounds": {"u1": 1}})


def test_start_leaves_unlisted_states_at_the_setpoint():
    model = load_model("unicycle").with_setpoint({"theta": "pi/2", "x": 1})
    d = design(model, {"start": {"y": 0.5}, "certify": False})
    assert dict(d.start) == {"y": 0.5}
    res = d.simulate(duration=0.1, progress=False)
    assert res.x[0] == pytest.approx([1.0, 0.5, np.pi / 2, 0.0, 0.0])
    # the default start: the parking offsets from the setpoint on the declared position, in the
    # parked heading's frame: facing north, 1.5 m behind (south) and 0.75 m to the left (west)
    assert dict(design(model, {"certify": False}).start) == {"x": 0.25, "y": -1.5}


def test_a_start_is_a_mapping_or_a_whole_state_vector_and_anything_else_is_a_clear_error():
    """A new-user trial: a vector start gave a TypeError, a string value a ValueError."""
    from designer import analyze
    from designer.errors import SettingsError

    d = design(load_model("unicycle"), {"certify": False})
    by_vector = d.simulate(start=[-1, 0.5, 0, 0, 0], duration=0.2, progress=False)
    by_name = d.simulate(start={"x": -1, "y": 0.5}, duration=0.2, progress=False)
    np.testing.assert_array_equal(by_vector.x, by_name.x)
    for start, match in (([-1, 0], "a vector needs 5 values, one per state"), ({"x": "abc"}, "x = 'abc' is not a number"),
                         (5, "give a mapping")):
        with pytest.raises(SettingsError, match=match):
            d.simulate(start=start, duration=0.2, progress=False)
    with pytest.raises(SettingsError, match=r"load_model\('unicycle.toml'\) reads it"):
        analyze("unicycle.toml")


def test_a_huge_horizon_is_said_to_take_long_before_its_first_step():
    d = design(load_model("unicycle"), {"certify": False, "horizon": 100000})
    assert any("makes an NLP of 700,005 variables" in note for note in d.notes)
    assert "700,005 variables" in d.report()  # printed before the closed loop starts
    assert not [n for n in design(load_model("unicycle"), {"certify": False}).notes if "NLP" in n]


def test_a_start_outside_the_bounds_is_refused():
    from designer.errors import DomainError

    with pytest.raises(DomainError, match="outside the bounds"):
        design(load_model("car"), {"start": {"phi": 2}, "certify": False})


def test_cli_design(tmp_path, capsys):
    out = tmp_path / "dd"
    rc = main(["design", "diffdrive", "--out", str(out), "--duration", "0.5", "--no-pdf", "--no-progress"])
    text = capsys.readouterr().out
    assert rc == 3  # half a second does not park it: the run is kept, and the exit code says so
    assert "DID NOT PARK" in text
    # what to try, in this run's numbers: the paper's N = 60, dt = 0.1 s of diffdrive.toml, doubled
    assert "a longer horizon time T = N dt, now 6 s (--horizon 120 --dt 0.1 for 12 s;" in text
    assert "a longer run (--duration 1)" in text and "designer horizon MODEL" in text
    assert "Growth vector".lower() in text.lower() and "wrote controller" in text
    assert (out / "controller.py").exists() and (out / "value.png").exists() and (out / "proof-diffdrive.tex").exists()


def test_cli_design_without_latex_says_how_to_get_it(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    rc = main(["design", "unicycle", "--out", str(tmp_path / "u"), "--no-progress", "--no-simulation"])
    text = capsys.readouterr().err  # notes go to stderr, the results to stdout
    assert rc == 0
    assert "pdflatex not found" in text and "apt-get install texlive-latex-base" in text
    assert (tmp_path / "u" / "proof-unicycle.tex").exists()


def test_cli_design_bad_input_exits_2(tmp_path, capsys):
    assert main(["design", "no-such-model", "--out", str(tmp_path)]) == 2
    assert main(["design", "diffdrive", "--out", str(tmp_path), "--horizon", "0", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and "horizon" in err


def test_a_tolerance_on_no_state_is_refused_before_anything_is_written(tmp_path, capsys):
    """Found by a new-user trial: `designer analyze` listed it, `design` refused it only after
    writing the controller, without naming the file."""
    text = (Path(__file__).resolve().parent / "models" / "long-car.toml").read_text()
    path = tmp_path / "car.toml"
    path.write_text(text + "\n[closed_loop]\nstate_tolerances = { psi = 0.01 }\n")
    out = tmp_path / "out"
    assert main(["design", str(path), "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert f"{path}: state_tolerances: psi is not a state of the controlled system (did you mean 'phi'?)" in err
    assert not out.exists()


def test_a_start_outside_the_bounds_in_a_file_names_the_file(tmp_path, capsys):
    text = (Path(__file__).resolve().parent / "models" / "long-car.toml").read_text()
    path = tmp_path / "car.toml"
    path.write_text(text + "\n[closed_loop]\nstart = { x = 0.5, phi = 0.9 }\n")
    assert main(["design", str(path), "--out", str(tmp_path / "out"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert f"designer: error: {path}: start: phi = 0.9 lies outside the bounds [-0.5, 0.5]" in err


def test_a_model_file_named_without_its_suffix_is_pointed_to(tmp_path, monkeypatch):
    from designer.errors import ModelError

    (tmp_path / "mycar.toml").write_text("name = 'x'\n")
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ModelError, match=r"'mycar' is neither a library model nor a model file; did you mean the "
                                         r"file 'mycar.toml'\?"):
        load_model("mycar")


def test_python_m_designer_is_the_command_line(tmp_path):
    ok = subprocess.run([sys.executable, "-m", "designer", "models"], capture_output=True, text=True, timeout=120)
    assert ok.returncode == 0, ok.stderr
    assert "diffdrive" in ok.stdout
    # a user's mistake keeps its meaning: one line, exit 2
    bad = subprocess.run([sys.executable, "-m", "designer", "analyze", str(tmp_path / "none.toml")],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2
    assert "Traceback" not in bad.stderr and "none.toml" in bad.stderr
    from designer import __version__

    version = subprocess.run([sys.executable, "-m", "designer", "--version"], capture_output=True, text=True, timeout=120)
    assert version.returncode == 0 and version.stdout.strip() == f"designer {__version__}"


def test_a_default_start_outside_the_bounds_says_it_is_the_default(tmp_path, capsys):
    """A trial bounded x to [-1, 1] and stated no start: the error blamed "start: x = -1.5",
    which the user never wrote, and named neither the file nor how to state a start."""
    path = tmp_path / "corridor.toml"
    path.write_text('name = "unicycle in a corridor"\nstates = ["x", "y", "theta"]\ninputs = ["v", "w"]\n'
                    '[kinematics]\nG = [["cos(theta)", 0], ["sin(theta)", 0], [0, 1]]\n[bounds]\nx = [-1, 1]\n'
                    '[pose]\nposition = ["x", "y"]\nheading = "theta"\n')
    assert main(["design", str(path), "--out", str(tmp_path / "out"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert (f"{path}: the default start x = -1.5 (the paper's parking offset from the setpoint) lies outside "
            "the bounds [-1, 1] of the model; state a start inside them: [closed_loop] start = { x = ... } in the "
            "model file, or --start 'x=...'.") in err
    assert main(["design", str(path), "--out", str(tmp_path / "out"), "--no-progress", "--start", "x=-0.5",
                 "--no-simulation", "--no-pdf"]) == 0


def test_the_report_says_which_model_names_are_its_own_symbols_and_aligns_the_coordinates():
    """A trial's parameter tau printed as "tau = 3/10" above "homogeneity ... tau = 0"."""
    from designer import analyze
    from designer.model import model_from_toml
    from designer.products.report import format_report

    model = model_from_toml('name = "lagging unicycle"\nstates = ["x", "y", "theta"]\ninputs = ["v", "w"]\n'
                            '[parameters]\ntau = 0.3\nM = 2\n[kinematics]\n'
                            'G = [["cos(theta)", 0], ["sin(theta)", 0], [0, "1/(M*tau)"]]\n')
    text = format_report(analyze(model).to_dict())
    assert ("  note: tau (the homogeneity degree), M (the constant of (4)) are also this report's own; in the "
            "model's expressions they are the model's") in text
    rows = [line for line in text.splitlines() if "ord_p =" in line]
    assert len(rows) == 3 and len({line.index("w = ") for line in rows}) == 1
    assert "note:" not in format_report(analyze(load_model("unicycle")).to_dict())


def test_an_angle_started_more_than_half_a_turn_away_is_noted():
    """A trial's robot started at theta = 6.2 turned back 355 degrees and reported parked; the
    angles are not wrapped, and the design now says so with the start of the short way."""
    d = design(load_model("unicycle"), {"certify": False, "start": {"x": 0.0, "y": 0.0, "theta": 6.2}})
    assert any("theta starts at 6.2, 355 degrees from its setpoint 0: angles are not wrapped" in n
               and "theta = -0.08319 for the short way" in n for n in d.notes)
    near = design(load_model("unicycle"), {"certify": False, "start": {"theta": 3.0}})
    assert not any("not wrapped" in n for n in near.notes)


HITCH = Path(__file__).resolve().parent / "models" / "hitch-unicycle.toml"


def test_a_stalled_closed_loop_is_run_again_with_twice_the_horizon():
    # a trial's robot towing a trailer hitched 0.4 m behind its axle stands still from 1.8 s on
    # under the proposed 6 s (a local optimum of the horizon's problem) and parks under 12 s
    from designer._design import run_until_parked

    d = design(load_model(str(HITCH)), {"certify": False, "duration": 8})
    seen = []
    final, result, reruns = run_until_parked(d, progress=False, on_rerun=lambda run, change: seen.append((run, change)))
    assert [(r.horizon, change) for r, change in seen] == [(30, {"horizon": 60})] and reruns == tuple(r for r, _ in seen)
    first = reruns[0]
    assert first.stalled and first.since < 3 and first.value_ratio > 1e-5  # it stood still far from the setpoint
    c = final.settings.controller
    assert (c.horizon, c.dt) == (60, d.settings.controller.dt)  # T doubled, dt kept
    origin = final.settings.origin("horizon")
    assert origin.origin == "proposed" and origin.why.endswith(
        "doubled after each closed loop that stalled: N = 30 (T = 6 s) stalled from t = 1.80 s at 1.5e-04 V(0)")
    assert result.V[-1] < 1e-3 * first.value_ratio * result.V[0]  # it moved on towards the setpoint
    assert final.settings.origin("dt").why.endswith("kept when the horizon was doubled: T = N dt = 12 s")
    # a horizon stated by the user is the user's: no retry
    stated = design(load_model(str(HITCH)), {"certify": False, "duration": 8, "horizon": 30})
    assert run_until_parked(stated, progress=False)[2] == ()


def _stall(K: int) -> SimulationResult:
    """A synthetic closed loop of ``K`` steps whose value stands still from t = 1 s, short of the setpoint."""
    return SimulationResult(
        t=np.arange(K + 1.0), x=np.ones((K + 1, 1)), u=np.zeros((K, 1)), V=np.r_[10.0, np.ones(K - 1)],
        iterations=np.ones(K, int), solve_time=np.ones(K), success=np.ones(K, bool), status=("ok",) * K,
        fine_t=np.arange(K + 1.0), fine_x=np.ones((K + 1, 1)), first_accuracy_time=None, accuracy=(),
        state_names=("x",), input_names=("u",), setpoint=np.zeros(1), wall_time=1.0, settling_time=None,
    )


def test_designer_simulate_runs_a_stall_again_as_design_does(monkeypatch, capsys):
    """``designer simulate`` used to run once where ``designer design`` ran again and parked (the AGV,
    the trial's hitch): both go through run_until_parked now, with the same options and words."""
    import json

    from designer import _design
    from designer.cli import main

    monkeypatch.setattr(_design.Design, "simulate", lambda self, **kw: _stall(40))
    code = main(["simulate", "unicycle", "--json", "--no-progress"])
    out, err = capsys.readouterr()
    assert code == 3  # it never parks
    summary = json.loads(out)
    assert [r["horizon"] for r in summary["reruns"]] == [30, 60] and summary["run_settings"]["horizon"] == 120
    assert err.count("running it again with N = ") == 2 and "N = 120, T = 24 s" in err
    assert any("stalled again after 2 reruns with longer horizons (--retries 2)" in n for n in summary["notes"])
    code = main(["simulate", "unicycle", "--retries", "0", "--no-progress"])
    out, err = capsys.readouterr()
    assert code == 3 and "running it again" not in err and "reruns are off (--retries 0)" in err
    code = main(["simulate", "unicycle", "--retries", "-1", "--no-progress"])
    out, err = capsys.readouterr()
    assert code == 2 and "--retries" in err and "Traceback" not in err


def test_which_runs_are_run_again(monkeypatch):
    # only a stall of a proposed, unsearched horizon, up to RETRY_MAX_INTERVALS and the retries given
    from dataclasses import replace

    from designer import _design

    d = design(load_model("unicycle"), {"certify": False})
    assert d.settings.origin("horizon").origin == "proposed" and d.settings.controller.horizon == 30
    K = 40
    flat = _stall(K)
    assert flat.summary()["value_stalled_since"] == 1.0 and not flat.settled
    monkeypatch.setattr(_design.Design, "simulate", lambda self, **kw: flat)
    final, _, reruns = _design.run_until_parked(d, progress=False)
    assert [r.horizon for r in reruns] == [30, 60] and final.settings.controller.horizon == 120  # STALL_RETRIES = 2
    # and what is said where a stall is not run again (a trial's stall at N = 120 ended with no word)
    assert _design.not_run_again(final, flat, reruns, 2) == (
        "it stalled again after 2 reruns with longer horizons (--retries 2)")
    assert _design.not_run_again(d, flat, (), 0) == "reruns are off (--retries 0)"
    wide = replace(d, settings=d.settings.with_changes({"horizon": 70}, origin="proposed"))
    assert _design.not_run_again(wide, flat, (), 2) == ("twice its N = 70 is more than the 120 intervals a rerun may "
                                                        "take; for twice the horizon time with as many intervals, "
                                                        "--horizon 70 --dt 0.4")
    by_hand = replace(d, settings=d.settings.with_changes({"horizon": 30}, origin="command line"))
    assert "N = 30 is the command line's" in _design.not_run_again(by_hand, flat, (), 2)
    assert _design.not_run_again(d, replace(flat, settling_time=1.0), (), 2) is None  # it parked
    why = final.settings.origin("horizon").why
    assert why.count("doubled") == 1 and why.endswith("N = 30 (T = 6 s) stalled from t = 1.00 s at 1.0e-01 V(0); "
                                                      "N = 60 (T = 12 s) stalled from t = 1.00 s at 1.0e-01 V(0)")
    assert _design.run_until_parked(d, progress=False, retries=0)[2] == ()
    wide = replace(d, settings=d.settings.with_changes({"horizon": 70}, origin="proposed"))
    assert _design.run_until_parked(wide, progress=False)[2] == ()  # 140 > RETRY_MAX_INTERVALS
    stated = replace(d, settings=d.settings.with_changes({"horizon": 30}, origin="command line"))
    assert _design.run_until_parked(stated, progress=False)[2] == ()
    monkeypatch.setattr(_design.Design, "simulate", lambda self, **kw: replace(flat, interrupted=True))
    assert _design.run_until_parked(d, progress=False)[2] == ()  # Ctrl-C: what ran is the answer
    # Ctrl-C while the longer run is set up: the stalled run is kept, and says the next never began
    calls = []

    def stalled_then_interrupted(self, **kw):
        calls.append(self.settings.controller.horizon)
        if len(calls) > 1:
            raise KeyboardInterrupt
        return flat

    monkeypatch.setattr(_design.Design, "simulate", stalled_then_interrupted)
    kept, result, reruns = _design.run_until_parked(d, progress=False)
    assert calls == [30, 60] and kept is d and reruns == ()
    assert result.interrupted and result.metadata["rerun_not_started"] == "horizon = 60"
    # a run whose value fell at every step and still fell at its end runs once more, twice as long
    falling = replace(flat, V=np.geomspace(10.0, 1e-3, K))
    assert falling.summary()["value_stalled_since"] is None and falling.value_falls
    monkeypatch.setattr(_design.Design, "simulate", lambda self, **kw: falling)
    final, _, reruns = _design.run_until_parked(d, progress=False)
    assert [r.stalled for r in reruns] == [False] and final.duration == 2 * d.duration  # LONGER_RUNS = 1
    assert final.settings.origin("duration").why.endswith(
        f"doubled after each closed loop that was still converging: the {d.duration:g} s run ended with its value "
        "still falling, at 1.0e-04 V(0)")
    assert _design.run_until_parked(d, progress=False, longer_runs=0)[2] == ()
    # a value that rose is no run to lengthen: the report's advice is a longer horizon then
    rising = replace(falling, V=np.r_[falling.V[:5], 2 * falling.V[4], falling.V[6:]])
    monkeypatch.setattr(_design.Design, "simulate", lambda self, **kw: rising)
    assert not rising.value_falls and _design.run_until_parked(d, progress=False)[2] == ()


def test_write_design_writes_a_closed_loop_already_run(tmp_path, monkeypatch):
    """A trial ran d.simulate() and then write_design, which ran the same closed loop again."""
    from designer import _design

    d = design(load_model("unicycle"), {"certify": False, "duration": 0.6})
    result = d.simulate(progress=False)
    monkeypatch.setattr(_design, "run_until_parked", lambda *a, **k: pytest.fail("ran the closed loop again"))
    files = write_design(d, tmp_path / "u", pdf=False, result=result)
    assert files.result is result and {"result", "states_plot", "report"} <= set(files.files)
    assert "closed loop" in files.files["report"].read_text()
