"""The horizon search: decrease ratios, sphere points, serial and Dask runs, exit codes."""

from __future__ import annotations

import json

import numpy as np
import pytest

from designer import design, load_model
from designer.cli import main
from designer.control.horizon import decrease_ratios, horizon_search, sphere_points
from designer.control.simulation import settling_time
from designer.errors import SettingsError


@pytest.fixture(scope="module")
def unicycle():
    return design(load_model("unicycle"), {"certify": False, "duration": 2.0})


def test_sphere_points_lie_on_the_homogeneous_sphere_and_are_repeatable():
    r, d = [1, 2, 1, 1, 1], 4
    p = sphere_points(r, d, 5, radius=0.1, seed=3)
    level = (np.abs(p) ** (d / np.array(r))).sum(axis=1)
    assert np.allclose(level, 0.1**d)
    np.testing.assert_array_equal(p, sphere_points(r, d, 5, radius=0.1, seed=3))
    # a dilation moves a point of the unit sphere onto the sphere of radius alpha
    q = sphere_points(r, d, 5, seed=3)
    assert np.allclose(p, (0.1 ** np.array(r, float)) * q)


def test_decrease_ratio_of_a_value_that_falls_by_the_stage_cost():
    V = np.array([10.0, 6.0, 4.0, 3.0])
    l = np.array([4.0, 2.0, 1.0, 0.5])
    assert decrease_ratios(V, l).tolist() == [1.0, 1.0, 1.0]
    V_rise = np.array([10.0, 11.0, 4.0])
    assert decrease_ratios(V_rise, np.array([1.0, 1.0, 1.0]))[0] == -1.0
    # values at the solver's accuracy are not read
    assert decrease_ratios(np.array([1.0, 1e-12, 0.0]), np.array([1.0, 1.0, 1.0])).size == 1


def test_settling_on_a_synthetic_run():
    t = np.linspace(0, 10, 101)
    x = np.exp(-t)[:, None] * np.array([1.0, -2.0])
    x[30, 0] = 0.5  # an excursion after the first crossing: settling is after it
    ts = settling_time(t, x, [0, 1], [1e-2, 1e-2], np.zeros(2))
    first = t[np.flatnonzero(np.all(np.abs(x) < 1e-2, axis=1))[0]]
    assert ts == pytest.approx(t[np.flatnonzero(np.any(np.abs(x) >= 1e-2, axis=1))[-1] + 1])
    assert ts >= first
    assert settling_time(t, x, [0], [1e-9], np.zeros(2)) is None  # never inside: did not settle


def test_serial_and_dask_searches_give_the_same_numbers(unicycle):
    serial = horizon_search(unicycle, [10], samples=1)
    parallel = horizon_search(unicycle, [10], samples=1, scheduler="local", workers=2)
    assert serial.to_dict() == parallel.to_dict()
    trial = serial.trials[0]
    assert [lp.kind for lp in trial.loops] == ["approximation", "sphere", "start"]
    assert trial.min_decrease > 0  # the value falls by a fraction of the stage cost


def test_a_short_horizon_is_not_shown_to_work(tmp_path, capsys):
    code = main(["horizon", "unicycle", "--horizons", "5", "--samples", "1", "--duration", "1", "--serial",
                 "--out", str(tmp_path), "--no-progress"])
    assert code == 3
    out = capsys.readouterr().out
    assert "no stabilizing horizon" in out
    # the library's result says it as the command does (a trial's script got None and no reason)
    d = design(load_model("unicycle"), {"certify": False, "duration": 1})
    verdict = horizon_search(d, [5], samples=1).verdict(d.duration)
    assert verdict.startswith("no stabilizing horizon up to the longest tried") and verdict in out
    doc = json.loads((tmp_path / "horizon.json").read_text())
    assert doc["shortest"] is None and doc["trials"][0]["horizon"] == 5
    assert len(doc["trials"][0]["loops"]) == 3  # every closed loop is kept
    assert (doc["trials"][0]["samples"], doc["trials"][0]["loops_run"]) == (1, 3)  # --samples is per kind
    assert [lp["start_in"] for lp in doc["trials"][0]["loops"]] == [
        "the approximation's privileged coordinates", "states", "states"]
    assert (tmp_path / "horizon.png").stat().st_size > 1000


@pytest.mark.parametrize(
    "argv, match",
    [
        (["--horizons", "20,10"], "increasing order"),
        (["--horizons", "ten"], "whole numbers"),
        (["--duration", "0.01"], "shorter than one sampling interval"),
        (["--samples", "0"], "--samples must be an integer >= 1"),
        (["--samples", "many"], "--samples must be an integer >= 1 (sphere points per kind), got 'many'"),
        (["--workers", "two"], "--workers must be an integer >= 1"),
        (["--radius", "-0.1"], "--radius must be a positive number"),
        (["--horizon", "abc"], "--horizon must be an integer >= 1 (the number of intervals N), got 'abc'"),
        (["--state-tolerances", "x=0"], "must be positive"),
    ],
)
def test_impossible_requests_exit_2(capsys, argv, match):
    assert main(["horizon", "unicycle", "--serial", "--no-progress", *argv]) == 2
    err = capsys.readouterr().err
    assert match in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1, err  # one line, not argparse's usage


