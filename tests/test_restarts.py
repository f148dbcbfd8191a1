"""Restarts: steps that do not decrease the value solve manoeuvre guesses too.

The car with a trailer under the settings proposed until 2026-12-17 (sizes ``a^(r_i)``, a
primal warm start, no speed bounds: :data:`STALLING`) stands still 0.5 m short of the setpoint
in a local optimum of (6) (issue 9); the state below is where a closed loop of that
controller stalled.  (Under today's proposal, sizes from the pure displacements, its first
solve already manoeuvres: tests/test_displacements.py.)
"""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from sympy import Rational

from designer import SettingsError, design, load_model
from designer.proposal import IPOPT_ACCEPTABLE
from designer.control._restarts import manoeuvre_guesses
from designer.control.controller import PAST_BOUND
from designer.control.settings import ControllerSettings
from designer.control.simulation import SimulationResult
from designer.products.codegen import write_controller_module

BENCHMARK_MODELS = Path(__file__).resolve().parents[1] / "benchmarks" / "models"
STALL = np.array([0.4864, -0.0715, 0.1341, -0.0244, -0.2024, 0.0, 0.0])  # x, y, phi, theta0, theta1, v1, v2
_A = Rational(1, 1000)
STALLING = {
    "certify": False,
    "sizes": [_A, _A, _A**2, _A**3, _A**4, 1, 1, 1, 1],
    "warm_start": "primal",
    "state_bounds": {},
    "solver_options": dict(IPOPT_ACCEPTABLE),
    "terminal_rest": False,  # proposed from degree 3 on since 2026-12-25
    # the stall is flat: compiled and uncompiled derivatives, rounded apart, part its first input by 3e-6
    "jit": False,
}


def _double_integrator(dt):
    def rollout(x0, U):
        X, x = [], np.array(x0, float)
        for u in U:
            x = np.array([x[0] + dt * x[1] + dt * dt / 2 * u[0], x[1] + dt * u[0]])
            X.append(x)
        return np.array(X)
    return rollout


def test_guesses_follow_the_dynamics_and_the_bounds():
    dt, N = 0.5, 40
    rollout = _double_integrator(dt)
    x = np.array([0.3, 0.0])
    ub = np.array([np.inf, 0.05])  # a speed bound most of the wider manoeuvres break
    guesses = manoeuvre_guesses(x, np.zeros((N, 1)), rollout, N, dt, (np.array([-np.inf]), np.array([np.inf])), (-ub, ub), 5)
    assert 1 <= len(guesses) <= 5
    for X, U in guesses:
        assert X.shape == (N + 1, 2) and U.shape == (N, 1)
        np.testing.assert_array_equal(X[0], x)
        np.testing.assert_allclose(X[1:], rollout(x, U))
        assert np.all(np.abs(X[1:, 1]) <= 0.05)
        # zero-mean velocity profiles: the speed comes back to where it started
        assert abs(X[-1, 1] - x[1]) < 1e-9
        assert np.ptp(U) > 0


def test_guesses_are_drawn_from_the_state():
    dt, N = 0.5, 20
    rollout = _double_integrator(dt)
    bounds = (np.array([-np.inf]), np.array([np.inf]))
    box = (np.full(2, -np.inf), np.full(2, np.inf))
    a = manoeuvre_guesses(np.array([0.3, 0.0]), np.zeros((N, 1)), rollout, N, dt, bounds, box, 3)
    b = manoeuvre_guesses(np.array([0.3, 0.0]), np.zeros((N, 1)), rollout, N, dt, bounds, box, 3)
    c = manoeuvre_guesses(np.array([0.31, 0.0]), np.zeros((N, 1)), rollout, N, dt, bounds, box, 3)
    assert len(a) == 3
    for (_, Ua), (_, Ub) in zip(a, b):
        np.testing.assert_array_equal(Ua, Ub)  # a serial run and a Dask worker draw the same
    assert not np.allclose(a[0][1], c[0][1])


def test_input_bounds_scale_and_limit_the_guesses():
    dt, N = 0.5, 20
    rollout = _double_integrator(dt)
    lo, hi = np.array([-0.01]), np.array([0.01])
    box = (np.full(2, -np.inf), np.full(2, np.inf))
    for _, U in manoeuvre_guesses(np.zeros(2), np.zeros((N, 1)), rollout, N, dt, (lo, hi), box, 4):
        assert np.all(U >= lo) and np.all(U <= hi)


