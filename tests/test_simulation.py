"""Closed-loop simulation: exact cases, accuracy time on the fine grid, persistence, plots."""

from __future__ import annotations

import math

import numpy as np
import pytest
import sympy as sp

from designer.control.controller import ControllerSettings, build_controller
from designer.errors import SettingsError
from designer.model._model import Model
from designer.control.simulation import SimulationResult, simulate
from designer.symbolic.stage_cost import stage_cost

x, u = sp.symbols("x u")


def integrator_controller(**kwargs):
    plant = Model(name="integrator", states=(x,), inputs=(u,), f=sp.ImmutableMatrix([u]))
    return build_controller(plant, x**2 + u**2, ControllerSettings(dt=0.1, horizon=10, **kwargs))


def first_gain(dt: float = 0.1, N: int = 10) -> float:
    A, B, Q, S, R = 1.0, dt, dt, dt**2 / 2, dt + dt**3 / 3
    P = K = 0.0
    for _ in range(N):
        K = (S + B * P * A) / (R + B * P * B)
        P = Q + A * P * A - (S + B * P * A) ** 2 / (R + B * P * B)
    return K


@pytest.fixture(scope="module")
def integrator_run() -> SimulationResult:
    return simulate(integrator_controller(), [1.0], 2.0, accuracy={"x": 0.5}, progress=False)


def test_integrator_closed_loop_is_the_lqr_recursion(integrator_run):
    res = integrator_run
    K = first_gain()
    want = (1 - 0.1 * K) ** np.arange(21)
    np.testing.assert_allclose(res.x[:, 0], want, rtol=1e-9)
    np.testing.assert_allclose(res.u[:, 0], -K * want[:-1], rtol=1e-9)
    assert res.failures == 0 and np.all(np.diff(res.V) < 0)


def test_accuracy_time_is_found_inside_the_intervals(integrator_run):
    res = integrator_run
    K = first_gain()
    # x is linear in t inside an interval: x(t) = x_k (1 - K (t - t_k)); crossing 0.5 exactly:
    a = 1 - 0.1 * K
    k = int(np.floor(np.log(0.5) / np.log(a)))  # last sampling instant above 0.5
    xk = a**k
    exact = 0.1 * k + (1 - 0.5 / xk) / K
    assert 0.1 * k < exact < 0.1 * (k + 1)
    assert res.first_accuracy_time == pytest.approx(exact, abs=0.1 / 100 + 1e-12)
    assert res.fine_t.shape == (20 * 100 + 1,) and res.fine_x.shape == (20 * 100 + 1, 1)


def test_rk4_plant_agrees_with_cvodes(integrator_run):
    res = simulate(integrator_controller(), [1.0], 2.0, plant="rk4", substeps=10, accuracy={"x": 0.5}, progress=False)
    np.testing.assert_allclose(res.x, integrator_run.x, rtol=1e-10)


def test_save_load_and_csv(tmp_path, integrator_run):
    path = integrator_run.save(tmp_path / "run")
    back = SimulationResult.load(path)
    np.testing.assert_array_equal(back.x, integrator_run.x)
    np.testing.assert_array_equal(back.V, integrator_run.V)
    assert back.status == integrator_run.status
    assert back.first_accuracy_time == integrator_run.first_accuracy_time
    assert back.metadata["model"] == "integrator"
    lines = (tmp_path / "run.csv").read_text().splitlines()
    assert lines[0] == "t,x,u,V,iterations,solve_time,success"
    assert len(lines) == 1 + 21


def test_plots_return_figures(tmp_path, integrator_run):
    from matplotlib.figure import Figure

    from designer.products.plots import plot_values, save_figure

    for fig in (integrator_run.plot(), integrator_run.plot_value(), plot_values({"a": integrator_run, "b": integrator_run})):
        assert isinstance(fig, Figure)
    out = save_figure(integrator_run.plot(), tmp_path / "fig.png")
    assert out.stat().st_size > 1000
    # x' = u: its one state is not plotted as a velocity; the last panel, its distance over its tolerance
    assert [ax.get_ylabel() for ax in integrator_run.plot().axes] == ["states", "u", "value V",
                                                                      "|x - setpoint| / tolerance"]
    # the legend says the sampling and horizon where the run's metadata has them
    from dataclasses import replace

    bare = replace(integrator_run, metadata={})
    labels = [h.get_label() for h in plot_values({"a": integrator_run, "b": bare}).axes[0].get_legend().legend_handles]
    assert labels[0] == "a, dt = 0.1 s, N = 10 (T = 1 s)" and "b" in labels  # the fixture's N = 10