def test_bad_horizons_in_the_library_call(unicycle):
    with pytest.raises(SettingsError, match="increasing order"):
        horizon_search(unicycle, [0])


def test_design_with_a_searched_horizon_states_the_evidence(tmp_path, capsys):
    code = main(["design", "unicycle", "--find-horizon", "--horizons", "5,10", "--samples", "1", "--duration", "0.5",
                 "--serial", "--no-pdf", "--no-progress", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert code == 3  # half a second does not park it, whatever the horizon
    doc = json.loads((tmp_path / "analysis.json").read_text())
    search = doc["horizon_search"]
    assert [t["horizon"] for t in search["trials"]][0] == 5
    tex = (tmp_path / "proof-unicycle.tex").read_text()
    assert "Evidence for the prediction horizon" in tex and "did not park" in tex
    if search["shortest"] is not None:  # the design uses it, and says where it came from
        assert doc["settings"]["controller"]["horizon"] == search["shortest"]
        assert doc["settings"]["origins"]["horizon"]["origin"] == "proposed"
    assert "horizon search for unicycle" in out


def test_failed_solves_count_against_a_horizon_only_where_the_decrease_is_read():
    from designer.control.horizon import HorizonTrial, LoopResult

    def loop(failed, read, kind="sphere"):
        return LoopResult(kind=kind, start=(0.1, 0.0, 0.0), min_decrease=0.5, steps=30, failed_steps=failed,
                          value_ratio=1e-12, settled=True if kind == "start" else None, failed_read_steps=read)

    # 16 failed solves at the floor of the value (after the loop settled): still stabilizing
    floor = HorizonTrial(horizon=30, dt=0.2, loops=(loop(0, 0), loop(16, 0, "start")))
    assert floor.stabilizing and floor.failed_read_steps == 0
    # one failed solve where the value is still read: not shown to work
    read = HorizonTrial(horizon=30, dt=0.2, loops=(loop(1, 1), loop(0, 0, "start")))
    assert not read.stabilizing and read.to_dict()["failed_read_steps"] == 1


def test_ctrl_c_at_the_terminal_stops_a_dask_search_quietly(tmp_path):
    """A Ctrl-C reaches the terminal's whole process group, the LocalCluster's workers too: each
    printed its KeyboardInterrupt traceback, the nanny its warnings and multiprocessing a leaked
    semaphore (found by a new-user trial).  Now: exit 130, what ran kept, one line on stderr."""
    import os
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    model = Path(__file__).resolve().parent / "models" / "long-car.toml"
    out = tmp_path / "hz"
    cli = Path(sys.executable).parent / "designer"
    proc = subprocess.Popen([str(cli), "horizon", str(model), "--horizons", "10,20,30,40", "--samples", "2",
                             "--duration", "60", "--no-progress", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    time.sleep(15)  # the cluster is up and its workers are inside closed loops
    os.killpg(proc.pid, signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    assert stderr.strip().splitlines() == [f"designer: interrupted; the horizons tried so far are kept in {out}"]
    assert (out / "horizon.json").exists()


def test_the_table_says_what_a_value_standing_still_and_a_failed_solve_mean():
    # a trial read min a = -1e-11 as "zero within rounding, yet not stabilizing"
    from designer.cli.horizon import format_search
    from designer.control.horizon import HorizonSearch, HorizonTrial, LoopResult

    def trial(N, a, failed):
        loop = LoopResult(kind="start", start=(0.0,), min_decrease=a, steps=10, failed_steps=failed,
                          value_ratio=0.5, settled=a > 0, failed_read_steps=failed)
        return HorizonTrial(horizon=N, dt=0.2, loops=(loop,))

    text = format_search(HorizonSearch(trials=(trial(10, -2.7e-11, 0), trial(20, 0.5, 3)), shortest=None, model="m"))
    assert "min a within 1e-06 of 0: at some step the value stood still" in text
    assert "failed: solves that did not converge while the value was above its floor" in text
    text = format_search(HorizonSearch(trials=(trial(10, -0.3, 0), trial(20, 0.5, 0)), shortest=20, model="m"))
    assert "stood still" not in text and "failed:" not in text and "shortest stabilizing horizon: N = 20" in text


def test_a_ctrl_c_keeps_the_finished_loops_of_the_horizon_it_stopped(monkeypatch):
    """A trial's Ctrl-C came after 8 of the 9 loops of N = 10 had finished, and horizon.json held
    no trial at all."""
    from designer.control import horizon

    d = design(load_model("unicycle"), {"certify": False, "duration": 4})
    real, calls = horizon.run_loop, []

    def stopping(task):
        calls.append(task)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(task)

    monkeypatch.setattr(horizon, "run_loop", stopping)
    search = horizon_search(d, [10, 20], samples=2)  # 5 loops per horizon, stopped in the third
    assert search.interrupted and len(search.trials) == 1
    trial = search.trials[0]
    assert not trial.complete and len(trial.loops) == 2 and not trial.stabilizing
    assert search.to_dict()["trials"][0]["complete"] is False and search.shortest is None