def test_guesses_may_start_past_a_bound_the_plan_rides():
    # a plan that holds the speed at its bound, rolled out from a state measured a little past
    # it: every guess crosses the bound, and only the box widened by PAST_BOUND keeps any
    dt, N = 0.5, 20
    rollout = _double_integrator(dt)
    x = np.array([0.0, 0.0501])
    ub = np.array([np.inf, 0.05])
    inputs = (np.array([-np.inf]), np.array([np.inf]))
    assert manoeuvre_guesses(x, np.zeros((N, 1)), rollout, N, dt, inputs, (-ub, ub), 3) == []
    wide = ub + PAST_BOUND * np.maximum(1.0, ub)
    assert len(manoeuvre_guesses(x, np.zeros((N, 1)), rollout, N, dt, inputs, (-wide, wide), 3)) == 3


def test_a_rolling_ball_at_its_pitch_bound_restarts():
    # the trial's plate-ball system: at its third step the plan rides the pitch bound 1.2, and
    # rolled out from the measured state every manoeuvre guess crossed it by 4e-4; none was
    # solved and the value rose by a factor 2.85 (2026-12-25)
    # (the speed bounds proposed until then, read at the setpoint: today's are tighter)
    bounds = {"beta": (-1.2, 1.2), "wx": (-5, 5), "wy": (-3, 3)}
    d = design(load_model(BENCHMARK_MODELS / "rolling-ball.toml"), {"certify": False, "duration": 1.0,
                                                                    "state_bounds": bounds})
    r = d.simulate(progress=False)
    # every guess solved where restarts were tried, and one of them applied (the steps moved with
    # the NLP in deviations from the setpoint (0.3, -0.2): the 2nd and 4th, since 2026-12-25)
    tried = np.flatnonzero(r.restarts)
    assert tried.size and np.all(r.restarts[tried] == d.settings.controller.restarts) and r.restarted.any()
    assert r.value_falls and np.all(np.diff(r.V) < 0)


@pytest.mark.parametrize("changes, message", [
    ({"restarts": -1}, "restarts"), ({"restarts": 2.5}, "restarts"), ({"restarts": True}, "restarts"),
    ({"restart_decrease": 0}, "restart_decrease"), ({"restart_decrease": 1.5}, "restart_decrease"),
])
def test_bad_restart_settings(changes, message):
    with pytest.raises(SettingsError, match=message):
        ControllerSettings(**changes)


def test_proposed_for_deep_vehicles_only():
    deep = design(load_model("car-trailer-1"), {"certify": False})
    assert deep.settings.controller.restarts > 0
    assert deep.settings.origin("restarts").origin == "proposed"
    shallow = design(load_model("unicycle"), {"certify": False})
    assert shallow.settings.controller.restarts == 0
    paper = design(load_model("car"), {"certify": False})
    assert paper.settings.controller.restarts == 0  # the paper's controller solves once per step
    assert paper.settings.origin("restarts").origin == "model file"  # stated in its file: it is of degree 3
    third = design(load_model("chained-4"), {"certify": False})  # degree of nonholonomy 3
    assert third.settings.controller.restarts > 0 and third.settings.origin("restarts").origin == "proposed"