def test_the_extensions_velocities_get_their_own_panel(tmp_path):
    from designer import design, load_model

    d = design(load_model("unicycle"), {"certify": False, "horizon": 5})
    res = d.simulate(duration=0.3, progress=False)
    assert res.velocities == ("v1", "v2")  # d/dt v = D u
    fig = res.plot()
    assert [ax.get_ylabel() for ax in fig.axes] == ["states", "velocities", "inputs", "value V",
                                                    "|x - setpoint| / tolerance"]
    assert {t.get_text() for t in fig.axes[0].get_legend().get_texts()} == {"x", "y", "theta"}
    assert SimulationResult.load(res.save(tmp_path / "run")).velocities == ("v1", "v2")


def test_the_states_plot_draws_the_bounds_and_gives_unlike_inputs_a_panel_each():
    """A new user's rover: its force of 100 N flattened its steering input of 1 in one panel, and
    nothing showed the speed and steering-rate bounds it rode."""
    from dataclasses import replace

    from designer import design, load_model

    d = design(load_model("unicycle"), {"certify": False, "horizon": 5, "state_bounds": {"v1": (-0.2, 0.3)}})
    res = d.simulate(duration=0.3, progress=False)
    assert res.metadata["bounds"] == {"v1": [-0.2, 0.3]}  # every bound the controller enforced, JSON-able
    fig = res.plot()
    dashed = [ln.get_ydata()[0] for ln in fig.axes[1].get_lines() if ln.get_linestyle() == "--"]
    assert sorted(dashed) == [-0.2, 0.3]
    unlike = replace(res, u=res.u * np.array([100.0, 1.0]))
    assert [ax.get_ylabel() for ax in unlike.plot().axes][2:4] == ["u1", "u2"]
    # the last panel: every watched state over its tolerance, the tolerance at 1, the settling time
    ratios = fig.axes[-1].get_lines()
    assert len(ratios) == len(res.tolerances) + 1 + (res.settling_time is not None)


def test_interrupt_returns_the_partial_result():
    ctrl = integrator_controller()
    solve = ctrl.solve
    calls = []

    def interrupted(state, **kw):
        calls.append(1)
        if len(calls) == 4:
            raise KeyboardInterrupt
        return solve(state, **kw)

    ctrl.solve = interrupted
    res = simulate(ctrl, [1.0], 2.0, progress=False)
    assert res.interrupted and res.u.shape == (3, 1) and res.x.shape == (4, 1)
    assert res.fine_x.shape[0] == 3 * 100 + 1


def test_failures_are_counted_and_the_previous_plan_applied(diffdrive_model):
    model = diffdrive_model.second_order()
    cost = stage_cost([1, 2, 1, 1, 1], [1, 1], model.states, model.inputs)
    settings = ControllerSettings(dt=0.1, horizon=20, input_bounds={"u1": 0.2, "u2": 0.6}, max_iterations=3)
    res = simulate(build_controller(model, cost, settings), {"x": -1.5, "y": 0.75}, 0.5, progress=False)
    assert res.failures == res.summary()["failed_steps"] >= 4
    assert "failed steps" in str(res)
    assert np.all(np.abs(res.u[:, 0]) <= 0.2 + 1e-12)


def test_simulation_errors():
    ctrl = integrator_controller()
    with pytest.raises(SettingsError, match="duration must be a positive"):
        simulate(ctrl, [1.0], -1.0, progress=False)
    with pytest.raises(SettingsError, match="not a state"):
        simulate(ctrl, [1.0], 1.0, accuracy={"theta": 1.0}, progress=False)
    with pytest.raises(SettingsError, match="the start names"):
        simulate(ctrl, {"y": 1.0}, 1.0, progress=False)
    with pytest.raises(SettingsError, match="unknown plant integrator"):
        simulate(ctrl, [1.0], 1.0, plant="euler", progress=False)


