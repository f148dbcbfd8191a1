"""The MPC controller: the optimal control problem (6) as a CasADi NLP.

:func:`build_controller` turns a model with drift (the second-order extension (5)
of a kinematic model, or a model like the boat (16)) and a stage cost (7) into an
:class:`MPCController`.  Its :meth:`MPCController.solve` returns a frozen
:class:`Solution` for one measured state.

Transcription (theory note, Sections 10 and 11):

* multiple shooting with ``N`` intervals of length ``dt`` and a zero-order hold on
  the input;
* on each interval the dynamics and the stage cost are integrated together (the
  cost as a quadrature state), with RK4 (``steps`` sub-steps), CVODES or
  collocation;
* decision variables and constraints are ordered stage by stage
  (``x0, u0, x1, u1, ..., xN``; per stage the dynamics gap first), the layout
  fatrop needs and that also suits Ipopt;
* the integral of the stage cost over an interval is the integrator's quadrature
  (default) or a rectangle rule (``cost_rule``);
* with ``jit`` the interval map is compiled to C and called once per interval from an
  MX NLP (exact Hessians at machine-code speed, compiled in seconds whatever ``N``);
* input box bounds, optional state bounds on ``x1 ... xN``;
* the NLP's states are the deviations from the setpoint, through the interval map ``F_dev``
  of the model moved there in SymPy: a state near ``x = 2`` is known to ``4e-16`` only in
  absolute numbers, above the solver's tolerance once the dilation has scaled its gaps;
* with ``variable_scaling = "dilation"`` the solver works on the states and inputs divided
  by their sizes at the measured state (:meth:`MPCController.sizes`, the dilation of the
  homogeneous approximation), the same problem in numbers of order one;
* warm start from the previous solution shifted by one interval (primal and,
  for Ipopt, dual); the very first guess respects the bounds and is not ``u = 0``
  (a stationary point of the parking problem).
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, replace
from functools import cached_property
from typing import Mapping, Sequence

import casadi as ca
import numpy as np
import sympy as sp

from ._brake import brake_map
from ._centred import centred_model
from ._casadi import to_casadi_function
from ._fallbacks import ITERATE_APPLIED, FallbackPlans, _Attempt, bound_margin, widened_box
from ._restarts import manoeuvre_guesses
from ._scaling import axis_cost, dilation_sizes
from ._sigint import _SigintWatch
from ._solver_status import _raise_for_solver_option, converged
from ._stages import compiled_stage_functions, structured_nlp
from ._transcription import compiled, has_compiler, interval_map_of
from .settings import INTEGRATORS, SOLVERS, ControllerSettings
from ..errors import DomainError, MissingActuation, ModelError, SettingsError
from ..model._model import Model

__all__ = ["ControllerSettings", "MPCController", "Solution", "build_controller", "INTEGRATORS", "SOLVERS"]

#: A start where the dynamics' derivatives exceed this is on a pole of the model (tan(pi/2)
#: is 1.6e16 in double precision): the plant would fail in the first interval.
SINGULAR_SLOPE = 1e12
#: How far past a state bound (relative to ``max(1, |bound|)``) a measured state is still solved
#: from: a plant that leaves the prediction, by model error or between samples, is steered back
#: (a trial's rolling ball crossed its pitch bound 1.2 by 6e-4 rad, and the run stopped); far
#: past a bound the model may not hold (a steering angle beyond pi/2, a pole of tan).
PAST_BOUND = 0.05


@dataclass(frozen=True)
class Solution:
    """The result of one solve of (6).

    Attributes
    ----------
    u: the input to apply now (the first input of the plan; after a failed solve, that of
        the previous plan shifted by one interval or of the solve's rolled-out last iterate,
        or, when there is no previous plan, the solver's last iterate: check ``success``).
    x_pred: predicted states, shape ``(N + 1, n)``.
    u_pred: predicted inputs, shape ``(N, m)``.
    value: optimal value of (6) (unscaled) as reported by the solver.
    status: the solver's return status.
    iterations: solver iterations.
    solve_time: wall time of the solver call, seconds.
    success: whether the solver reported convergence.
    restarts: alternative initial guesses solved at this step (settings ``restarts``),
        whose iterations and time are included in ``iterations`` and ``solve_time``.
    restarted: the plan is one of those, lower than the warm-started solve's.
    kept_shift: the solver ended above the previous plan shifted by one interval or above
        standing still (each rolled out from ``x``, so feasible), and the lower of those is
        applied instead (``status`` says which).
    """

    u: np.ndarray
    x_pred: np.ndarray
    u_pred: np.ndarray
    value: float
    status: str
    iterations: int
    solve_time: float
    success: bool
    restarts: int = 0
    restarted: bool = False
    kept_shift: bool = False


class MPCController(FallbackPlans):
    """Model predictive controller solving (6) for a measured state.

    Build it with :func:`build_controller`.  ``solve(x)`` is stateful only through
    the warm start (the previous solution); :meth:`reset` forgets it.

    Attributes
    ----------
    model: the model with drift it controls.
    cost: the stage cost (SymPy, in the model's states and inputs).
    settings: the :class:`ControllerSettings`.
    setpoint: numeric setpoint (the state the cost is minimal at).
    f, l, F: the dynamics, the stage cost and the interval map ``F(x, u) -> (x_next, cost)``
        in the model's states (CasADi).
    f_dev, l_dev, F_dev: the same of the model moved to its setpoint, in the deviations
        ``x - setpoint``: what the NLP, the roll-outs and the plant integrate (the same
        functions where the setpoint is the origin).
    """

    def __init__(self, model: Model, cost: sp.Expr, settings: ControllerSettings) -> None:
        self.model = model
        self.cost = cost
        self.settings = settings
        n, m, N = model.n, model.m, settings.horizon
        self.n, self.m, self.N = n, m, N
        self.setpoint = np.array([float(v) for v in model.setpoint])
        params = model.parameter_values
        self.f = to_casadi_function(model.f, [model.states, model.inputs], "f", params, ["x", "u"])
        self.l = to_casadi_function([cost], [model.states, model.inputs], "l", params, ["x", "u"])
        self.F = interval_map_of(self.f, self.l, settings)
        # The NLP's states are the deviations from the setpoint, its dynamics and cost those of
        # the model moved there (exactly, in SymPy): a parked AGV at (2, 1) is known to 4e-16 in
        # absolute numbers, above the solver's tolerance on the gaps of states of size 1e-11
        # (dilation), and its value rose after settling at 43 steps, at none moved to the origin.
        centred = centred_model(model, cost)
        if centred is None:
            self.f_dev, self.l_dev, self.F_dev = self.f, self.l, self.F
        else:
            self.f_dev = to_casadi_function(centred[0], [model.states, model.inputs], "f_dev", params, ["x", "u"])
            self.l_dev = to_casadi_function([centred[1]], [model.states, model.inputs], "l_dev", params, ["x", "u"])
            self.F_dev = interval_map_of(self.f_dev, self.l_dev, settings)
        # A model file asks for jit where a C compiler makes the controller real-time; without
        # one the same problem is solved uncompiled (SX, slower) rather than not at all.
        self.jit = settings.jit and has_compiler()
        if settings.jit and not self.jit:
            warnings.warn(
                "jit=True compiles the controller with gcc, which is not on PATH: the controller runs "
                "uncompiled (the same problem, several times slower per step); install gcc "
                "(e.g. apt-get install gcc) to compile it, or set jit=False to silence this.",
                stacklevel=3,
            )
        self._expanded = settings.expanded if self.jit or not settings.jit else settings.expand is not False
        # Ipopt takes the derivatives of the NLP from outside: with jit they are assembled from
        # compiled stage functions (_stages); fatrop and sqpmethod call the compiled F instead
        self._structured = self.jit and settings.solver == "ipopt"
        self._F_nlp = compiled(self.F_dev) if self.jit and not self._structured else self.F_dev

        self.u_lb, self.u_ub = self._box(model.inputs, settings.input_bounds_dict, "input")
        merged = {}
        for sym, bound in model.state_bounds:
            lo, hi = (bound.start, bound.end) if isinstance(bound, sp.Interval) else bound
            merged[sym.name] = (float(sp.sympify(lo).subs(params)), float(sp.sympify(hi).subs(params)))
        merged.update(settings.state_bounds_dict)
        self.x_lb, self.x_ub = self._box(model.states, merged, "state")
        self._check_setpoint()
        self.brake = brake_map(model)  # the shifted plan's braking tail (_rolled_shift)
        if settings.terminal_rest and self.brake is None:
            raise SettingsError(
                f"terminal_rest ends every plan with the velocity states at 0, but model {model.name!r} has no "
                "states driven by the inputs alone (d/dt v = D u, the second-order extension (5)); "
                "set terminal_rest = false.",
                field="terminal_rest",
            )
        self._build_nlp()
        self._solvers: dict[str, ca.Function] = {}
        self._previous: dict[str, np.ndarray] | None = None
        self._measured: tuple[np.ndarray, np.ndarray] | None = None  # this step's state and its deviation
        self._last_applied: tuple[float, float] | None = None  # (V, cost of the first interval)
        self._rollout: ca.Function | None = None
        self._axis_cost: ca.Function | None = None  # the stage cost along each axis (sizes)
        self._jac_f: ca.Function | None = None  # df/d(x, u), for check_state's test of a start
        self._restart_wait = self._restart_backoff = 0  # steps until restarts are tried again, and the next wait

    # -- construction ---------------------------------------------------------
    def _deviation(self, x: Sequence[float]) -> np.ndarray:
        """``x - setpoint``: for the state measured at this step, as exactly as its solve was given it."""
        x = np.asarray(x, dtype=float)
        if self._measured is not None and np.array_equal(x, self._measured[0]):
            return self._measured[1]
        return x - self.setpoint

    def step(self, x: Sequence[float], u: Sequence[float]) -> tuple[np.ndarray, float]:
        """The state after one interval from ``x`` under ``u`` and the interval's cost, through
        the NLP's own interval map (in deviations from the setpoint, ``F_dev``)."""
        xf, qf = self.F_dev(np.asarray(x, dtype=float) - self.setpoint, np.asarray(u, dtype=float))
        return self.setpoint + np.array(xf).ravel(), float(qf)

    def _box(self, symbols: Sequence[sp.Symbol], bounds: Mapping[str, tuple[float, float]], what: str):
        names = [s.name for s in symbols]
        unknown = sorted(set(bounds) - set(names))
        if unknown:
            raise SettingsError(f"{what} bounds name {unknown}, which are not {what}s of the model; its {what}s are {names}.")
        lb = np.array([bounds.get(nm, (-np.inf, np.inf))[0] for nm in names])
        ub = np.array([bounds.get(nm, (-np.inf, np.inf))[1] for nm in names])
        return lb, ub

    def _check_setpoint(self) -> None:
        for sym, lo, hi in zip(self.model.inputs, self.u_lb, self.u_ub):
            if not lo < 0 < hi:
                raise SettingsError(
                    f"the bounds [{lo}, {hi}] on input {sym.name!r} exclude 0, the input that holds the "
                    "vehicle at its setpoint; widen them so that 0 lies strictly inside."
                )
        for sym, v, lo, hi in zip(self.model.states, self.setpoint, self.x_lb, self.x_ub):
            if not lo < v < hi:
                raise SettingsError(
                    f"the bounds [{lo}, {hi}] on state {sym.name!r} exclude its setpoint value {v}; "
                    "the controller could never reach the setpoint. Widen the bounds or move the setpoint."
                )
        fx = np.array(self.f(self.setpoint, np.zeros(self.m))).ravel()
        if np.max(np.abs(fx)) > 1e-9:
            raise ModelError(
                f"model {self.model.name!r}: the setpoint {self.model.setpoint_dict_str()} is not an "
                f"equilibrium with zero input (f = {fx.tolist()}); MPC with cost (7) needs f(p, 0) = 0."
            )

    def _build_nlp(self) -> None:
        n, m, N = self.n, self.m, self.N
        free = np.full(n, np.inf)  # x0 is fixed by its constraint, not by the state bounds
        self._lbw = np.concatenate([-free, self.u_lb] + [self.x_lb, self.u_lb] * (N - 1) + [self.x_lb])
        self._ubw = np.concatenate([free, self.u_ub] + [self.x_ub, self.u_ub] * (N - 1) + [self.x_ub])
        if self.settings.terminal_rest:  # v(T) = 0: the last state's velocities
            end = N * (n + m) + np.array(self.brake.states)
            self._lbw[end] = self._ubw[end] = 0.0
        self._ng = N * n + n
        self._layout = (n, m, N)
        self._derivatives: dict = {}
        self._scaled = self.settings.variable_scaling == "dilation"
        if self._structured:
            stages = structured_nlp(*compiled_stage_functions(self.F_dev), n, m, N, scaled=self._scaled)
            self._nlp, cost, self._derivatives = stages.nlp, stages.cost, stages.options
        else:
            self._nlp, cost = self._symbolic_nlp()
        # the NLP's plan is the plan less the setpoint (inputs unchanged)
        self._offset = np.concatenate([np.tile(np.concatenate([self.setpoint, np.zeros(m)]), N), self.setpoint])
        # the value of a plan in the model's own units (a scaled NLP's cost at sizes 1), of the NLP's
        # plan (deviations, J_dev: the C controller's) and of the plan itself (J_fun)
        w = ca.MX.sym("w", cost.size1_in(0))
        self._J_dev = ca.Function("J_dev", [w], [cost(w, ca.DM.ones(n + m)) if self._scaled else cost(w)])
        self._J_fun = ca.Function("J", [w], [self._J_dev(w - ca.DM(self._offset))])
        self._w = self._nlp["x"]

    @property
    def end_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The bounds on the plan's last state ``x_N``: the state bounds, and with
        ``terminal_rest`` the velocity states at 0."""
        n = self.n
        return self._lbw[-n:].copy(), self._ubw[-n:].copy()

    def _symbolic_nlp(self) -> tuple[dict, ca.Function]:
        """The NLP as one CasADi expression graph, differentiated by CasADi."""
        n, m, N = self.n, self.m, self.N
        sym = ca.SX if self._expanded else ca.MX
        p = sym.sym("x_init", n)
        scale = sym.sym("objective_scale")
        sizes = sym.sym("sizes", n + m) if self._scaled else sym.ones(n + m)
        sx, su = sizes[:n], sizes[n:]
        g = []
        J = 0
        X = [sym.sym(f"x{k}", n) for k in range(N + 1)]
        U = [sym.sym(f"u{k}", m) for k in range(N)]
        w = ca.vertcat(*[v for k in range(N) for v in (X[k], U[k])], X[N])
        if self._expanded:
            for k in range(N):
                xf, qf = self._F_nlp(sx * X[k], su * U[k])
                J = J + qf
                g.append(X[k + 1] - xf / sx)  # dynamics gap of stage k first (fatrop's form) ...
                if k == 0:
                    g.append(X[0] - p / sx)  # ... then the stage's path constraints
        else:
            # One call of the mapped interval map: its derivatives (and the Hessian of the
            # Lagrangian) are maps of F's derivatives, not N separate calls in the MX graph.
            XF, QF = self._F_nlp.map(N)(ca.repmat(sx, 1, N) * ca.horzcat(*X[:-1]), ca.repmat(su, 1, N) * ca.horzcat(*U))
            gaps = ca.horzcat(*X[1:]) - XF / ca.repmat(sx, 1, N)
            J = ca.sum2(QF)
            g = [gaps[:, 0], X[0] - p / sx, ca.vec(gaps[:, 1:])]
        params = ca.vertcat(p, scale, sizes) if self._scaled else ca.vertcat(p, scale)
        nlp = {"x": w, "p": params, "f": J * scale, "g": ca.vertcat(*g)}
        cost = ca.Function("J", [w, sizes], [J]) if self._scaled else ca.Function("J", [w], [J])
        return nlp, cost

    def _solver(self, warm: bool) -> ca.Function:
        key = "warm" if warm else "cold"
        if key not in self._solvers:
            self._solvers[key] = ca.nlpsol("mpc", self.settings.solver, self._nlp, self.solver_options(warm))
        return self._solvers[key]

    def solver_options(self, warm: bool) -> dict:
        """The options given to ``nlpsol`` for the first (cold) or the warm-started solves."""
        s = self.settings
        tol = s.tolerance
        limit = s.max_iterations if warm or s.cold_max_iterations is None else s.cold_max_iterations
        opts: dict = {"expand": self._expanded}
        extra = dict(s.solver_options)
        if s.solver == "ipopt":
            ip = {
                "tol": tol,
                "dual_inf_tol": tol,
                "constr_viol_tol": tol,
                "compl_inf_tol": tol,
                # "acceptable" (15 iterations in a row) must still mean an accurate solution
                "acceptable_tol": max(tol, 1e-9),
                "acceptable_constr_viol_tol": max(tol, 1e-9),
                "acceptable_dual_inf_tol": max(tol, 1e-6),
                "acceptable_compl_inf_tol": max(tol, 1e-9),
                "max_iter": limit,
                "mu_strategy": s.mu_strategy,
                "print_level": 0,
                "sb": "yes",
            }
            if warm and s.warm_mu_init is not None:
                ip["mu_init"] = s.warm_mu_init
            if warm and s.time_limit is not None:
                ip["max_wall_time"] = s.time_limit
            if warm and s.warm_start == "primal-dual":
                ip.update(
                    {
                        "warm_start_init_point": "yes",
                        "warm_start_bound_push": 1e-9,
                        "warm_start_bound_frac": 1e-9,
                        "warm_start_slack_bound_push": 1e-9,
                        "warm_start_slack_bound_frac": 1e-9,
                        "warm_start_mult_bound_push": 1e-9,
                    }
                )

            ip.update(extra)
            opts["ipopt"] = ip
            opts.update(self._derivatives)
            opts["print_time"] = False
        elif s.solver == "fatrop":
            # fatrop has no dual warm start and no adaptive barrier through CasADi.
            fo = {"tol": tol, "constr_viol_tol": tol, "compl_inf_tol": tol, "max_iter": limit, "print_level": 0}
            if warm and s.warm_mu_init is not None:
                fo.update({"mu_init": s.warm_mu_init, "bound_push": 1e-9, "bound_frac": 1e-9})
            fo.update(extra)
            opts.update(
                {
                    "structure_detection": "auto",
                    "equality": [True] * self._ng,
                    "fatrop": fo,
                    "print_time": False,
                }
            )
        else:
            opts.update(
                {
                    "hessian_approximation": "exact",
                    "max_iter": limit,
                    "tol_pr": tol,
                    "tol_du": tol,
                    "print_header": False,
                    "print_iteration": False,
                    "print_status": False,
                    "print_time": False,
                    "qpsol": "qrqp",
                    "qpsol_options": {"print_iter": False, "print_header": False, "error_on_fail": False},
                    "error_on_fail": False,
                }
            )
            opts.update(extra)
        return opts

    # -- warm start ---------------------------------------------------------------
    def _split(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n, m, N = self._layout
        body = w[: N * (n + m)].reshape(N, n + m)
        X = np.vstack([body[:, :n], w[N * (n + m):][None, :]])
        return X, body[:, n:]

    def _join(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        return np.concatenate([np.hstack([X[:-1], U]).ravel(), X[-1]])

    def _cold_guess(self, x: np.ndarray) -> np.ndarray:
        n, m, N = self._layout
        xg = np.clip(x, self.x_lb, self.x_ub)
        X = np.tile(xg, (N + 1, 1))
        X[0] = x
        # Inside the bounds, not u = 0 (a stationary point of the parking problem).
        lo = np.where(np.isfinite(self.u_lb), self.u_lb, -1.0)
        hi = np.where(np.isfinite(self.u_ub), self.u_ub, 1.0)
        U = np.tile((lo + hi) / 2 + 0.01 * (hi - lo) / 2, (N, 1))
        return self._join(X, U)

    def _shifted(self, x: np.ndarray) -> dict[str, np.ndarray]:
        prev = self._previous
        assert prev is not None
        n, m, N = self._layout
        X, U = self._split(prev["w"])
        last = self._brake_input(X[-1]) if self.settings.terminal_rest else U[-1]  # at rest, it stays there
        Xn = np.vstack([X[1:], self.step(X[-1], last)[0][None, :]])
        Xn[1:] = np.clip(Xn[1:], self.x_lb, self.x_ub)
        Xn[0] = x
        Un = np.vstack([U[1:], last[None, :]])
        out = {"w": self._join(Xn, Un), "scale": prev["scale"]}
        LX, LU = self._split(prev["lam_x"])
        out["lam_x"] = self._join(np.vstack([LX[1:], LX[-1:]]), np.vstack([LU[1:], LU[-1:]]))
        lg = prev["lam_g"]
        gaps = lg[:N * n + n]
        gap = np.concatenate([gaps[:n], gaps[2 * n:]]).reshape(N, n)  # drop the initial-state block
        init = lg[n:2 * n]
        new_gap = np.vstack([gap[1:], gap[-1:]])
        new_init = gap[0] if np.any(gap[0]) else init  # the costate at the new x0
        out["lam_g"] = np.concatenate([new_gap[0], new_init, new_gap[1:].ravel()])
        return out

    def reset(self) -> None:
        """Forget the previous solution: the next solve starts cold."""
        self._previous = None
        self._last_applied = None
        self._restart_wait = self._restart_backoff = 0

    # -- solving -----------------------------------------------------------------
    def check_state(self, x: Sequence[float], slack: float = 0.0) -> np.ndarray:
        """Validate a measured state (finite, inside the bounds and the model's domain).

        Parameters
        ----------
        x: the state.
        slack: how far (relative to ``max(1, |bound|)``) the state may lie outside a
            state bound.  A start must lie inside (0); a measured state in closed loop is
            where the plant is (:meth:`solve` passes ``PAST_BOUND``): the bounds constrain
            the plan's ``x_1 ... x_N``, and a plant that left the prediction a little past a
            bound (a trial's rolling ball, by 6e-4 rad at 5.4 s) is steered back, not refused;
            far past one (a steering angle beyond a pole of ``tan``) it is refused.

        Raises
        ------
        SettingsError
            ``x`` is ``None``, not real numbers, or has the wrong number of entries.
        DomainError
            ``x`` is not finite, lies outside a state bound, or the dynamics or the stage
            cost are not finite there (a state such as ``1e150`` overflows the cost, and the
            solver could only return its initial guess); for a start (``slack = 0``) also
            where the dynamics' derivatives exceed ``SINGULAR_SLOPE`` (a pole of the model).
        """
        names = [s.name for s in self.model.states]
        expected = f"{self.n} numbers, one per state {names} of the model {self.model.name!r}"
        # np.asarray(None, float) is NaN and a string of digits a number: refuse them by name
        if x is None or isinstance(x, (str, bytes)):
            raise SettingsError(f"the state must be {expected}; got {type(x).__name__}.")
        try:
            kind = np.asarray(x).dtype.kind
            x = np.asarray(x, dtype=float).ravel()
        except (TypeError, ValueError):
            kind = None
        if kind not in ("b", "i", "u", "f"):
            raise SettingsError(f"the state must be {expected}; got entries that are not real numbers.")
        if x.shape != (self.n,):
            raise SettingsError(f"the state has {x.size} entries; expected {expected}.")
        if not np.all(np.isfinite(x)):
            raise DomainError(
                f"the state {dict(zip(names, x.tolist()))} is not finite; pass a measured state of finite numbers."
            )

        outside = [
            (nm, v, lo, hi)
            for nm, v, lo, hi in zip(names, x, self.x_lb, self.x_ub)
            if not lo - bound_margin(lo, slack) <= v <= hi + bound_margin(hi, slack)
        ]
        if outside:
            nm, v, lo, hi = outside[0]
            raise DomainError(
                f"the state lies outside the domain: {nm} = {v} is outside its bounds [{lo}, {hi}]; "
                + ("start inside the bounds." if slack == 0 else
                   f"a measured state is steered back from up to {slack:g} max(1, |bound|) past a bound, not from "
                   "farther (the model may not hold there)."),
                entry=nm,
            )
        zero = np.zeros(self.m)
        fx = np.array(self.f(x, zero)).ravel()
        if not np.all(np.isfinite(fx)):
            raise DomainError(
                f"the dynamics are not defined at the start {dict(zip(names, x.tolist()))}; "
                "start inside the model's domain."
            )
        if slack == 0.0:  # a start: at rest, f is finite even on a pole of G(q) (tan(phi) at pi/2)
            if self._jac_f is None:
                xs, us = ca.SX.sym("x", self.n), ca.SX.sym("u", self.m)
                self._jac_f = ca.Function("jac_f", [xs, us], [ca.jacobian(self.f(xs, us), ca.vertcat(xs, us))])
            steepest = float(np.max(np.abs(np.array(self._jac_f(x, zero))), initial=0.0))
            if not steepest <= SINGULAR_SLOPE:
                raise DomainError(
                    f"the model is singular at the start {dict(zip(names, x.tolist()))}: its vector fields change by "
                    f"{steepest:.3g} per unit of state or speed there (a pole of a tan or a division within rounding); "
                    "start away from it, or bound the state in [bounds]."
                )
        if not np.all(np.isfinite(np.array(self.l(x, zero)))):
            raise DomainError(
                f"the stage cost (7) is not finite at the state {dict(zip(names, x.tolist()))}: the state is too "
                "far from the setpoint for a solver in double precision; start nearer the setpoint."
            )
        return x

    def solve(self, x: Sequence[float], *, deviation: Sequence[float] | None = None) -> Solution:
        """Solve (6) from the measured state ``x`` and return the :class:`Solution`.

        ``deviation``: ``x - setpoint`` where the caller knows it more exactly than ``x`` holds
        it (:func:`~designer.control.simulation.simulate` integrates the deviations): near a
        setpoint at ``y = -1`` a state is one of the doubles 2.2e-16 apart, and a forklift's
        value, held at the cost of that one step, rose after settling at 56 steps.

        ``x`` is validated first (:meth:`check_state`: finite, inside the model's domain, at
        most ``PAST_BOUND`` past a state bound, from where the plan's next states return
        inside): ``SettingsError`` or ``DomainError`` before any solve.  A solve that does not converge is returned with ``success=False`` and the solver's
        ``status`` (the closed loop records it as a failed step), never as a solution.
        """
        x = self.check_state(x, slack=PAST_BOUND)  # a measured state a little past a bound: steer it back
        dx = x - self.setpoint if deviation is None else np.asarray(deviation, dtype=float).ravel()
        if (dx.shape != x.shape or not np.all(np.isfinite(dx))
                or np.any(np.abs(self.setpoint + dx - x) > 1e-9 * (1 + np.abs(x)))):
            raise SettingsError(f"the deviation {dx} is not the measured state {x} less the setpoint {self.setpoint}.")
        self._measured = (x, dx)
        s = self.settings
        shifted = self._shifted(x) if self._previous is not None else None
        warm = shifted is not None and s.warm_start != "none"
        dual = warm and s.warm_start == "primal-dual"
        w0 = shifted["w"] if warm else self._cold_guess(x)
        duals = (shifted["lam_x"], shifted["lam_g"], shifted["scale"]) if dual else None
        found = self._attempt(x, w0, warm, duals)
        compares = s.compares_plans
        found = self._consistent(x, found) if compares else found
        # with fallbacks on, the shifted plan is a candidate too: the solver can end above the plan
        # it started from (an "acceptable" point of large multipliers), and the shifted plan rolled
        # out from the measured state is feasible, so applying the lower one keeps the decrease
        # of suboptimal MPC (feasibility implies stability; Scokaert, Mayne and Rawlings 1999)
        rolled = self._rolled_shift(x, shifted) if shifted is not None and compares else None
        if compares:  # standing still is a plan too: no optimum costs more
            rolled = min((p for p in (rolled, self._at_rest(x, found)) if p is not None), key=lambda p: p.value,
                         default=None)
        kept = rolled if rolled is not None and found.success and rolled.value < found.value else None
        if kept is not None:
            found = replace(kept, iterations=found.iterations, seconds=found.seconds)
        # a failed solve's last iterate, rolled out from x, satisfies the dynamics as well: near
        # the setpoint the solves end on the iteration limit at plans below the shifted one
        fallback = rolled
        if not found.success and rolled is not None:
            last = self._rolled_iterate(x, found)
            if last is not None and last.value < rolled.value:
                fallback = last
        iterations, elapsed = found.iterations, found.seconds
        restarts, restarted = 0, False
        waiting, self._restart_wait = self._restart_wait > 0, max(0, self._restart_wait - 1)
        if shifted is not None and s.restarts and not waiting and not self._decreased(found.success, found.value):
            plan = self._split(found.w if found.success else shifted["w"])[1]
            # a failed solve still has its fallback to beat: a manoeuvre guess above it is no remedy
            bar = found.value if found.success else (fallback.value if fallback is not None else math.inf)
            best, restarts, its, seconds = self._restart(x, plan, bar)
            iterations, elapsed = iterations + its, elapsed + seconds
            # where the guesses found nothing lower, the small decrease is the horizon's, not a
            # local optimum's: the next tries wait 1, 2, 4, ... steps, until one finds a lower one
            self._restart_backoff = 0 if best is not None else max(1, 2 * self._restart_backoff)
            self._restart_wait = self._restart_backoff
            if best is not None and (found.success or not best.status.endswith(ITERATE_APPLIED)):
                found, restarted, kept = best, True, None
            elif best is not None:  # below the failed solve's fallback, but from a failed solve too
                fallback, restarted, kept = best, True, None
        if compares and not found.success and shifted is not None and self._last_applied is not None:
            found, fallback, its, seconds = self._continued(x, found, fallback, self._last_applied[0])
            iterations, elapsed = iterations + its, elapsed + seconds
        w, value, status, success = found.w, found.value, found.status, found.success
        if success or (shifted is None and np.all(np.isfinite(w))):
            self._previous = _plan(found)
        elif shifted is None:  # a failed first solve with no usable iterate: the next one starts cold
            self._previous = None
        else:  # the fallback: the previous plan shifted (rolled out from x where that was done) or
            # the failed solve's rolled-out iterate; also the next guess
            self._previous = shifted if fallback is None else _plan(fallback)
            w = self._previous["w"]
            # a rolled-out plan's value is its roll-out's, summed in deviations; the plan itself
            # is in absolute numbers, rounded near a setpoint away from the origin
            value = fallback.value if fallback is not None else float(self._J_fun(w))
            if fallback is not None and fallback.status.endswith(ITERATE_APPLIED):
                status = fallback.status
        X, U = self._split(w)
        if s.restarts:  # the next step's decrease is judged against this plan
            self._last_applied = (value, self.step(X[0], U[0])[1])
        return Solution(
            u=U[0].copy(),
            x_pred=X,
            u_pred=U,
            value=value,
            status=status,
            iterations=iterations,
            solve_time=elapsed,
            success=success,
            restarts=restarts,
            restarted=restarted,
            kept_shift=kept is not None,
        )

    def _attempt(self, x: np.ndarray, w0: np.ndarray, warm: bool, duals: tuple | None = None) -> "_Attempt":
        """One solve of (6) from the measured state ``x`` and the initial guess ``w0`` (with
        ``duals = (lam_x, lam_g, scale)``, the multipliers of a solve at that objective scale).

        With ``variable_scaling = "dilation"`` the solver works on the plan divided by the sizes
        of :meth:`sizes` (its bounds and bound multipliers alike) and on the dynamics gaps
        divided by their states' sizes (their multipliers times them); what it returns is
        turned back into the model's units here, so that nothing else sees the scaling."""
        scale = self._scale(w0)
        n, N = self.n, self.N
        sizes = self.sizes(x, w0) if self._scaled else None
        # the plan, its bounds and bound multipliers divided by Sw; the gaps' multipliers times Sg
        Sw = np.ones(w0.size) if sizes is None else np.concatenate([np.tile(sizes, N), sizes[:n]])
        Sg = np.ones(self._ng) if sizes is None else np.tile(sizes[:n], N + 1)
        P = self._offset
        dx = self._deviation(x)
        params = np.append(dx, scale) if sizes is None else np.concatenate([dx, [scale], sizes])
        args = {"x0": (w0 - P) / Sw, "p": params, "lbx": (self._lbw - P) / Sw, "ubx": (self._ubw - P) / Sw,
                "lbg": 0.0, "ubg": 0.0}
        if duals is not None:
            lam_x, lam_g, old = duals
            ratio = scale / old  # multipliers scale with the objective
            args["lam_x0"], args["lam_g0"] = lam_x * ratio * Sw, lam_g * ratio * Sg
        solver, res, seconds = self._call(warm, args)
        res = {"x": P + np.array(res["x"]).ravel() * Sw, "f": res["f"],
               "lam_x": np.array(res["lam_x"]).ravel() / Sw, "lam_g": np.array(res["lam_g"]).ravel() / Sg}
        stats = solver.stats()
        success, status = converged(stats, self.settings.tolerance)
        return _Attempt(
            res=res,
            w=np.array(res["x"]).ravel(),
            value=float(res["f"]) / scale,
            scale=scale,
            status=status,
            success=success,
            iterations=int(stats.get("iter_count", -1)),
            seconds=seconds,
        )

    def sizes(self, x: Sequence[float], w0: np.ndarray | None = None) -> np.ndarray:
        """The sizes (``n + m`` numbers in ``(0, 1]``) by which ``variable_scaling = "dilation"``
        divides the states and inputs of a solve from ``x`` with the initial guess ``w0``
        (:func:`~designer.control._scaling.dilation_sizes`): for the cost (7) ``eps_i rho^r_i``,
        the dilation that takes the cost's unit sphere to ``x``, at least the guess's own size."""
        n, m = self.n, self.m
        x = np.asarray(x, dtype=float).ravel()
        if self._axis_cost is None:
            self._axis_cost = axis_cost(self.l_dev, np.zeros(n), n, m)
        X, U = self._split(np.asarray(w0, dtype=float)) if w0 is not None else (self.setpoint[None, :], np.zeros((1, m)))
        level = float(self.l_dev(self._deviation(x), np.zeros(m)))
        return dilation_sizes(self._axis_cost, level, X, U, self.setpoint)

    def _call(self, warm: bool, args: dict) -> tuple[ca.Function, dict, float]:
        """One solver call; a Ctrl-C inside it (or the solver's construction) is raised here."""
        with _SigintWatch(quiet=True) as sigint:
            try:
                solver = self._solver(warm)
                t0 = time.perf_counter()
                res = solver(**args)
            except (RuntimeError, SystemError) as exc:
                if not sigint.caught:  # a real error, not CasADi reporting the interrupt
                    _raise_for_solver_option(exc, self.settings)
                    raise
        if sigint.caught:
            raise KeyboardInterrupt
        return solver, res, time.perf_counter() - t0

    def _decreased(self, success: bool, value: float) -> bool:
        """Whether the warm solve shows the decrease of relaxed dynamic programming,
        ``V(x+) <= V(x) - a l(x, u)`` with ``a = restart_decrease``, against the plan applied
        at the previous step (its value and the cost of its first interval)."""
        prev = self._last_applied
        if not success or prev is None:
            return success
        V, stage = prev
        return V - value >= self.settings.restart_decrease * stage

    def _restart(self, x: np.ndarray, plan: np.ndarray, value: float):
        """Solve (6) from the ``restarts`` manoeuvre guesses of :func:`manoeuvre_guesses`
        around the inputs ``plan``.

        Returns ``(best, solves, iterations, seconds)``; ``best`` is the :class:`_Attempt`
        of the lowest plan below ``value`` (an optimum, or a failed solve's last iterate
        rolled out from ``x``), or ``None``.
        """
        guesses = manoeuvre_guesses(x, plan, self._states_after, self.N, self.settings.dt, (self.u_lb, self.u_ub),
                                    self._guess_box, self.settings.restarts)
        best, iterations, seconds = None, 0, 0.0
        for X, U in guesses:
            found = self._attempt(x, self._join(X, U), warm=False)
            found = self._consistent(x, found) if self.settings.compares_plans else found
            iterations += max(0, found.iterations)
            seconds += found.seconds
            if not found.success:  # its last iterate, rolled out, is a plan all the same
                found = self._rolled_iterate(x, found)
            if found is not None and math.isfinite(found.value) and found.value < (value if best is None else best.value):
                best = found
        return best, len(guesses), iterations, seconds

    @cached_property
    def _guess_box(self) -> tuple[np.ndarray, np.ndarray]:
        """The state bounds widened by ``PAST_BOUND`` (:func:`bound_margin`): how far a manoeuvre
        guess may cross them.  A guess is only where a solve starts (Ipopt moves it inside the
        bounds first), and a plan riding a bound crosses it rolled out from the measured state,
        by the model's error: at the rolling ball's pitch bound every guess of a step crossed
        it by 4e-4, none was tried, and the value rose by a factor 2.85."""
        return widened_box(self.x_lb, self.x_ub, PAST_BOUND)

    def _states_after(self, x0: np.ndarray, U: np.ndarray) -> np.ndarray:
        """The states after ``x0`` under the inputs ``U`` (``(N, m)``), through the NLP's own
        interval map: shape ``(N, n)``."""
        return self.setpoint + self._rolled_out(x0, U)[0]

    def _rolled_out(self, x0: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The deviations from the setpoint after ``x0`` under ``U`` (``(N, n)``) and the cost of
        each interval (``(N,)``), through :attr:`F_dev`: the value of a plan, summed in deviations."""
        if self._rollout is None:
            self._rollout = self.F_dev.mapaccum(self.N)
        D, q = self._rollout(self._deviation(x0), U.T)
        return np.array(D).T, np.array(q).ravel()

    def _scale(self, w0: np.ndarray) -> float:
        if self.settings.objective_scale != "value":
            return float(self.settings.objective_scale)
        J0 = float(self._J_fun(w0))
        return 1.0 / J0 if J0 > 1e-300 and math.isfinite(J0) else 1.0

    def value_of(self, X: np.ndarray, U: np.ndarray) -> float:
        """The discretised cost (6) of a given plan (states ``(N+1, n)``, inputs ``(N, m)``)."""
        return float(self._J_fun(self._join(np.asarray(X, float), np.asarray(U, float))))


def _plan(found: "_Attempt") -> dict[str, np.ndarray]:
    """An attempt as the previous plan: its point, multipliers and objective scale."""
    res = found.res
    return {"w": found.w, "lam_x": np.array(res["lam_x"]).ravel(), "lam_g": np.array(res["lam_g"]).ravel(),
            "scale": found.scale}


def _cost_expression(model: Model, cost: object) -> sp.Expr:
    expr = getattr(cost, "in_states", cost)
    expr = sp.sympify(expr)
    allowed = set(model.states) | set(model.inputs) | set(model.parameter_values)
    extra = expr.free_symbols - allowed
    if extra:
        raise ModelError(
            f"the stage cost uses {sorted(map(str, extra))}, which are not states or inputs of "
            f"{model.name!r} (states {[s.name for s in model.states]}, inputs {[u.name for u in model.inputs]}); "
            "write the cost in the control model's variables (StageCost.in_states)."
        )
    return expr


def build_controller(model: Model, cost_expr: object, settings: ControllerSettings | None = None) -> MPCController:
    """Build the MPC controller for ``model`` with stage cost ``cost_expr``.

    Parameters
    ----------
    model:
        A model with drift (``model.kind == "drift"``): the second-order extension
        ``model.second_order()`` of a driftless model, or a model like the boat.
    cost_expr:
        The stage cost (7) as a SymPy expression in the model's states and inputs, or a
        :class:`designer.symbolic.stage_cost.StageCost` (its ``in_states`` is used).
    settings:
        :class:`ControllerSettings`; defaults if omitted.

    Examples
    --------
    >>> import sympy as sp
    >>> from designer.model._model import Model
    >>> x, u = sp.symbols("x u")
    >>> plant = Model(name="integrator", states=(x,), inputs=(u,), f=sp.ImmutableMatrix([u]))
    >>> ctrl = build_controller(plant, x**2 + u**2, ControllerSettings(dt=0.1, horizon=10))
    >>> round(float(ctrl.solve([1.0]).u[0]), 3)
    -0.713
    """
    settings = settings if settings is not None else ControllerSettings()
    if not isinstance(settings, ControllerSettings):
        raise SettingsError(f"settings must be ControllerSettings, got {type(settings).__name__}.")
    if model.kind != "drift":
        if model.actuation is None:
            raise MissingActuation(model.name, model.m, "a controller of the second-order extension (5)")
        raise ModelError(
            f"model {model.name!r} is driftless kinematics; control its second-order extension: "
            "pass model.second_order() (or analyze(model).control_model)."
        )
    return MPCController(model, _cost_expression(model, cost_expr), settings)
