"""``plant_tolerance``: the simulated plant's absolute tolerance (CVODES).

Near the setpoint of a deep system the deepest coordinates fall far below the default
1e-13, where the plant's integration error, not the controller, moves the value; from a
degree of nonholonomy of 4 on the proposal sets 1e-18 (docs/choosing-settings.md, "The
plant's tolerance")."""

from __future__ import annotations

import numpy as np
import pytest

from designer import SettingsError, design, load_model
from designer.cli import main
from designer.control.simulation import _plant
from designer.errors import ParseError
from designer.proposal import DEEP_PLANT_TOLERANCE
from designer.control.settings import PLANT_TOLERANCE
from designer.settings import ClosedLoopSettings


def test_the_plant_integrates_to_its_tolerance():
    """The unicycle's plant at a constant input against the exact arc: the error follows the
    absolute tolerance where the states are small (the tolerance is the plant's, not decoration)."""
    c = design(load_model("unicycle"), {"certify": False, "horizon": 5}).controller
    x0 = np.zeros(c.n)
    u = np.array([1e-3, 1.0])  # the unicycle's extension: states x, y, theta, v1, v2; inputs accelerate
    t = c.settings.dt * np.arange(1, 5) / 4
    s = np.linspace(0.0, t[-1], 200_001)
    # v1 = a t and v2 = b t, so theta = b t^2 / 2 and x(T) = int_0^T a s cos(b s^2 / 2) ds
    exact = {"theta": u[1] * t**2 / 2, "x": np.trapezoid(u[0] * s * np.cos(u[1] * s**2 / 2), s)}
    errors = {}
    for tol in (1e-6, 1e-18):
        X = np.array(_plant(c, "cvodes", 4, tol)(x0, u))
        assert np.allclose(X[3], u[0] * t, rtol=1e-9) and np.allclose(X[4], u[1] * t, rtol=1e-9)
        errors[tol] = (np.abs(X[2] - exact["theta"]).max(), abs(X[0, -1] - exact["x"]))
    assert errors[1e-18][0] < 1e-13 and errors[1e-18][1] < 1e-10 * abs(exact["x"])
    assert errors[1e-6][0] > 1e3 * errors[1e-18][0]


def test_proposed_from_degree_four_on_and_recorded_in_the_run():
    three = design(load_model("chained-4"), {"certify": False})
    assert three.settings.closed_loop.plant_tolerance == PLANT_TOLERANCE
    assert three.settings.origin("plant_tolerance").origin == "default"
    four = design(load_model("chained-5"), {"certify": False})
    assert four.settings.closed_loop.plant_tolerance == DEEP_PLANT_TOLERANCE == 1e-18
    assert four.settings.origin("plant_tolerance").origin == "proposed"
    stated = design(load_model("chained-5"), {"certify": False, "plant_tolerance": 1e-15})
    assert stated.settings.closed_loop.plant_tolerance == 1e-15
    run = stated.simulate(duration=2 * stated.settings.controller.dt, progress=False)
    assert run.metadata["plant_tolerance"] == 1e-15


@pytest.mark.parametrize("bad", [0, -1e-9, 1e-3, 1.5, "abc", True])
def test_a_tolerance_outside_zero_to_one_is_refused(bad):
    with pytest.raises((SettingsError, ParseError), match="plant_tolerance"):
        ClosedLoopSettings(plant_tolerance=bad)


def test_the_command_line_states_it_and_refuses_nonsense(tmp_path, capsys):
    code = main(["design", "unicycle", "--out", str(tmp_path / "bad"), "--plant-tolerance", "0", "--no-progress"])
    out, err = capsys.readouterr()
    assert code == 2 and "plant_tolerance must be a number above 0 and at most 1e-06" in err and "Traceback" not in err
    assert not (tmp_path / "bad").exists()
    code = main(["design", "unicycle", "--out", str(tmp_path / "ok"), "--plant-tolerance", "1e-15",
                 "--no-simulation", "--no-progress"])
    capsys.readouterr()
    assert code == 0
    report = (tmp_path / "ok" / "report.txt").read_text()
    assert "plant_tolerance" in report and "1e-15 absolute" in report and "command line" in report
    code = main(["design", "unicycle", "--out", str(tmp_path / "default"), "--no-simulation", "--no-progress"])
    capsys.readouterr()
    report = (tmp_path / "default" / "report.txt").read_text()
    assert code == 0 and "1e-13 absolute (CVODES, relative 1e-13)  [default]" in report


def test_a_negative_number_in_exponent_form_reaches_the_settings_check(tmp_path, capsys):
    """argparse took ``-1e-9`` for an option and printed its whole usage; now the setting's own
    one line says what is wrong (found by a new-user trial)."""
    code = main(["design", "unicycle", "--out", str(tmp_path / "neg"), "--plant-tolerance", "-1e-9", "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and err.strip().splitlines() == [
        "designer: error: plant_tolerance must be a number above 0 and at most 1e-06 (e.g. 1e-18), got '-1e-9'."]
    code = main(["design", "unicycle", "--out", str(tmp_path / "neg"), "--tolerance", "-1e-9", "--no-progress"])
    assert code == 2 and "solver tolerance must be a positive finite number" in capsys.readouterr().err


def test_the_generated_module_simulates_with_the_designs_plant_tolerance():
    deep = design(load_model("chained-5"), {"certify": False})
    assert "\nPLANT_TOLERANCE = 1e-18\n" in deep.controller_source()
    assert '"abstol": PLANT_TOLERANCE' in deep.controller_source()
    shallow = design(load_model("unicycle"), {"certify": False})
    assert "\nPLANT_TOLERANCE = 1e-13\n" in shallow.controller_source()
