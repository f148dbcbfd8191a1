"""What the proposal sets for the solves: the iteration limits, the compiled controller, the sizes of slow inputs."""

from __future__ import annotations

from pathlib import Path

import pytest

import sympy as sp

from designer import design, load_model
from designer.control import _transcription
from designer.proposal import COLD_MAX_ITERATIONS, COMPILED, MAX_ITERATIONS, depth


def test_warm_and_cold_solves_get_their_own_iteration_limits():
    d = design(load_model("car-trailer-1"), {"certify": False})
    s = d.settings
    assert (s.controller.max_iterations, s.controller.cold_max_iterations) == (MAX_ITERATIONS, COLD_MAX_ITERATIONS)
    assert MAX_ITERATIONS < COLD_MAX_ITERATIONS
    assert s.origin("cold_max_iterations").origin == "proposed" and "fall back" in s.origin("cold_max_iterations").why
    options = d.controller.solver_options
    assert options(False)["ipopt"]["max_iter"] == COLD_MAX_ITERATIONS
    assert options(True)["ipopt"]["max_iter"] == MAX_ITERATIONS
    assert "cold_max_iterations" in d.report()


@pytest.mark.parametrize("compiler", [True, False])
def test_the_controller_is_compiled_from_degree_3_where_a_compiler_is_found(monkeypatch, compiler):
    monkeypatch.setattr(_transcription, "has_compiler", lambda: compiler)
    d = design(load_model("chained-4"), {"certify": False})
    assert depth(d.analysis) == COMPILED == 3
    o = d.settings.origin("jit")
    assert d.settings.controller.jit is compiler and o.origin == "proposed"
    assert ("compiled to C" in o.why) if compiler else ("no C compiler on PATH" in o.why)
    shallow = design(load_model("unicycle"), {"certify": False})  # degree 2: fast enough uncompiled
    assert shallow.settings.controller.jit is False and shallow.settings.origin("jit").origin == "default"
    stated = design(load_model("chained-4"), {"certify": False, "jit": False})
    assert stated.settings.controller.jit is False and stated.settings.origin("jit").origin == "argument"


def test_a_stated_integrator_other_than_rk4_is_not_compiled(tmp_path, capsys):
    """jit compiles the RK4 interval map: a stated CVODES or collocation integrator used to be
    refused for a jit the user never set ("jit=True compiles the RK4 interval map"), exit 2.
    (CVODES is only proposed here, not solved: its first solve at degree 3 takes minutes.)"""
    cvodes = design(load_model("chained-4"), {"certify": False, "integrator": "cvodes"}).settings
    assert cvodes.controller.jit is False and "'cvodes' is stated" in cvodes.origin("jit").why
    integrator = "collocation"
    d = design(load_model("chained-4"), {"certify": False, "integrator": integrator})
    o = d.settings.origin("jit")
    assert d.settings.controller.jit is False and o.origin == "proposed" and repr(integrator) in o.why
    assert d.controller.solve([0.5, 0.0, 0.0, 0.0, 0.0, 0.0]).value > 0
    report = d.report()
    assert "jit                 False" in report and f"the integrator {integrator!r} is stated" in report
    assert "steps               4 finite elements per interval" in report
    from designer.cli import main

    code = main(["controller", "chained-4", "--integrator", integrator, "--out", str(tmp_path / "c.py"), "--no-progress"])
    out, err = capsys.readouterr()
    assert code == 0 and (tmp_path / "c.py").exists(), err


def test_a_stated_iteration_limit_holds_for_the_cold_solves_too():
    car = design(load_model("car"), {"certify": False, "jit": False})  # its file states 500
    assert (car.settings.controller.max_iterations, car.settings.controller.cold_max_iterations) == (500, None)
    assert car.controller.solver_options(False)["ipopt"]["max_iter"] == 500
    stated = design(load_model("unicycle"), {"certify": False, "max_iterations": 40})
    assert stated.settings.controller.cold_max_iterations is None
    assert stated.settings.origin("cold_max_iterations").origin == "default"


MODELS = Path(__file__).resolve().parent.parent / "benchmarks" / "models"


def test_inputs_that_move_the_vehicle_slowly_get_their_speed_as_size():
    skid = load_model(str(MODELS / "skid-steer-wheels.toml"))  # r/2 = 0.05 m and r/b = 0.2 rad per rad/s
    d = design(skid, {"certify": False})
    assert d.settings.analysis.sizes == (1, 1, 1, 20, 20, 20, 20)  # x, y, theta; wl, wr; u1, u2
    assert d.settings.origin("sizes").origin == "proposed" and "20, 20" in d.settings.origin("sizes").why
    # an independent check of the weights: moving at 1 m/s (20 rad/s on both wheels) costs what 1 m of x does
    x, y, theta, wl, wr = d.control_model.states
    assert d.cost.subs({x: 1, y: 0, theta: 0, wl: 0, wr: 0, **dict.fromkeys(d.control_model.inputs, 0)}) == \
        d.cost.subs({x: 0, y: 0, theta: 0, wl: 20, wr: 0, **dict.fromkeys(d.control_model.inputs, 0)})
    # unit speeds (every library vehicle) propose nothing at degree 2, and a stated size is kept
    assert design(load_model("unicycle"), {"certify": False}).settings.origin("sizes").origin == "default"
    stated = design(skid, {"certify": False, "sizes": [1, 1, 1, 5, 5, 5, 5]}).settings
    assert stated.analysis.sizes == (1, 1, 1, 5, 5, 5, 5) and stated.origin("sizes").origin == "argument"



