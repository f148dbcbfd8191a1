"""``designer paper``: the JSON keys (short run) and the differential drive's full reproduction (slow)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from designer.cli import main
from designer.paper.scenarios import SCENARIOS, run_scenario, value_increase

KEYS = {
    "first_accuracy_time",
    "paper_time",
    "final_value",
    "wall_time",
    "solve_time_median",
    "solve_time_max",
    "failed_steps",
}


def test_value_increase_is_relative_to_the_first_value():
    assert value_increase(np.array([10.0, 5.0, 1.0])) == (pytest.approx(-0.4), 1)  # falls by 5, then 4
    rise, k = value_increase(np.array([10.0, 5.0, 5.5, 1.0]))
    assert rise == pytest.approx(0.05) and k == 1
    assert value_increase(np.array([3.0])) == (None, None)


def test_paper_json_has_the_issue_keys(tmp_path, capsys):
    code = main(["paper", "--vehicle", "diffdrive", "--duration", "0.3", "--json", "--out", str(tmp_path)])
    out = json.loads(capsys.readouterr().out)
    assert code == 1  # 0.3 s is far too short to park: not a reproduction
    (row,) = out["vehicles"]
    assert KEYS <= set(row)
    assert row["vehicle"] == "diffdrive" and row["paper_time"] == 26.51
    assert row["first_accuracy_time"] is None and row["failed_steps"] == 0 and row["steps"] == 3
    assert row["cost_matches_paper"] is True
    assert row["solve_time_median"] <= row["solve_time_max"] < row["wall_time"]
    # the first optimal value of the paper's differential drive from (-1.5, 0.75)
    assert row["initial_value"] == pytest.approx(13.7545, rel=1e-4)
    assert (tmp_path / "figure1.png").stat().st_size > 1000
    assert (tmp_path / "diffdrive.npz").exists() and (tmp_path / "diffdrive.csv").exists()


def test_paper_rejects_a_non_positive_duration(tmp_path, capsys):
    assert main(["paper", "--vehicle", "diffdrive", "--duration", "0", "--out", str(tmp_path)]) == 2
    assert "duration must be a positive" in capsys.readouterr().err


def test_boat_scenario_watches_its_own_states():
    boat = SCENARIOS["boat"]
    assert dict(boat.start) == {"x1": -1.5, "x2": 0.75}
    assert [name for name, _ in boat.accuracy] == ["x1", "x2", "x3"]
    assert dict(SCENARIOS["car"].accuracy) == {"x": 1e-3, "y": 1e-3, "theta": np.pi / 180}


@pytest.mark.slow
def test_diffdrive_reproduces_the_paper():
    out = run_scenario("diffdrive", progress=False)
    assert out["first_accuracy_time"] == pytest.approx(26.51, rel=0.01)
    assert out["within_tolerance"] and out["failed_steps"] == 0 and out["cost_matches_paper"]
    # Figure 1: the value falls along the whole run (no rise above 1e-9 V(0))
    assert out["value_increase_max"] <= 1e-9
    assert out["final_value"] < 1e-9 * out["initial_value"]