def test_restart_leaves_the_local_optimum_of_standing_still(tmp_path):
    d = design(load_model("car-trailer-1"), STALLING)  # restarts = 6, proposed
    c = d.controller
    first = c.solve(STALL)
    # the first solve stays where it is: its plan is (nearly) the vehicle standing still
    still = c.value_of(np.tile(STALL, (c.N + 1, 1)), np.zeros((c.N, c.m)))
    assert first.value == pytest.approx(still, rel=1e-3)
    assert np.ptp(first.x_pred[:, 0]) < 0.01
    second = c.solve(STALL)  # the vehicle has not moved
    # no decrease from standing still: six manoeuvres are solved and a lower optimum kept
    assert second.restarts == 6 and second.restarted and second.success
    assert second.value < 0.8 * first.value
    assert np.ptp(second.x_pred[:, 0]) > 0.05  # it moves
    assert second.value == pytest.approx(c.value_of(second.x_pred, second.u_pred), rel=1e-9)

    # the generated module restarts the same way (its guesses are the library's code)
    path = write_controller_module(c, tmp_path / "trailer.py")
    spec = importlib.util.spec_from_file_location("trailer", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.RESTARTS == 6
    ctrl = module.Controller()
    np.testing.assert_allclose(ctrl.step(STALL), first.u, atol=1e-6)
    np.testing.assert_allclose(ctrl.step(STALL), second.u, atol=1e-6)
    assert ctrl.last_value == pytest.approx(second.value, rel=1e-6)

    # the next warm solve follows the restarted plan
    third = c.solve(second.x_pred[1])
    assert third.value < second.value


def test_summary_and_files_keep_the_restarts(tmp_path):
    K = 3
    res = SimulationResult(
        t=np.arange(K + 1.0), x=np.zeros((K + 1, 1)), u=np.zeros((K, 1)), V=np.array([3.0, 2.0, 1.0]),
        iterations=np.ones(K, int), solve_time=np.ones(K), success=np.ones(K, bool), status=("ok",) * K,
        fine_t=np.arange(K + 1.0), fine_x=np.zeros((K + 1, 1)), first_accuracy_time=None, accuracy=(),
        state_names=("x",), input_names=("u",), setpoint=np.zeros(1), wall_time=1.0,
        restarts=np.array([0, 6, 6]), restarted=np.array([False, True, False]),
    )
    s = res.summary()
    assert (s["restart_steps"], s["restart_solves"], s["restarted_steps"]) == (2, 12, 1)
    back = SimulationResult.load(res.save(tmp_path / "run"))
    np.testing.assert_array_equal(back.restarts, [0, 6, 6])
    np.testing.assert_array_equal(back.restarted, [False, True, False])
    old = SimulationResult(**{**res.__dict__, "restarts": None, "restarted": None})
    assert old.summary()["restart_steps"] == 0
    from designer.products.report import format_closed_loop

    line = next(ln for ln in format_closed_loop(res).splitlines() if "restarts" in ln)
    assert "at 2 steps" in line and "12 other initial guesses" in line and "found at 1 of 2" in line
    assert not [ln for ln in format_closed_loop(old).splitlines() if "restarts" in ln]


def test_fruitless_restarts_back_off(monkeypatch):
    d = design(load_model("unicycle"), {"certify": False, "restarts": 2, "horizon": 5})
    c = d.controller
    tried = []

    def nothing_lower(x, plan, value):
        tried.append(step)
        return None, 2, 0, 0.0

    monkeypatch.setattr(c, "_restart", nothing_lower)
    monkeypatch.setattr(c, "_decreased", lambda success, value: False)  # no step decreases enough
    x = np.array([-0.5, 0.2, 0.0, 0.0, 0.0])
    for step in range(16):
        sol = c.solve(x)
        assert sol.restarts == (2 if step in tried else 0) and not sol.restarted
    # the first solve has nothing to compare with; then waits of 1, 2, 4 and 8 steps
    assert tried == [1, 3, 6, 11]
    c.reset()
    tried.clear()
    for step in range(3):
        c.solve(x)
    assert tried == [1]


def test_shifted_plan_is_kept_when_the_solve_ends_above_it(monkeypatch):
    from dataclasses import replace

    from designer.control._fallbacks import KEPT_SHIFT_STATUS
    from designer.control.controller import MPCController

    d = design(load_model("unicycle"), {"certify": False, "restarts": 1})
    c = d.controller
    first = c.solve([-0.3, 0.1, 0.0, 0.0, 0.0])
    x1 = first.x_pred[1]
    # the shifted plan rolled out from the predicted state is the plan's own tail: its cost is
    # V minus the first interval's, plus the repeated last interval
    kept = c._rolled_shift(x1, c._shifted(x1))
    X, U = first.x_pred, first.u_pred
    tail = c.value_of(np.vstack([X[1:], kept.w[-c.n:][None, :]]), np.vstack([U[1:], U[-1:]]))
    assert kept.value == pytest.approx(tail, rel=1e-9)
    assert kept.value < first.value
    # a solve that ends above the plan it started from (here at standing still, which the
    # shifted plan is below): the shifted plan is applied instead
    real = MPCController._attempt
    still = c._join(np.tile(x1, (c.N + 1, 1)), np.zeros((c.N, c.m)))
    monkeypatch.setattr(MPCController, "_attempt", lambda self, *a, **k: replace(real(self, *a, **k), w=still))
    second = c.solve(x1)
    assert second.kept_shift and second.status == KEPT_SHIFT_STATUS and second.success
    assert second.value == pytest.approx(kept.value, rel=1e-9)
    np.testing.assert_allclose(second.u, U[1])


def _unicycle_after_one_step():
    """A unicycle's controller after its first solve from x0, the state x1 it predicts next, the
    previous plan shifted and rolled out from there, and the optimum a converged solve finds."""
    from designer.control.controller import MPCController

    d = design(load_model("unicycle"), {"certify": False, "restarts": 1})
    c = d.controller
    x0 = [-0.3, 0.1, 0.0, 0.0, 0.0]
    first = c.solve(x0)
    x1 = first.x_pred[1]
    shifted = c._rolled_shift(x1, c._shifted(x1))
    optimum = MPCController._attempt(c, x1, c._shifted(x1)["w"], True)
    return c, x0, first, x1, shifted, optimum


def test_a_failed_solves_iterate_is_applied_where_it_is_below_the_shifted_plan(monkeypatch):
    from dataclasses import replace

    from designer.control._fallbacks import ITERATE_APPLIED, KEPT_SHIFT_STATUS
    from designer.control.controller import MPCController

    c, x0, first, x1, shifted, optimum = _unicycle_after_one_step()
    real = MPCController._attempt
    assert optimum.success and optimum.value < shifted.value

    def failing(iterate):
        def attempt(self, *a, **k):
            return replace(real(self, *a, **k), w=iterate, status="Maximum_Iterations_Exceeded", success=False)
        return attempt

    # the solve "fails" at an iterate near its optimum: that plan, rolled out from x1, is applied
    monkeypatch.setattr(MPCController, "_attempt", failing(optimum.w))
    c.reset()
    c.solve(x0)
    got = c.solve(x1)
    assert not got.success and got.status == "Maximum_Iterations_Exceeded" + ITERATE_APPLIED
    assert got.value == pytest.approx(optimum.value, rel=1e-6) and got.value < shifted.value
    np.testing.assert_allclose(got.u, c._split(optimum.w)[1][0])
    np.testing.assert_allclose(got.x_pred[1:], c._states_after(x1, got.u_pred))  # it satisfies the dynamics
    # an iterate above the shifted plan (standing still): the shifted plan is applied
    still = c._join(np.tile(x1, (c.N + 1, 1)), np.zeros((c.N, c.m)))
    monkeypatch.setattr(MPCController, "_attempt", real)
    c.reset()
    c.solve(x0)
    monkeypatch.setattr(MPCController, "_attempt", failing(still))
    got = c.solve(x1)
    assert not got.success and got.status == "Maximum_Iterations_Exceeded"
    assert got.value == pytest.approx(shifted.value, rel=1e-9)
    np.testing.assert_allclose(got.u, first.u_pred[1])
    assert KEPT_SHIFT_STATUS not in got.status


def test_the_generated_module_applies_a_failed_solves_iterate_too(tmp_path):
    from designer.control._fallbacks import ITERATE_APPLIED

    d = design(load_model("unicycle"), {"certify": False, "restarts": 1})
    path = write_controller_module(d.controller, tmp_path / "uni.py")
    spec = importlib.util.spec_from_file_location("uni", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.ITERATE_APPLIED == ITERATE_APPLIED
    ctrl = module.Controller()
    x0 = np.array([-0.3, 0.1, 0.0, 0.0, 0.0])
    ctrl.step(x0)
    x1 = ctrl.last_plan[0][1]
    real = ctrl._solver

    class Failing:  # the converged optimum, reported as the iteration limit
        def __init__(self, solver):
            self.solver = solver

        def __call__(self, **kw):
            return self.solver(**kw)

        def stats(self):
            return {"return_status": "Maximum_Iterations_Exceeded", "success": False}

    ctrl._solver = lambda warm: Failing(real(warm))
    u = ctrl.step(x1, allow_failure=True)
    assert not ctrl.last_success and ctrl.last_status == "Maximum_Iterations_Exceeded" + ITERATE_APPLIED
    # the same input as the library's converged solve from x1
    c = d.controller
    c.solve(x0)
    np.testing.assert_allclose(u, c.solve(x1).u, atol=1e-6)


def test_the_generated_module_continues_a_failed_solve_too(tmp_path):
    from designer.control._fallbacks import CONTINUED

    d = design(load_model("unicycle"), {"certify": False, "restarts": 1})
    spec = importlib.util.spec_from_file_location("uni", write_controller_module(d.controller, tmp_path / "uni.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    ctrl = module.Controller()
    x0 = np.array([-0.3, 0.1, 0.0, 0.0, 0.0])
    ctrl.step(x0)
    x1 = ctrl.last_plan[0][1]
    still = module._join(np.tile(x1, (module.N + 1, 1)), np.zeros((module.N, 2)))
    real, calls = ctrl._solve, []

    def failing_once(warm, *a):  # the warm solve "fails" at standing still; continued, it is real
        res, stats = real(warm, *a)
        calls.append(warm)
        if len(calls) == 1:
            res, stats = dict(res, x=still), {"return_status": "Maximum_Iterations_Exceeded", "success": False}
        return res, stats

    ctrl._solve = failing_once
    ctrl._restart = lambda x, plan, value: None
    ctrl._last_applied = (1e-12, 1.0)  # every plan of the step would raise the value
    u = ctrl.step(x1)
    assert len(calls) == 2 and all(calls) and ctrl.last_success
    assert CONTINUED + " (1 solves)" in ctrl.last_status
    c = d.controller
    c.solve(x0)
    np.testing.assert_allclose(u, c.solve(x1).u, atol=1e-6)  # the library's converged solve from x1


def test_the_shifted_plan_may_brake_in_its_new_last_interval(tmp_path):
    from designer.control._brake import brake_map

    d = design(load_model("diffdrive"), {"certify": False, "restarts": 1, "horizon": 10})
    c = d.controller
    brake = brake_map(d.analysis.control_model)
    assert brake.states == (3, 4)  # v1, v2 of the extension, d/dt v = D u
    assert brake_map(design(load_model("boat"), {"certify": False}).analysis.control_model) is None  # drift
    x = np.array([0.1, -0.2, 0.3, 0.4, -0.5])
    u = brake.input(x, c.settings.dt)
    np.testing.assert_allclose(np.array(c.F(x, u)[0]).ravel()[3:], 0.0, atol=1e-12)  # stopped in one interval
    # a plan still driving at its end: braking its new last interval costs less than repeating it
    first = c.solve([-0.3, 0.1, 0.0, 0.0, 0.0])
    x1 = first.x_pred[1]
    shifted = c._shifted(x1)
    U = c._split(shifted["w"])[1]
    U[-1] = [2.0, -2.0]
    shifted["w"] = c._join(c._split(shifted["w"])[0], U)
    repeated = c._rolled(x1, U, shifted["scale"], shifted, "repeated")
    kept = c._rolled_shift(x1, shifted)
    assert kept.value < repeated.value
    # it ends slower (at rest where the input bounds allow the braking input)
    assert np.linalg.norm(kept.w[-c.n:][3:]) < np.linalg.norm(repeated.w[-c.n:][3:])
    # the generated module chooses the same tail
    path = write_controller_module(c, tmp_path / "dd.py")
    spec = importlib.util.spec_from_file_location("dd", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.BRAKE_STATES == [3, 4]
    ctrl = module.Controller()
    res, value, _, _ = ctrl._rolled_shift(x1, shifted)
    assert value == pytest.approx(kept.value, rel=1e-9)
    np.testing.assert_allclose(np.array(res["x"]).ravel(), kept.w, atol=1e-12)


def test_standing_still_is_applied_where_the_solve_ends_above_it(monkeypatch):
    """A converged solve is valued by its inputs rolled out from the state (an "acceptable" end
    leaves dynamics gaps), and standing still is a candidate: at the floor of the cost of the
    robot towing two trailers the solves ended at plans dearer than standing still."""
    from dataclasses import replace

    from designer.control._fallbacks import REST_STATUS
    from designer.control.controller import MPCController

    d = design(load_model("unicycle"), {"certify": False, "restarts": 1})
    c = d.controller
    x0 = np.array([-0.3, 0.1, 0.0, 0.0, 0.0])  # at rest: v = w = 0
    real = MPCController._attempt
    optimum = real(c, x0, c._cold_guess(x0), False)
    X, U = c._split(optimum.w)
    # its states moved off the dynamics (gaps), its value as if they held: the rolled-out inputs count
    gapped = c._join(X + 1e-3, U)
    monkeypatch.setattr(MPCController, "_attempt", lambda self, *a, **k: replace(real(self, *a, **k), w=gapped,
                                                                                 value=0.0))
    got = c.solve(x0)
    rolled = np.vstack([x0, c._states_after(x0, got.u_pred)])
    assert got.value == pytest.approx(c.value_of(rolled, got.u_pred), rel=1e-12) and got.value > 0
    # inputs that drive away: standing still costs N dt l(x0, 0) (the integrand is constant), and is applied
    away = c._join(np.tile(x0, (c.N + 1, 1)), np.full((c.N, c.m), 0.5))
    monkeypatch.setattr(MPCController, "_attempt", lambda self, *a, **k: replace(real(self, *a, **k), w=away))
    c.reset()
    got = c.solve(x0)
    assert got.status == REST_STATUS and got.success
    np.testing.assert_array_equal(got.u_pred, 0.0)
    rest = c.N * c.settings.dt * float(c.l(x0, np.zeros(c.m)))
    assert got.value == pytest.approx(rest, rel=1e-9)


def test_fallback_plans_are_proposed_at_every_degree_and_the_paper_vehicles_apply_their_solutions():
    from designer.errors import SettingsError

    unicycle = design(load_model("unicycle"), {"certify": False}).settings  # degree 2: no restarts
    assert unicycle.controller.restarts == 0 and unicycle.controller.compares_plans
    assert unicycle.origin("fallbacks").origin == "proposed"
    for name in ("diffdrive", "boat", "car"):  # the paper's controller: its solution, or the shifted plan
        s = design(load_model(name), {"certify": False}).settings.controller
        assert s.fallbacks is False and not s.compares_plans, name
    # left out, it follows the restarts (the library's own default)
    from designer.control.controller import ControllerSettings

    assert ControllerSettings(restarts=2).compares_plans and not ControllerSettings().compares_plans
    with pytest.raises(SettingsError, match="fallbacks must be true or false"):
        ControllerSettings(fallbacks=1)
    # the generated module states the resolved choice
    from designer.products.codegen import render_controller_module

    d = design(load_model("unicycle"), {"certify": False, "fallbacks": False})
    assert "\nFALLBACKS = False\n" in render_controller_module(d.controller)


def test_a_failed_solve_is_continued_where_every_plan_would_raise_the_value(monkeypatch):
    from dataclasses import replace

    from designer.control._fallbacks import CONTINUED, CONTINUATIONS
    from designer.control.controller import MPCController

    c, x0, first, x1, shifted, optimum = _unicycle_after_one_step()
    real = MPCController._attempt
    still = c._join(np.tile(x1, (c.N + 1, 1)), np.zeros((c.N, c.m)))
    calls = []

    def failing_once(self, *a, **k):  # the warm solve "fails" at standing still; continued, it is real
        calls.append(a[2])
        found = real(self, *a, **k)
        return replace(found, w=still, status="Maximum_Iterations_Exceeded", success=False) if len(calls) == 1 else found

    monkeypatch.setattr(MPCController, "_attempt", failing_once)
    monkeypatch.setattr(MPCController, "_restart", lambda self, x, plan, value: (None, 0, 0, 0.0))
    # every plan of the step would rise: the previous value is below even the optimum from x1
    c._last_applied = (optimum.value / 2, 1.0)
    got = c.solve(x1)
    assert 2 <= len(calls) <= 1 + CONTINUATIONS and all(calls[1:])  # warm-started, from the iterate
    assert got.success and CONTINUED in got.status
    assert got.value == pytest.approx(optimum.value, rel=1e-6) and got.value < shifted.value
    np.testing.assert_allclose(got.x_pred[1:], c._states_after(x1, got.u_pred), atol=1e-9)
    # where the step's lowest plan does not rise, nothing is continued
    monkeypatch.setattr(MPCController, "_attempt", real)
    found = replace(optimum, success=False)
    assert c._continued(x1, found, shifted, before=shifted.value * 1.01) == (found, shifted, 0, 0.0)
    run = SimulationResult(
        t=np.arange(3.0), x=np.ones((3, 1)), u=np.zeros((2, 1)), V=np.array([2.0, 1.0]), iterations=np.ones(2, int),
        solve_time=np.ones(2), success=np.ones(2, bool), status=("ok", "Solve_Succeeded" + CONTINUED + " (1 solves)"),
        fine_t=np.arange(3.0), fine_x=np.ones((3, 1)), first_accuracy_time=None, accuracy=(), state_names=("x",),
        input_names=("u",), setpoint=np.zeros(1), wall_time=1.0)
    assert run.summary()["continued_steps"] == 1
    from designer.products.report import format_closed_loop

    assert "continued: at 1 step a failed solve" in format_closed_loop(run)
