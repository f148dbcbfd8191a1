"""Proposed speed bounds from degree 3 on (``designer.proposal.SPEED_BOUNDED``).

The robot with an off-axle trailer of ``benchmarks/models/`` (degree of nonholonomy 3)
planned, without them, 20 m/s from rest into a point where it then stood still for good.
"""

from pathlib import Path

import numpy as np
import pytest

from designer import design, load_model
from designer.proposal import RANGE_PER_INTERVAL

OFF_AXLE = Path(__file__).resolve().parent.parent / "benchmarks" / "models" / "off-axle-trailer.toml"


def test_the_first_plan_of_the_off_axle_trailer_keeps_to_the_speed_bounds():
    d = design(load_model(str(OFF_AXLE)), {"certify": False})
    speed = 1 / d.settings.controller.dt
    assert dict(d.settings.controller.state_bounds) == {"v": (-speed, speed), "w": (-speed, speed)}
    c = d.controller
    names = [sym.name for sym in c.model.states]
    start = np.array(c.setpoint, float)
    for name, value in d.start:
        start[names.index(name)] = value
    plan = c.solve(start)
    assert plan.success
    assert np.max(np.abs(plan.x_pred[:, 4:])) <= speed * (1 + 1e-6)
    # the same first solve without them drives several times faster
    free = design(load_model(str(OFF_AXLE)), {"certify": False, "state_bounds": {}}).controller
    assert np.max(np.abs(free.solve(start).x_pred[:, 4:])) > 2 * speed


LONG_CAR = Path(__file__).resolve().parent / "models" / "long-car.toml"  # wheelbase 2.5 m, |phi| <= 0.5


def test_a_bounded_steering_crosses_a_quarter_of_its_range_per_interval():
    """|phi| <= 0.5 in [bounds]: the steering rate w moves phi at rate 1, so |w| <= 1 / 4 / dt.
    With |w| <= 1 / dt the steering swung its whole range in one interval and overshot the bound
    between the samples, to 0.75 rad, until tan(phi) blew up at pi/2 and the plant failed."""
    d = design(load_model(str(LONG_CAR)), {"certify": False})
    dt = d.settings.controller.dt
    bounds = dict(d.settings.controller.state_bounds)
    names = [sym.name for sym in d.controller.model.states]
    assert d.controller.x_ub[names.index("phi")] == pytest.approx(0.5)  # the model's, kept
    assert bounds["w"] == pytest.approx((-RANGE_PER_INTERVAL / dt, RANGE_PER_INTERVAL / dt))
    assert bounds["v"] == pytest.approx((-1 / dt, 1 / dt))  # moves no bounded state
    result = d.simulate(duration=12, progress=False)
    assert result.metadata.get("plant_failure") is None
    phi = result.fine_x[:, names.index("phi")]
    assert 0.45 < np.max(np.abs(phi)) <= 0.5 * 1.2  # it steers to the bound, and between the samples hardly past it
    # what passed the bound between the samples is said, with how far
    left = result.metadata.get("bounds_left_between_samples", {})
    if np.max(np.abs(phi)) > 0.5 * (1 + 1e-6):
        assert left["phi"] == pytest.approx([phi.min(), phi.max(), -0.5, 0.5])
        from designer.products.report import format_closed_loop

        assert f"phi from {phi.min():.4g} to {phi.max():.4g} (bounds -0.5, 0.5)" in format_closed_loop(result)
        from designer.products.proof import proof_sketch

        tex = proof_sketch(d.analysis, controller_settings=d.settings.controller, controller=d.controller, result=result)
        assert f"$\\phi$ ranged over\n$[{phi.min():.4g}, {phi.max():.4g}]$ against $[-0.5, 0.5]$" in tex
    else:
        assert "phi" not in left