def test_an_input_behind_a_gain_gets_the_size_that_reaches_its_speed_in_a_second():
    """vdot = D u with D = (1/4, 2) (a force on a mass of 4, a torque on an inertia of 0.5; a
    new-user trial's unicycle, 1.2 cm short after its run with unit input sizes): the inputs'
    sizes are 4 and 1/2, and the closed loop is the one of unit gains, state for state."""
    import numpy as np

    from designer.model import model_from_toml

    text = (Path(__file__).parent / "models" / "north-unicycle.toml").read_text()
    d = design(model_from_toml(text), {"certify": False, "duration": 3})
    assert d.settings.analysis.sizes == (1, 1, 1, 1, 1, 4, sp.Rational(1, 2))
    assert "inputs 4, 1/2" in d.settings.origin("sizes").why and "over the gain D_j" in d.settings.origin("sizes").why
    unit = model_from_toml(text.replace("m = 4", "m = 1").replace("J = 0.5", "J = 1"))
    u = design(unit, {"certify": False, "duration": 3})
    assert u.settings.analysis.sizes is None  # unit gains, unit speeds: nothing proposed
    a, b = d.simulate(progress=False), u.simulate(progress=False)
    np.testing.assert_allclose(a.x, b.x, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(a.u * [0.25, 2.0], b.u, rtol=1e-6, atol=1e-9)  # the same accelerations


def test_the_speed_sizes_and_the_horizon_do_not_depend_on_where_the_vehicle_faces():
    """A long forklift parked facing south-west (a new-user trial) got velocity sizes sqrt(2)
    and a 98-interval horizon, facing east 1 and 138: cos and sin of -3 pi/4 are 0.707 each,
    while the vehicle moves its position at unit speed either way."""
    from designer.model import model_from_toml

    def forklift(heading):
        return model_from_toml(
            'name = "forklift"\nstates = ["x", "y", "theta", "phi"]\ninputs = ["v", "w"]\n[parameters]\nL = 3.2\n'
            '[kinematics]\nG = [["cos(theta)", 0], ["sin(theta)", 0], ["tan(phi)/L", 0], [0, 1]]\n'
            f'[setpoint]\ntheta = "{heading}"\n[bounds]\nphi = [-0.35, 0.35]\n'
            '[pose]\nposition = ["x", "y"]\nheading = "theta"\n')

    east, south_west = (design(forklift(h), {"certify": False}).settings for h in ("0", "-3*pi/4"))
    for name in ("horizon", "dt", "duration"):
        assert east.origin(name).origin == south_west.origin(name).origin == "proposed"
    assert (east.controller.horizon, east.controller.dt, east.closed_loop.duration) == (
        south_west.controller.horizon, south_west.controller.dt, south_west.closed_loop.duration)
    assert east.controller.horizon == 138  # two quarter turns at tan(0.35) / 3.2 = 0.114 rad/s
    assert east.analysis.sizes[-4:] == south_west.analysis.sizes[-4:] == (1, 1, 1, 1)  # v, w; u1, u2


def test_a_slight_steering_at_the_setpoint_does_not_set_the_speed():
    """A researcher's car with the steering state psi = tan(phi), parked at psi = 1e-3: its
    speed v1 moves theta at 1e-3 rad per metre there, and the rate gave v1 the size 1e3, its
    weight 1e-36 (rounded to 0 before, so the cost had no v1 term)."""
    from designer.model import model_from_toml

    def car(psi):
        return model_from_toml(
            'name = "car-tan"\nstates = ["x", "y", "theta", "psi"]\ninputs = ["v1", "v2"]\n'
            '[kinematics]\nG = [["cos(theta)", 0], ["sin(theta)", 0], ["psi", 0], [0, "1 + psi**2"]]\n'
            f'[setpoint]\npsi = {psi}\n[pose]\nposition = ["x", "y"]\nheading = "theta"\n')

    straight, slight = (design(car(p), {"certify": False}).settings.analysis.sizes for p in ("0", "1e-3"))
    assert straight[-4:] == (1, 1, 1, 1)
    assert slight[-4] == 1 and slight[-2] == 1  # v1 and its input u1
    # a steering that turns the car at a rate of the same order still counts
    assert design(car("0.5"), {"certify": False}).settings.analysis.sizes[-4] == 2
