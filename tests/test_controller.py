"""The SymPy->CasADi bridge and the MPC controller against hand-computable cases."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
import sympy as sp

from designer.control._casadi import to_casadi, to_casadi_function
from designer.control.controller import ControllerSettings, build_controller
from designer.errors import DomainError, ModelError, SettingsError
from designer.model._model import Actuation, Model
from designer.symbolic.stage_cost import stage_cost

x, u = sp.symbols("x u")


def integrator_model() -> Model:
    return Model(name="integrator", states=(x,), inputs=(u,), f=sp.ImmutableMatrix([u]))


def diffdrive() -> Model:
    X, Y, th, v1, v2, u1, u2, m, J = sp.symbols("x y theta v1 v2 u1 u2 m J")
    G = sp.Matrix([[sp.cos(th), 0], [sp.sin(th), 0], [0, 1]])
    return Model(
        name="diffdrive",
        states=(X, Y, th),
        inputs=(v1, v2),
        parameters=((m, 2), (J, 1)),
        G=G,
        actuation=Actuation(D=(1 / m, 1 / J), inputs=(u1, u2)),
    )


def riccati(dt: float, N: int) -> tuple[float, float]:
    """Feedback gain and value coefficient of the first stage for xdot = u, l = x^2 + u^2.

    With a zero-order hold the integrated cost is exactly quadratic:
    ``int_0^dt (x + u t)^2 + u^2 dt = dt x^2 + dt^2 x u + (dt + dt^3/3) u^2``.
    """
    A, B, Q, S, R = 1.0, dt, dt, dt**2 / 2, dt + dt**3 / 3
    P = 0.0
    for _ in range(N):
        K = (S + B * P * A) / (R + B * P * B)
        P = Q + A * P * A - (S + B * P * A) ** 2 / (R + B * P * B)
    return K, P


# -- bridge -------------------------------------------------------------------------


def test_bridge_whitelist_matches_sympy():
    a, b = sp.symbols("a b")
    exprs = [
        sp.sin(a) * sp.cos(b) + sp.tan(a / 3),
        sp.exp(a) * sp.log(b) + sp.sqrt(b),
        sp.atan(a) + sp.atan2(a, b) + sp.Abs(a - b),
        sp.sinh(a) + sp.cosh(b) + sp.tanh(a * b),
        a**4 + b ** sp.Rational(3, 2) + sp.pi * a / 7 + a**-2 + sp.E,
    ]
    F = to_casadi_function(exprs, [[a, b]], "F")
    point = {a: 0.3, b: 1.7}
    got = np.array(F([0.3, 1.7])).ravel()
    want = [float(e.subs(point)) for e in exprs]
    np.testing.assert_allclose(got, want, rtol=1e-14)


def test_bridge_substitutes_parameters_and_powers_of_negative_bases():
    a, m = sp.symbols("a m")
    e = to_casadi((a**12) / m, {a: ca.SX(-0.5)}, {m: sp.Rational(1, 4)})
    assert float(ca.evalf(e)) == pytest.approx(4 * 0.5**12, rel=1e-15)


def test_bridge_rejects_unknown_symbols_and_functions():
    a, b = sp.symbols("a b")
    with pytest.raises(ModelError, match="'b'.*neither a state"):
        to_casadi_function([a + b], [[a]], "F")
    with pytest.raises(ModelError, match="cannot translate.*supported functions"):
        to_casadi_function([sp.gamma(a)], [[a]], "F")


# -- hand-computable optimum -------------------------------------------------------


@pytest.mark.parametrize("solver", ["ipopt", "fatrop", "sqpmethod"])
def test_single_integrator_matches_riccati(solver):
    dt, N = 0.1, 10
    ctrl = build_controller(integrator_model(), x**2 + u**2, ControllerSettings(dt=dt, horizon=N, solver=solver))
    K, P = riccati(dt, N)
    sol = ctrl.solve([1.0])
    assert sol.success
    assert sol.u[0] == pytest.approx(-K, abs=1e-9)
    assert sol.value == pytest.approx(P, rel=1e-9)
    assert sol.x_pred.shape == (N + 1, 1) and sol.u_pred.shape == (N, 1)
    # the warm-started second solve is the same problem from another state
    sol2 = ctrl.solve([0.5])
    assert sol2.u[0] == pytest.approx(-0.5 * K, abs=1e-9)


@pytest.mark.parametrize("integrator", ["cvodes", "collocation"])
def test_other_integrators_agree_with_rk4(integrator):
    settings = ControllerSettings(dt=0.1, horizon=10, integrator=integrator)
    sol = build_controller(integrator_model(), x**2 + u**2, settings).solve([1.0])
    K, P = riccati(0.1, 10)
    assert sol.u[0] == pytest.approx(-K, abs=1e-7)
    assert sol.value == pytest.approx(P, rel=1e-7)


def test_sampled_cost_is_the_rectangle_rule():
    # cost dt (x_k^2 + u_k^2) per interval: Riccati recursion with Q = R = dt, S = 0
    dt, N = 0.1, 10
    settings = ControllerSettings(dt=dt, horizon=N, cost_rule="sampled")
    sol = build_controller(integrator_model(), x**2 + u**2, settings).solve([1.0])
    P = 0.0
    for _ in range(N):
        K = dt * P / (dt + dt * P * dt)
        P = dt + P - (dt * P) ** 2 / (dt + dt * P * dt)
    assert sol.u[0] == pytest.approx(-K, abs=1e-9) and sol.value == pytest.approx(P, rel=1e-9)


def test_compiled_interval_map_gives_the_same_optimum():
    settings = ControllerSettings(dt=0.1, horizon=10, jit=True)
    assert not settings.expanded  # the NLP calls the compiled F
    ctrl = build_controller(integrator_model(), x**2 + u**2, settings)
    K, P = riccati(0.1, 10)
    sol = ctrl.solve([1.0])
    assert sol.u[0] == pytest.approx(-K, abs=1e-9) and sol.value == pytest.approx(P, rel=1e-9)


def test_without_a_c_compiler_jit_falls_back_to_the_same_problem_uncompiled(monkeypatch):
    import shutil

    real = shutil.which
    monkeypatch.setattr(shutil, "which", lambda name, *a, **k: None if name == "gcc" else real(name, *a, **k))
    with pytest.warns(UserWarning, match="gcc, which is not on PATH: the controller runs uncompiled"):
        ctrl = build_controller(integrator_model(), x**2 + u**2, ControllerSettings(dt=0.1, horizon=10, jit=True))
    assert not ctrl.jit
    K, P = riccati(0.1, 10)
    sol = ctrl.solve([1.0])
    assert sol.u[0] == pytest.approx(-K, abs=1e-9) and sol.value == pytest.approx(P, rel=1e-9)


def test_a_measured_state_past_a_bound_is_steered_back():
    """The plant is where it is: a trial's rolling ball left the prediction past its pitch bound by
    6e-4 rad, and the design stopped with exit 2.  A start must lie inside."""
    ctrl = build_controller(integrator_model(), x**2 + u**2, ControllerSettings(state_bounds={"x": 2}))
    assert ctrl.solve([2.0 + 1e-9]).success
    sol = ctrl.solve([2.05])  # within PAST_BOUND max(1, |bound|) = 0.1 of it
    assert sol.success and np.all(np.abs(sol.x_pred[1:]) <= 2 + 1e-6) and sol.x_pred[0, 0] == 2.05
    with pytest.raises(DomainError, match="steered back from up to 0.05 max"):
        ctrl.solve([2.5])  # far past it the model may not hold (a steering angle beyond pi/2)
    with pytest.raises(DomainError, match="start inside the bounds"):
        ctrl.check_state([2.0 + 1e-9])  # a start must lie inside


def test_input_bounds_are_respected_and_active():
    settings = ControllerSettings(dt=0.1, horizon=10, input_bounds={"u": 0.3})
    sol = build_controller(integrator_model(), x**2 + u**2, settings).solve([1.0])
    assert np.all(np.abs(sol.u_pred) <= 0.3 + 1e-10)
    assert sol.u[0] == pytest.approx(-0.3, abs=1e-8)


def test_state_bounds_hold_along_the_prediction():
    # a shifted setpoint x = 1 is reached from 0 without overshooting x <= 0.6 on the way
    plant = integrator_model().with_setpoint({"x": 0.5})
    settings = ControllerSettings(dt=0.1, horizon=15, state_bounds={"x": (-1, 0.6)}, input_bounds={"u": 5})
    sol = build_controller(plant, (x - 0.5) ** 2 + u**2, settings).solve([0.0])
    assert np.all(sol.x_pred <= 0.6 + 1e-9)
    assert sol.u[0] > 0


def test_first_guess_is_not_zero_input():
    ctrl = build_controller(integrator_model(), x**2 + u**2, ControllerSettings(input_bounds={"u": (-1, 2)}))
    U = ctrl._split(ctrl._cold_guess(np.array([1.0])))[1]
    assert np.all(U != 0) and np.all((U > -1) & (U < 2))


def test_failed_solve_applies_the_shifted_previous_plan():
    ctrl = build_controller(
        diffdrive().second_order(),
        stage_cost([1, 2, 1, 1, 1], [1, 1], diffdrive().second_order().states, diffdrive().second_order().inputs),
        ControllerSettings(dt=0.1, horizon=20, input_bounds={"u1": 0.2, "u2": 0.6}, max_iterations=3),
    )
    first = ctrl.solve([-1.5, 0.75, 0, 0, 0])
    second = ctrl.solve(first.x_pred[1])
    assert not second.success
    np.testing.assert_allclose(second.u, first.u_pred[1])


def test_a_solve_past_its_time_limit_is_a_failed_step_with_the_shifted_plan():
    model = diffdrive().second_order()
    cost = stage_cost([1, 2, 1, 1, 1], [1, 1], model.states, model.inputs)
    settings = ControllerSettings(dt=0.1, horizon=20, input_bounds={"u1": 0.2, "u2": 0.6}, warm_start="primal",
                                  time_limit=1e-6)
    ctrl = build_controller(model, cost, settings)
    assert "max_wall_time" not in ctrl.solver_options(warm=False)["ipopt"]  # the first solve, from rest
    first = ctrl.solve([-1.5, 0.75, 0, 0, 0])
    assert first.success
    second = ctrl.solve(first.x_pred[1])
    assert not second.success and "WallTime" in second.status
    np.testing.assert_allclose(second.u, first.u_pred[1])


def test_the_jit_nlp_maps_one_compiled_interval_over_the_horizon():
    """F.map(N) in the MX NLP gives the same problem as N calls of F (and as the SX NLP)."""
    model = diffdrive().second_order()
    cost = stage_cost([1, 2, 1, 1, 1], [1, 1], model.states, model.inputs)
    base = dict(dt=0.1, horizon=15, input_bounds={"u1": 0.2, "u2": 0.6})
    sx = build_controller(model, cost, ControllerSettings(**base))
    mx = build_controller(model, cost, ControllerSettings(**base, expand=False))
    rng = np.random.default_rng(3)
    w = rng.normal(size=sx._w.shape[0])
    nlp_sx = ca.Function("g", [sx._nlp["x"], sx._nlp["p"]], [sx._nlp["f"], sx._nlp["g"]])
    nlp_mx = ca.Function("g", [mx._nlp["x"], mx._nlp["p"]], [mx._nlp["f"], mx._nlp["g"]])
    p = np.append(rng.normal(size=5), 1.0)
    for a, b in zip(nlp_sx(w, p), nlp_mx(w, p)):
        np.testing.assert_allclose(np.array(a), np.array(b), rtol=1e-12, atol=1e-12)
    x0 = [-1.5, 0.75, 0, 0, 0]
    np.testing.assert_allclose(sx.solve(x0).u, mx.solve(x0).u, atol=1e-8)


def test_value_decreases_along_the_diffdrive_closed_loop():
    model = diffdrive().second_order()
    cost = stage_cost([1, 2, 1, 1, 1], [1, 1], model.states, model.inputs)
    settings = ControllerSettings(dt=0.1, horizon=60, input_bounds={"u1": 0.2, "u2": "pi/5"})
    ctrl = build_controller(model, cost, settings)
    xk = np.array([-1.5, 0.75, 0, 0, 0])
    values = []
    for _ in range(15):
        sol = ctrl.solve(xk)
        assert sol.success
        values.append(sol.value)
        assert np.all(np.abs(sol.u_pred[:, 0]) <= 0.2 + 1e-10)
        xk = np.array(ctrl.F(xk, sol.u)[0]).ravel()
    assert np.all(np.diff(values) < 0)
    assert values[0] == pytest.approx(13.7545, rel=1e-4)


# -- errors -----------------------------------------------------------------------------


def test_driftless_models_are_refused_with_a_fix():
    kin = diffdrive()
    with pytest.raises(ModelError, match=r"second_order\(\)"):
        build_controller(kin, x**2, ControllerSettings())
    bare = Model(name="bare", states=kin.states, inputs=kin.inputs, G=kin.G)
    with pytest.raises(ModelError, match=r"no \[actuation\] section, which a controller of the second-order extension"):
        build_controller(bare, x**2, ControllerSettings())


def test_the_missing_actuation_hint_works_when_followed(tmp_path):
    """The example the message gives, pasted into the model file, gives a controller."""
    import re

    from designer import analyze
    from designer.errors import MissingActuation

    text = (
        'name = "u"\nstates = ["x", "y", "theta"]\ninputs = ["v1", "v2"]\n'
        '[kinematics]\nG = [["cos(theta)", 0], ["sin(theta)", 0], [0, 1]]\n'
    )
    with pytest.raises(MissingActuation) as info:
        analyze(load_model_text(tmp_path, text)).control_model
    section = re.search(r"\[actuation\] D = (\[.*?\]), inputs = (\[.*?\])", str(info.value))
    fixed = text + f"[actuation]\nD = {section.group(1)}\ninputs = {section.group(2)}\n"
    a = analyze(load_model_text(tmp_path, fixed))
    assert [s.name for s in a.control_model.states] == ["x", "y", "theta", "v1", "v2"]
    assert info.value.field == "actuation"


def load_model_text(folder, text):
    from designer import load_model

    path = folder / "m.toml"
    path.write_text(text, encoding="utf-8")
    return load_model(str(path))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"dt": 0}, "dt must be a positive"),
        ({"dt": -0.1}, "dt must be a positive"),
        ({"horizon": 0}, "horizon N must be a positive integer"),
        ({"horizon": 2.5}, "horizon N must be a positive integer"),
        ({"integrator": "euler"}, "unknown integrator 'euler'"),
        ({"cost_rule": "trapezoid"}, "unknown cost_rule 'trapezoid'"),
        ({"solver": "snopt"}, "unknown solver 'snopt'"),
        ({"input_bounds": {"u": (1, -1)}}, "lower bound 1.0 must be below"),
        ({"input_bounds": {"u": -2}}, "must be positive"),
        ({"warm_start": "maybe"}, "warm_start must be one of"),
        ({"integrator": "cvodes", "expand": True}, "expand=True needs a symbolic integrator"),
        ({"integrator": "cvodes", "jit": True}, "jit=True compiles the RK4 interval map"),
        ({"jit": True, "expand": True}, "expand=True would inline"),
        ({"time_limit": 0}, "time_limit must be a positive"),
        ({"time_limit": 0.1, "solver": "fatrop"}, "time_limit stops a solve through Ipopt"),
    ],
)
def test_invalid_settings(kwargs, match):
    with pytest.raises(SettingsError, match=match):
        ControllerSettings(**kwargs)


def test_bounds_that_exclude_the_setpoint():
    with pytest.raises(SettingsError, match="exclude 0"):
        build_controller(integrator_model(), x**2 + u**2, ControllerSettings(input_bounds={"u": (0.1, 1)}))
    with pytest.raises(SettingsError, match="exclude its setpoint value 0"):
        build_controller(integrator_model(), x**2 + u**2, ControllerSettings(state_bounds={"x": (1, 2)}))
    with pytest.raises(SettingsError, match="not inputs of the model"):
        build_controller(integrator_model(), x**2 + u**2, ControllerSettings(input_bounds={"w": 1}))


def test_start_outside_the_domain():
    ctrl = build_controller(integrator_model(), x**2 + u**2, ControllerSettings(state_bounds={"x": 2}))
    with pytest.raises(DomainError, match="outside its bounds"):
        ctrl.check_state([3.0])  # a start (solve() takes it: a measured state is where the plant is)
    with pytest.raises(DomainError, match="not finite"):
        ctrl.solve([math.nan])
    phi, v = sp.symbols("phi v")
    pole = Model(name="pole", states=(phi,), inputs=(v,), f=sp.ImmutableMatrix([v / (1 - phi)]))
    with pytest.raises(DomainError, match="not defined at the start"):
        build_controller(pole, phi**2 + v**2, ControllerSettings()).solve([1.0])


def test_cost_in_foreign_symbols_is_refused():
    z = sp.Symbol("z1")
    with pytest.raises(ModelError, match="not states or inputs"):
        build_controller(integrator_model(), z**2 + u**2, ControllerSettings())


def test_an_option_the_solver_does_not_know_is_a_settings_error():
    settings = ControllerSettings(dt=0.1, horizon=5, solver="fatrop", solver_options={"acceptable_tol": 1e-6})
    ctrl = build_controller(integrator_model(), x**2 + u**2, settings)
    with pytest.raises(SettingsError, match=r"'acceptable_tol' is not an option of fatrop") as info:
        ctrl.solve([1.0])
    assert info.value.field == "solver_options"