def test_a_run_that_stopped_says_how_far_it_got_and_the_proof_does_not_claim_it(tmp_path):
    from designer.products.proof import proof_sketch
    from designer.products.report import format_closed_loop

    d = design(load_model(str(LONG_CAR)), {"certify": False})  # parked facing north: theta = pi/2
    result = d.simulate(duration=4, progress=False)  # too short to park
    text = format_closed_loop(result)
    assert "DID NOT PARK within 4 s" in text and "(--duration 8)" in text
    tex = proof_sketch(d.analysis, controller_settings=d.settings.controller, controller=d.controller, result=result)
    assert r"\title{Proof sketch: an MPC for the long car (its closed loop did not park)}" in tex
    assert r"|\theta - \frac{\pi}{2}| = " in tex  # the deviation from the setpoint, not the angle itself
    # a Ctrl-C after every state was inside: said as such, and not as "the pose alone"
    unicycle = design(load_model("unicycle"), {"certify": False})

    def stop(step, t, x, value):
        if t > 45:
            raise KeyboardInterrupt

    stopped = unicycle.simulate(duration=100, progress=False, on_step=stop)
    text = format_closed_loop(stopped)
    assert "DID NOT PARK within 45.2 s of 100 s (interrupted)" in text
    assert "every state inside its tolerance from t = 35.05 s until the interruption" in text
    assert "the pose alone" not in text and "try:" not in text
    # its pose reached 1 mm at 23.02 s and left it again: the paper's figure says so
    assert "t = 23.02 s (passing through: the pose left its tolerance again; it stays inside from t = 34.23 s)" in text


def test_a_plant_that_left_its_domain_is_said_with_what_to_try(monkeypatch):
    """A trial's long car, under the old speed bound |w| <= 1 / dt, steered past pi/2 between two
    samples and the plant failed there.  Which interval fails moves with every change of the
    numerics (8.6 s until the loop carried deviations, 2026-12-25): the plant fails here at its
    43rd interval, as CVODES fails there, and the words are what is tested."""
    from designer.control import simulation
    from designer.products.report import format_closed_loop

    real = simulation._plant

    def failing(*args, **kwargs):
        P, calls = real(*args, **kwargs), []

        def plant(x, u):
            calls.append(1)
            if len(calls) == 43:
                raise RuntimeError("Error in Function::call for 'plant' [IntegratorInternal] at .../integrator.cpp:\n"
                                   "CVODES returned \"CV_TOO_MUCH_WORK\": failed at t = 0.13")
            return P(x, u)
        return plant

    monkeypatch.setattr(simulation, "_plant", failing)
    settings = {"certify": False, "restarts": 0, "start": {"x": -1.5, "y": 0.75}}
    result = design(load_model(str(LONG_CAR)), settings).simulate(duration=12, progress=False)
    text = format_closed_loop(result)
    assert "DID NOT PARK within 8.4 s of 12 s (the plant failed)" in text
    assert "the plant left the model's domain between two samples" in text and "--state-bounds" in text
    assert "try:" not in text  # a longer run would not help


def test_a_state_far_past_its_bound_ends_the_run_with_what_to_try(monkeypatch):
    """The same trial's settings (|w| <= 1 / dt, a horizon of 6 s, no restarts or fallback plans,
    plans in motion): the steering ends 0.97 rad past its bound 0.5 at a sample."""
    from designer import proposal
    from designer.products.report import format_closed_loop

    monkeypatch.setattr(proposal, "RANGE_PER_INTERVAL", 100.0)
    settings = {"certify": False, "horizon": 30, "dt": 0.2, "restarts": 0, "fallbacks": False,
                "terminal_rest": False, "start": {"x": -1.5, "y": 0.75}}
    result = design(load_model(str(LONG_CAR)), settings).simulate(duration=12, progress=False)
    text = format_closed_loop(result)
    assert "(the plant failed)" in text and "the controller cannot solve from the state measured at t = " in text
    assert "is outside its bounds [-0.5, 0.5]" in text and "--state-bounds" in text
    assert "try:" not in text


def test_a_bounded_steering_lengthens_the_horizon_to_two_quarter_turns():
    """The long car turns its heading at tan(0.5) / 2.5 = 0.219 rad/s at most: pi of it takes
    14.4 s, longer than the 6 s proposed at its degree, with which it stood still 1.06 m off."""
    d = design(load_model(str(LONG_CAR)), {"certify": False})
    c = d.settings.controller
    rate = np.tan(0.5) / 2.5
    assert c.dt == pytest.approx(6.0 / 30)  # the degree's sampling time, more intervals
    assert c.horizon == int(np.ceil(np.pi / rate / c.dt))
    assert c.horizon * c.dt >= np.pi / rate
    assert d.settings.origin("horizon").origin == "proposed"
    assert "two quarter turns of theta" in d.settings.origin("horizon").why
    assert d.settings.closed_loop.duration == pytest.approx(60.0 * c.horizon * c.dt / 6.0)
    # a tighter turn keeps the degree's horizon: the front-wheel car turns at sin(pi/3) rad/s
    front = design(load_model(str(OFF_AXLE.parent / "front-wheel-car.toml")), {"certify": False}).settings
    assert front.controller.horizon * front.controller.dt == pytest.approx(6.0)
    assert "quarter turns" not in front.origin("horizon").why