def test_default_accuracy_watches_the_pose_states_present():
    res = simulate(integrator_controller(), [1e-4], 0.1, progress=False)
    assert res.accuracy == (("x", 1e-3),)
    assert res.first_accuracy_time == 0.0
    assert math.isfinite(res.wall_time)


@pytest.mark.parametrize(
    "argv, match",
    [
        (["simulate", "unicycle", "--start", "q=1"], r"start: 'q' is not a state; the states are x, y, theta, v1, v2"),
        (["simulate", "unicycle", "--start", "thta=1"], r"start: 'thta' is not a state \(did you mean 'theta'\?\)"),
        (["simulate", "diffdrive", "--horizon", "0"], r"--horizon must be an integer >= 1 \(the number of intervals N\)"),
        (["simulate", "diffdrive", "--horizon", "abc"], r"--horizon must be an integer >= 1 .*got 'abc'"),
        (["simulate", "diffdrive", "--dt", "-0.1"], "dt must be a positive sampling time"),
        (["simulate", "diffdrive", "--bounds", "u1=0.1:1"], r"bounds \[0.1, 1.0\] on input 'u1' exclude 0"),
        (["simulate", "car", "--start", "phi=2"], r"start: phi = 2 lies outside the bounds \[-1.0472, 1.0472\]"),
        (["simulate", "diffdrive", "--duration", "0"], "duration must be a positive"),
    ],
)
def test_cli_bad_input_is_one_line_and_exit_code_2(argv, match, capsys):
    import re

    from designer.cli import main

    assert main([*argv, "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("designer: error: ")
    assert re.search(match, err)


def _interrupting(error):
    """An ``on_step`` that presses Ctrl-C at step 3 and lets ``error`` surface, as CasADi's
    numpy conversion does when the interrupt lands inside it."""
    import os
    import signal

    def on_step(k, t, x, V):
        if k == 3:
            try:
                os.kill(os.getpid(), signal.SIGINT)
            except KeyboardInterrupt:
                raise error from None
    return on_step


def test_a_ctrl_c_seen_as_a_system_error_stops_and_keeps_the_run():
    from designer import design, load_model

    d = design(load_model("unicycle"), {"certify": False, "duration": 2})
    err = SystemError("<function DM.__array__> returned a result with an exception set")
    res = d.simulate(progress=False, on_step=_interrupting(err))
    assert res.interrupted and res.u.shape[0] == 3
    # without a Ctrl-C the same error is a real failure and propagates
    def broken(k, t, x, V):
        if k == 3:
            raise SystemError("something else")
    with pytest.raises(SystemError, match="something else"):
        d.simulate(progress=False, on_step=broken)


def test_deep_vehicles_are_judged_parked_at_one_centimetre():
    from designer import design, load_model
    from designer.control.simulation import ANGLE_TOLERANCE, LENGTH_TOLERANCE
    from designer.products.report import format_closed_loop
    from designer.proposal import COARSE_TOLERANCE

    deep = design(load_model("car-trailer-1"), {"certify": False})  # degree of nonholonomy 4
    tolerances = dict(deep.settings.closed_loop.state_tolerances)
    assert deep.settings.origin("state_tolerances").origin == "proposed"
    assert {tolerances[n] for n in ("x", "y", "v1")} == {COARSE_TOLERANCE} == {0.01}
    assert {tolerances[n] for n in ("phi", "theta0", "theta1", "v2")} == {ANGLE_TOLERANCE}  # v2: steering rate
    shallow = design(load_model("chained-4"), {"certify": False})  # degree 3: the defaults by kind
    assert shallow.settings.closed_loop.state_tolerances == ()
    assert shallow.settings.origin("state_tolerances").origin == "default"
    stated = design(load_model("car-trailer-1"), {"certify": False, "state_tolerances": {"x": 1e-3}})
    # the stated tolerance replaces the proposed one of x only: y and the speeds keep 1 cm
    assert dict(stated.settings.closed_loop.state_tolerances) == {**tolerances, "x": 1e-3}
    said = stated.settings.origin("state_tolerances")
    assert said.origin != "proposed" and "the states not named keep the proposed 0.01" in said.why
    # a run 5 mm off in x at the end: parked at 1 cm, not at 1 mm
    from designer.control.simulation import settling_time

    c = deep.controller
    names = [sym.name for sym in c.model.states]
    t = np.linspace(0.0, 2.0, 3)
    x = np.zeros((3, c.n))
    x[:, 0] = 0.005
    coarse = [tolerances[n] for n in names]
    fine = [ANGLE_TOLERANCE if tol == ANGLE_TOLERANCE else LENGTH_TOLERANCE for tol in coarse]
    assert settling_time(t, x, range(c.n), coarse, np.zeros(c.n)) == 0.0
    assert settling_time(t, x, range(c.n), fine, np.zeros(c.n)) is None
    run = SimulationResult(t=t, x=x, u=np.zeros((2, c.m)), V=np.array([2.0, 1.0]), iterations=np.ones(2, int),
                           solve_time=np.zeros(2), success=np.ones(2, bool), status=("ok", "ok"), fine_t=t, fine_x=x,
                           first_accuracy_time=None, accuracy=(), state_names=tuple(names),
                           input_names=tuple(u.name for u in c.model.inputs), setpoint=np.zeros(c.n), wall_time=0.0,
                           settling_time=0.0, tolerances=tuple(zip(names, coarse)))
    assert "parked" in format_closed_loop(run)
    assert ("within 0.01 (m, or m/s for a speed) on x, y, v1; 0.0175 rad (1 degree; per second for a rate) on phi, "
            "theta0, theta1, v2") in format_closed_loop(run)


def test_a_speed_is_judged_by_what_it_moves():
    """A speed is inside when nothing it moves moves by more than its tolerance a second: a
    car's steering rate in degrees per second, a wheel speed by the point it drives."""
    import sympy as sp
    from designer import load_model, model_from_toml
    from designer.control.simulation import ANGLE_TOLERANCE, LENGTH_TOLERANCE, default_tolerances

    car = load_model("car").second_order()
    assert dict(default_tolerances(car)) == {"x": LENGTH_TOLERANCE, "y": LENGTH_TOLERANCE, "theta": ANGLE_TOLERANCE,
                                             "phi": ANGLE_TOLERANCE, "v1": LENGTH_TOLERANCE, "v2": ANGLE_TOLERANCE}
    chained = load_model("chained-4").with_unit_actuation().second_order()
    assert set(dict(default_tolerances(chained)).values()) == {LENGTH_TOLERANCE}  # no angles at all
    assert set(dict(default_tolerances(load_model("car"))).values()) <= {LENGTH_TOLERANCE, ANGLE_TOLERANCE}
    # the linearization is read at the setpoint (theta = pi/2: v1 moves y only, v2 theta alone)
    x, y, th, v1, v2, u1, u2 = sp.symbols("x y theta v1 v2 u1 u2")
    from designer.model import Model

    m = Model(name="t", states=(x, y, th, v1, v2), inputs=(u1, u2), setpoint=(0, 0, sp.pi / 2, 0, 0),
              f=sp.ImmutableMatrix([v1 * sp.cos(th), v1 * sp.sin(th), v2, u1, u2 + v2 * 0]), parameters=())
    assert dict(default_tolerances(m))["v1"] == LENGTH_TOLERANCE and dict(default_tolerances(m))["v2"] == ANGLE_TOLERANCE
    # v2 moves x at 0.3 and theta at 1 (its own row, the damping -v2, aside): x's 1 mm a second binds
    m2 = Model(name="t", states=(x, y, th, v1, v2), inputs=(u1, u2), setpoint=(0, 0, 0, 0, 0),
               f=sp.ImmutableMatrix([v1 * sp.cos(th) + sp.Rational(3, 10) * v2, v1 * sp.sin(th), v2, u1, -v2 + u2]),
               parameters=())
    assert dict(default_tolerances(m2))["v2"] == pytest.approx(LENGTH_TOLERANCE / 0.3)
    # wheel speeds driving the robot at r/2 = 0.05 m and turning it r/b = 0.2 rad per radian
    from pathlib import Path

    skid = load_model(str(Path(__file__).resolve().parent.parent / "benchmarks" / "models" / "skid-steer-wheels.toml")
                      ).second_order()
    wheels = dict(default_tolerances(skid))
    assert wheels["wl"] == wheels["wr"] == pytest.approx(min(LENGTH_TOLERANCE / 0.05, ANGLE_TOLERANCE / 0.2))
    # the declared position is one coordinate: a unicycle facing south-west is judged as facing east
    text = ('name = "u"\nstates = ["x", "y", "theta"]\ninputs = ["v", "w"]\n[kinematics]\n'
            'G = [["cos(theta)", 0], ["sin(theta)", 0], [0, 1]]\n[setpoint]\ntheta = "{}"\n'
            '[pose]\nposition = ["x", "y"]\nheading = "theta"\n')
    east, south_west = (dict(default_tolerances(model_from_toml(text.format(h)).with_unit_actuation().second_order()))
                        for h in ("0", "-3*pi/4"))
    assert east == pytest.approx(south_west) and east["v"] == LENGTH_TOLERANCE


def test_failed_solves_after_settling_are_counted_apart(integrator_run):
    from dataclasses import replace

    from designer.products.report import format_closed_loop

    r = integrator_run
    success = np.ones(r.u.shape[0], bool)
    success[[1, -2, -1]] = False
    run = replace(r, success=success, settling_time=float(r.t[-3]))
    s = run.summary()
    assert (s["failed_steps"], s["failed_steps_after_settling"]) == (3, 2)
    assert f"failed solves: 3 of {r.u.shape[0]} (2 of them after the run settled); a failed step applies" in format_closed_loop(run)
    assert replace(run, settling_time=None).summary()["failed_steps_after_settling"] == 0


def test_a_declared_angle_is_judged_in_degrees(tmp_path):
    from designer import model_from_toml
    from designer.control.simulation import ANGLE_TOLERANCE, LENGTH_TOLERANCE, default_tolerances
    from designer.errors import ModelError

    text = """
name = "rolling coin"
states = ["x", "y", "theta", "phi"]
inputs = ["v1", "v2"]
[parameters]
r = 0.3
[kinematics]
G = [["r*cos(theta)", 0], ["r*sin(theta)", 0], [0, 1], [1, 0]]
[pose]
position = ["x", "y"]
heading = "theta"
"""
    path = tmp_path / "coin.toml"
    path.write_text(text)
    coin = model_from_toml(path)
    assert [s.name for s in coin.angle_states] == ["theta"]  # the rolling angle is in no sine or cosine
    path.write_text(text + 'angles = ["phi"]\n')
    coin = model_from_toml(path)
    assert [s.name for s in coin.angle_states] == ["theta", "phi"]
    tolerances = dict(default_tolerances(coin.with_unit_actuation().second_order()))
    assert tolerances["phi"] == ANGLE_TOLERANCE and tolerances["x"] == LENGTH_TOLERANCE
    assert tolerances["v2"] == ANGLE_TOLERANCE  # the turning rate moves theta only
    # the rolling rate (rad/s) moves x at r = 0.3 m per radian as well as phi: x's 1 mm a second
    assert tolerances["v1"] == pytest.approx(LENGTH_TOLERANCE / 0.3)
    for bad, match in (('angles = ["psi"]', "'psi', which is not a state"), ('angles = "phi"', "must be a list")):
        path.write_text(text + bad + "\n")
        with pytest.raises(ModelError, match=match):
            model_from_toml(path)


def _synthetic(V, x_end=0.0):
    from designer.control.simulation import SimulationResult

    K = len(V)
    x = np.zeros((K + 1, 1))
    x[-1] = x_end
    return SimulationResult(
        t=np.arange(K + 1.0), x=x, u=np.zeros((K, 1)), V=np.asarray(V, float),
        iterations=np.ones(K, int), solve_time=np.full(K, 0.01), success=np.ones(K, bool), status=("ok",) * K,
        fine_t=np.arange(K + 1.0), fine_x=x.copy(), first_accuracy_time=None, accuracy=(), state_names=("x",),
        input_names=("u",), setpoint=np.zeros(1), wall_time=1.0, tolerances=(("x", 1e-3),),
        metadata={"settings": {"horizon": 30, "dt": 1.0}, "planned_duration": float(K)},
    )


def test_a_stalled_run_is_told_and_not_sent_to_run_longer():
    """A trial's unicycle with an off-axle trailer held 0.17 m off, its value flat for 50 s of
    60, and the report said only that it fell at every step and to run longer."""
    from designer.products.report import format_closed_loop

    falling = [10.0 ** -k for k in range(4)]
    stalled = _synthetic(falling + [1e-3 * (1 - 1e-7 * k) for k in range(1, 13)], x_end=0.17)
    assert not stalled.settled and stalled.summary()["value_stalled_since"] == 3.0
    text = format_closed_loop(stalled)
    assert "stalled: from t = 3.00 s to the end the value fell by less than 0.1 %" in text
    assert "a longer run" not in text and "--horizon 60 --dt 1" in text
    assert "chatter" not in text  # its input stood still
    # a trial's towing robot held still with its torque swinging between its bounds at every step
    from dataclasses import replace

    swinging = replace(stalled, u=np.array([[0.5]] * 3 + [[(-1.0) ** k * 19.2] for k in range(13)]))
    assert "not at rest: its inputs chatter, u switching its sign at 12 of 12 steps (up to |u| = 19.2)" in \
        format_closed_loop(swinging)
    # still falling at the end: no stall, and a longer run is worth trying
    slow = _synthetic([10.0 ** -k for k in range(16)], x_end=0.17)
    assert slow.summary()["value_stalled_since"] is None
    assert "stalled" not in format_closed_loop(slow) and "a longer run (--duration 32)" in format_closed_loop(slow)
    # flat over less than a quarter of the run is not a stall
    assert _synthetic(falling * 3 + [1e-3] * 2, x_end=0.17).summary()["value_stalled_since"] is None
    assert "null controllable" not in text  # it moved before it stalled
    # a trial's x1' = u, x2' = x1^2 never moves (x2 cannot fall): no horizon is the remedy alone
    never = format_closed_loop(_synthetic([1.0 - 1e-9 * k for k in range(16)], x_end=0.1))
    assert "it never moved: if no horizon moves it, check that the approximation is null controllable" in never


def test_a_run_at_the_setpoint_has_the_value_zero_throughout(recwarn):
    from designer.products.report import format_closed_loop

    from dataclasses import replace

    still = replace(_synthetic([0.0] * 5), settling_time=0.0)
    assert still.settled and still.value_increase() == (0.0, 0)
    assert "value function: 0 throughout" in format_closed_loop(still)
    assert not [w for w in recwarn if issubclass(w.category, RuntimeWarning)]


def test_a_start_on_a_pole_of_the_model_is_refused_as_bad_input():
    """A car without [bounds] started at phi = pi/2: tan(phi) is 1.6e16 there in double
    precision, finite, and at rest f = G(q) v = 0; the plant then failed in the first interval
    and the report blamed the sampling time (found by a new-user trial)."""
    import math

    from designer import DomainError, design
    from designer.model import model_from_toml

    car = model_from_toml('name = "car"\nstates = ["x", "y", "theta", "phi"]\ninputs = ["v", "w"]\n'
                          '[kinematics]\nG = [["cos(theta)", 0], ["sin(theta)", 0], ["tan(phi)", 0], [0, 1]]\n')
    d = design(car, {"certify": False, "horizon": 5})
    with pytest.raises(DomainError, match=r"singular at the start .* 1\.63e\+16 per unit"):
        d.simulate(start={"phi": math.pi / 2}, duration=0.2, progress=False)
    assert d.simulate(start={"phi": 1.5}, duration=1.0, progress=False).u.shape[0] >= 1  # steep, not singular


def test_inside_for_less_than_one_sampling_interval_is_not_parked():
    """A trial's run settled at 149.85 s of 150 s with dt = 1 s, and exit 0: the controller
    had not acted once on the state inside."""
    from dataclasses import replace

    from designer.products.report import format_closed_loop

    run = _synthetic([1.0, 0.5, 0.2, 0.1, 0.05])  # dt = 1 s, 5 s
    assert replace(run, settling_time=4.0).summary()["settled"] is True  # one whole interval inside (a bool for JSON)
    late = replace(run, settling_time=4.85)
    assert late.settled is False and late.summary()["settled"] is False
    text = format_closed_loop(late)
    assert "DID NOT PARK within 5 s" in text
    assert "inside its tolerance from t = 4.85 s, less than one sampling interval (1 s) before the end" in text


def test_a_first_pose_time_at_speed_is_said_to_pass_through():
    """A trial's rolling coin crossed x = 0 at 1 m/s at 8.81 s and settled at 19.05 s; the report
    gave the paper's figure as 8.81 s with no word that the pose left its tolerance again."""
    from dataclasses import replace

    from designer.products.report import format_closed_loop

    run = _synthetic([1.0, 0.5, 0.2, 0.1, 0.05, 0.02])
    fine = np.array([[1.0], [0.0], [-0.5], [0.0005], [0.0], [0.0], [0.0]])  # through x = 0 at t = 1, back at 3
    run = replace(run, fine_x=fine, x=fine.copy(), accuracy=(("x", 1e-3),), first_accuracy_time=1.0, settling_time=3.0)
    assert run.settled
    assert "t = 1.00 s (passing through: the pose left its tolerance again; it stays inside from t = 3.00 s)" \
        in format_closed_loop(run)
    assert run.summary()["pose_settling_time"] == 3.0  # machine-readable as well (analysis.json, --json)
    # back inside at the last sample only (a run cut short): nothing says it stays there
    cut = np.array([[1.0], [0.0], [-0.5], [0.2], [0.1], [0.3], [0.0]])
    text = format_closed_loop(replace(run, fine_x=cut, x=cut.copy(), settling_time=None))
    assert "t = 1.00 s (passing through: the pose left its tolerance again; it is inside again at the end of the " \
        "run, from t = 6.00 s)" in text and "stays inside" not in text
    # reached and kept: the figure alone
    kept = replace(run, first_accuracy_time=3.0)
    assert "(the paper's figure): t = 3.00 s\n" in format_closed_loop(kept) + "\n"
    # the value plot's legend says the same
    import matplotlib

    matplotlib.use("Agg")
    from designer.products.plots import plot_values

    labels = [h.get_label() for h in plot_values({"run": run}).axes[0].get_legend().legend_handles]
    assert "first sub-mm, sub-degree pose, t = 1.00 s (passing through)" in labels
    labels = [h.get_label() for h in plot_values({"run": kept}).axes[0].get_legend().legend_handles]
    assert "first sub-mm, sub-degree pose, t = 3.00 s" in labels


def test_the_path_plot_spaces_poses_along_the_path_and_sizes_arrows_by_it():
    """A trial's robot turned on the spot (10 um of travel) under arrows of a 1 mm floor's size,
    and in other runs the poses spaced in time piled up on the setpoint."""
    import matplotlib

    matplotlib.use("Agg")
    from dataclasses import replace

    from designer.products.plots import _poses_along, plot_path

    x = np.concatenate([np.linspace(-1.0, 0.0, 10), np.zeros(90)])
    idx = _poses_along(x, np.zeros_like(x), 12)
    assert len(idx) >= 10 and sum(k >= 10 for k in idx) <= 1  # one pose after arriving, not 11
    assert _poses_along(np.zeros(5), np.zeros(5), 3) == [0, 2, 4]  # no travel: spaced in time
    K = 20
    tiny = np.zeros((K + 1, 3))
    tiny[:, 0] = np.linspace(-1e-5, 0.0, K + 1)
    tiny[:, 2] = np.linspace(3.0, 0.0, K + 1)
    run = replace(_synthetic([1.0] * K), x=tiny, fine_x=tiny, fine_t=np.arange(K + 1.0), state_names=("x", "y", "theta"),
                  setpoint=np.zeros(3), pose=("x", "y", "theta"))
    ax = plot_path(run).axes[0]
    extents = [max(p.get_extents().width, p.get_extents().height) for p in ax.patches]
    display = ax.transData.transform([[1e-5, 0.0]])[0, 0] - ax.transData.transform([[0.0, 0.0]])[0, 0]
    assert ax.patches and max(extents) < 0.5 * abs(display)  # each arrow far shorter than the 10 um path


def test_a_measured_state_the_controller_refuses_ends_the_run_and_keeps_it():
    """A trial's rolling ball crossed its pitch bound mid-run and the design stopped with exit 2
    and nothing written: a measured state the controller refuses ends the run as a plant
    failure does, kept, and not parked."""
    from designer.errors import DomainError
    from designer.products.report import format_closed_loop

    ctrl = integrator_controller(state_bounds={"x": 2})
    solve, calls = ctrl.solve, []

    def refusing(state, **kw):
        calls.append(1)
        if len(calls) == 3:
            raise DomainError("the state lies outside the domain: x = 9 is outside its bounds [-2, 2]")
        return solve(state, **kw)

    ctrl.solve = refusing
    res = simulate(ctrl, [1.0], 2.0, progress=False)
    assert res.u.shape[0] == 2 and not res.settled
    failure = res.metadata["plant_failure"]
    assert failure.startswith("the controller cannot solve from the state measured at t = 0.2 s") and "x = 9" in failure
    assert "x = 9" in format_closed_loop(res)


def test_solves_that_stop_on_a_tiny_step_at_the_tolerance_are_not_failures():
    # a kinematic AUV (not in the library): from about 17 s on Ipopt stops its solves on a tiny
    # step with the iterate feasible to 1e-17 and stationary to 1.1e-13 (tol 1e-13); they counted
    # as failed solves (111 of 200) and set off the restarts
    from pathlib import Path

    from designer import design, load_model
    from designer.control._solver_status import AT_TOLERANCE

    d = design(load_model(str(Path(__file__).parent / "models" / "auv.toml")), {"certify": False, "duration": 24})
    result = d.simulate(progress=False)
    assert result.failures == 0
    assert any(st.endswith(AT_TOLERANCE) for st in result.status)
    assert result.value_falls


def test_steps_longer_than_dt_say_when_the_nlp_was_not_compiled():
    """A trial's `designer simulate --integrator collocation` ran 100 times slower than the
    compiled RK4 and nothing said compilation was off."""
    from dataclasses import replace

    from designer.products.report import format_closed_loop

    run = _synthetic([1.0, 0.5, 0.2])
    slow = replace(run, solve_time=np.full(3, 2.0))  # dt = 1 s
    said = {
        "collocation": "(the NLP was not compiled: only the RK4 integrator is, and this run used collocation)",
        "rk4": "(the NLP was not compiled: --jit compiles it with gcc, for the RK4 integrator only)",
    }
    for integrator, words in said.items():
        meta = {**run.metadata, "settings": {"horizon": 30, "dt": 1.0, "jit": False, "integrator": integrator}}
        assert f"steps took longer than dt {words}" in format_closed_loop(replace(slow, metadata=meta))
    # compiled, or in time: nothing to say about compiling
    compiled = {**run.metadata, "settings": {"horizon": 30, "dt": 1.0, "jit": True, "integrator": "rk4"}}
    assert "not compiled" not in format_closed_loop(replace(slow, metadata=compiled))
    uncompiled = {**run.metadata, "settings": {"horizon": 30, "dt": 1.0, "jit": False, "integrator": "rk4"}}
    assert "not compiled" not in format_closed_loop(replace(run, metadata=uncompiled))