def test_an_asymmetric_bound_is_read_over_its_whole_range():
    import dataclasses

    import sympy as sp

    from designer.proposal import _turning_time

    model = load_model(str(LONG_CAR))
    asymmetric = dataclasses.replace(model, state_bounds=((model.states[3], sp.Interval(-0.2, 0.6)),))
    turn = _turning_time(asymmetric)
    assert turn.state == "theta" and turn.bounded == ("phi",)
    assert turn.rate == pytest.approx(np.tan(0.6) / 2.5, rel=1e-9)  # the wider side
    assert turn.time == pytest.approx(np.pi / turn.rate)
    assert _turning_time(load_model("unicycle")) is None  # nothing bounded


def test_the_long_car_parks_with_the_proposed_settings():
    """As `designer design tests/models/long-car.toml` with no flags: exit 0 (settled at 114 s, from 1.5 m
    behind and 0.75 m beside its parking pose; at 132 s from 1.5 m beside it, before 2026-12-25)."""
    d = design(load_model(str(LONG_CAR)), {"certify": False})
    result = d.simulate(progress=False)
    summary = result.summary()
    assert summary["settled"], summary["out_of_tolerance"]
    assert summary["value_falls"]


def test_the_reason_names_a_state_s_range_only_where_a_state_is_bounded():
    """A trial's rolling coin, no state bounded, read "... and a quarter of a bounded state's range"."""
    from designer import design, load_model

    free = design(load_model("chained-4"), {"certify": False}).settings.origin("state_bounds").why
    assert free.startswith("speeds of at most one unit (a metre, a radian) per sampling interval (|v1| <= ")
    assert "quarter" not in free


def test_stated_state_bounds_say_which_proposed_speed_bounds_they_drop():
    """A stated ``state_bounds`` is the whole set: bounding the trailer's angle alone leaves the
    speeds free, and the design says so with the setting that keeps them, which then works."""
    d = design(load_model(str(OFF_AXLE)), {"certify": False, "state_bounds": {"theta1": 1.0}})
    assert dict(d.settings.controller.state_bounds) == {"theta1": (-1.0, 1.0)}
    speed = 1 / d.settings.controller.dt
    [note] = [n for n in d.notes if "replace" in n]
    assert f"|v| <= {speed:g}, |w| <= {speed:g} are not bounded" in note
    keep = note.split("state them too: state_bounds = ")[1].rstrip(".")
    import ast

    kept = design(load_model(str(OFF_AXLE)), {"certify": False, "state_bounds": ast.literal_eval(keep)})
    assert dict(kept.settings.controller.state_bounds) == {
        "theta1": (-1.0, 1.0), "v": (-speed, speed), "w": (-speed, speed)}
    assert not [n for n in kept.notes if "replace" in n]
    # a model file's own set is deliberate (the paper's car bounds no speed): no note
    assert not [n for n in design(load_model("car"), {"certify": False}).notes if "replace" in n]


BALL = Path(__file__).resolve().parent.parent / "benchmarks" / "models" / "rolling-ball.toml"


def test_the_rates_are_read_wherever_the_vehicle_may_turn():
    """The rolling ball's pitch rate is ``-sin(alpha) wx + cos(alpha) wy``: at the setpoint
    (alpha = 0) only wy moves it, but once the yaw has turned wx does too.  Read at the setpoint
    alone, the bounds (|wx| <= 5, |wy| <= 3) let the pitch reach 1.52 between the samples against
    its bound 1.2, by a pole at pi/2."""
    d = design(load_model(str(BALL)), {"certify": False})
    dt = d.settings.controller.dt
    bounds = dict(d.settings.controller.state_bounds)
    quarter = RANGE_PER_INTERVAL * 2.4 / dt  # a quarter of the pitch's range per interval
    assert bounds["wx"] == pytest.approx(bounds["wy"]) and bounds["wx"][1] == pytest.approx(quarter / np.sqrt(2))
    # independently: the fastest pitch rate the bounds allow, over every yaw, is that quarter
    alpha = np.linspace(-np.pi, np.pi, 3601)
    w = bounds["wx"][1]
    fastest = np.max(np.abs(np.sin(alpha)) * w + np.abs(np.cos(alpha)) * w)
    assert fastest == pytest.approx(quarter, rel=1e-6)
