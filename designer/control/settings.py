"""How the optimal control problem (6) is discretised and solved: :class:`ControllerSettings`.

Pure data (no CasADi), so that a model file, the command line and the widget can state
and validate settings before anything is built.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

import sympy as sp

from ..errors import SettingsError

__all__ = ["ControllerSettings", "COST_RULES", "INTEGRATORS", "PLANT_RELATIVE_TOLERANCE", "PLANT_TOLERANCE", "SOLVERS", "VARIABLE_SCALINGS",
           "WARM_STARTS"]

INTEGRATORS = ("rk4", "cvodes", "collocation")
SOLVERS = ("ipopt", "fatrop", "sqpmethod")
WARM_STARTS = ("none", "primal", "primal-dual")
COST_RULES = ("integrated", "sampled", "sampled-end")
VARIABLE_SCALINGS = ("none", "dilation")
#: Absolute tolerance of the simulated plant (CVODES) unless a design states or proposes one.
PLANT_TOLERANCE = 1e-13
#: Relative tolerance of the simulated plant (CVODES), whatever its absolute one.
PLANT_RELATIVE_TOLERANCE = 1e-13


def _whole(value: object) -> bool:
    """Whether ``value`` is a whole number (``40`` or ``40.0``; not ``True``, ``"forty"``)."""
    return (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
            and int(value) == value)


def _positive_integer(value: object) -> bool:
    return _whole(value) and value >= 1


def _items(value: object) -> list[tuple[object, object]] | None:
    """A table ``{key: value}`` or a sequence of ``(key, value)`` pairs as a list of pairs, else ``None``."""
    if isinstance(value, Mapping):
        return list(value.items())
    if isinstance(value, (tuple, list)) and all(isinstance(kv, (tuple, list)) and len(kv) == 2 for kv in value):
        return [tuple(kv) for kv in value]
    return None


def _solver_option_pairs(options: object) -> tuple[tuple[str, object], ...]:
    """``{key: value}`` (or ``((key, value), ...)``) as sorted pairs; keys are names, values
    numbers, true/false or text."""
    items = _items(options)
    if items is None:
        raise SettingsError(f"solver_options must be a table of options, e.g. {{ max_iter = 100 }}, got {options!r}.")
    for key, value in items:
        if not isinstance(key, str) or not key:
            raise SettingsError(f"solver_options: the option names must be text, got {key!r}.")
        if not isinstance(value, (bool, int, float, str)):
            raise SettingsError(f"solver_options: the option {key!r} must be a number, true/false or text, got {value!r}.")
    return tuple(sorted(items, key=lambda kv: kv[0]))


def _number(value: object, what: str) -> float:
    try:
        out = float(sp.sympify(value))
    except (TypeError, ValueError, sp.SympifyError) as exc:
        raise SettingsError(f"{what} must be a number (e.g. 0.2 or 'pi/5'), got {value!r}.") from exc
    if math.isnan(out):
        raise SettingsError(f"{what} is NaN.")
    return out


def _bounds_pairs(bounds: object, what: str) -> tuple[tuple[str, tuple[float, float]], ...]:
    """Normalise ``{name: (lo, hi)}`` or ``{name: b}`` (meaning ``|.| <= b``) to sorted pairs."""
    if bounds is None:
        return ()
    items = _items(bounds)
    if items is None:
        raise SettingsError(f"{what}s must be a table {{ name = b }} or {{ name = [lower, upper] }}, got {bounds!r}.")
    out = []
    for name, value in items:
        name = getattr(name, "name", name)
        if not isinstance(name, str):
            raise SettingsError(f"{what}: keys must be variable names, got {name!r}.")
        if isinstance(value, (tuple, list)):
            if len(value) != 2:
                raise SettingsError(f"{what} of {name!r} must be (lower, upper), got {value!r}.")
            lo, hi = (_number(v, f"{what} of {name!r}") for v in value)
        else:
            b = _number(value, f"{what} of {name!r}")
            if b <= 0:
                raise SettingsError(f"{what} of {name!r}: a single number means |{name}| <= b and must be positive, got {b}.")
            lo, hi = -b, b
        if not lo < hi:
            raise SettingsError(f"{what} of {name!r}: the lower bound {lo} must be below the upper bound {hi}.")
        out.append((name, (lo, hi)))
    return tuple(sorted(out))


@dataclass(frozen=True)
class ControllerSettings:
    """How the optimal control problem (6) is discretised and solved.

    Validated on construction; every field has a default except the ones that
    describe the problem itself.
    """

    dt: float = 0.1
    """Sampling time (length of one zero-order-hold interval), seconds, > 0."""

    horizon: int = 20
    """Number of intervals ``N`` of the prediction horizon ``T = N dt``, >= 1."""

    input_bounds: Mapping[str, object] | tuple = ()
    """Box bounds on the inputs: ``{name: (lo, hi)}`` or ``{name: b}`` for ``|u| <= b``;
    inputs not named are unbounded.  Stored as sorted ``(name, (lo, hi))`` pairs."""

    state_bounds: Mapping[str, object] | tuple = ()
    """Bounds on states (e.g. the car's ``|phi| <= pi/3``), same format; merged with the
    model's own ``state_bounds`` (these settings win)."""

    integrator: str = "rk4"
    """Integration of dynamics and cost over one interval: ``"rk4"`` (fixed-step,
    ``steps`` sub-steps, fully symbolic), ``"cvodes"`` (adaptive BDF) or
    ``"collocation"`` (Legendre, ``steps`` finite elements)."""

    steps: int = 4
    """Sub-steps per interval for ``rk4`` / finite elements for ``collocation``."""

    cost_rule: str = "integrated"
    """How the integral of (6) over one interval is discretised: ``"integrated"`` (the
    stage cost is a quadrature state of the integrator, exact up to its accuracy),
    ``"sampled"`` (rectangle rule, ``dt * l(x_k, u_k)`` at the interval's start) or
    ``"sampled-end"`` (``dt * l(x_{k+1}, u_k)``, the state at the interval's end)."""

    solver: str = "ipopt"
    """NLP solver: ``"ipopt"`` (interior point, default), ``"fatrop"`` (structure-exploiting
    interior point) or ``"sqpmethod"`` (CasADi SQP with exact Hessian)."""

    tolerance: float = 1e-13
    """Convergence tolerance.  For Ipopt it is applied to ``tol``, ``dual_inf_tol``,
    ``constr_viol_tol`` and ``compl_inf_tol`` alike (theory note, Section 11)."""

    max_iterations: int = 3000
    """Iteration limit per solve."""

    cold_max_iterations: int | None = None
    """Iteration limit of a solve from a cold guess: the first solve, which has no plan to
    fall back on, and the restarts' manoeuvre guesses; ``None``: :attr:`max_iterations`."""

    mu_strategy: str = "monotone"
    """Barrier update of Ipopt: ``"monotone"`` or ``"adaptive"`` (fatrop is always monotone)."""

    objective_scale: float | str = 1.0
    """Factor multiplying the objective inside the NLP (values are reported unscaled), or
    ``"value"``: divide by the cost of each solve's initial guess, so that the solver sees
    an objective of order one however far the value has fallen (the car's scaled cost
    spans 30 orders of magnitude along a run)."""

    variable_scaling: str = "none"
    """How the NLP's variables are scaled: ``"none"``, or ``"dilation"``: each state and input
    is divided by its size at the measured state's level of the stage cost, ``t_i`` with
    ``l(t_i e_i) = l(x, 0)`` (at most 1), and each dynamics gap by its state's size.  For the
    cost (7), ``c_i |z_i|^(d / r_i)``, that size is ``eps_i rho^r_i`` with ``rho`` the homogeneous
    norm of ``x``: the dilation of the homogeneous approximation (theory note, Section 12), under
    which the problem at ``x`` looks like the problem on the unit sphere.  Without it, near the
    setpoint the deepest coordinates (``rho^5`` and less) fall below the solver's absolute
    tolerances, and its solves end on the iteration limit.  The NLP is the same problem either
    way; far from the setpoint (every size 1) it is the same numbers."""

    expand: bool | None = None
    """Expand the NLP to SX (exact Hessians, fast evaluation).  ``None``: yes for ``rk4``,
    no otherwise (CVODES and collocation cannot be expanded)."""

    warm_start: str = "primal-dual"
    """Initial guess of each solve after the first: ``"none"`` (cold, from the measured
    state), ``"primal"`` (previous solution shifted by one interval) or ``"primal-dual"``
    (also the shifted multipliers, which Ipopt uses; fatrop takes the primal part only)."""

    warm_mu_init: float | None = None
    """Initial barrier parameter of the warm-started solves (Ipopt's ``mu_init`` whatever the
    warm start, most useful with ``"primal-dual"``; fatrop's, with its bound push at 1e-9);
    ``None`` keeps the solver's default (0.1 for Ipopt).  Ipopt reads ``mu_init`` only with
    ``mu_strategy="monotone"``: its adaptive update takes the first barrier parameter from
    the complementarity of the initial point, so with ``"adaptive"`` this setting has no
    effect (the car's run with 1e-3 repeats the one without it to the last digit,
    docs/paper-results.md)."""

    jit: bool = False
    """Compile the interval map ``F`` of one sampling interval and its derivatives to C with
    CasADi's JIT (needs a C compiler; ``rk4`` only).  The NLP is then an MX graph calling the
    compiled ``F`` once per interval (``expand`` is off): the code compiled is that of one
    interval, so it builds in seconds whatever ``N``, while the exact Hessian is evaluated
    as machine code instead of by CasADi's SX virtual machine."""

    time_limit: float | None = None
    """Wall-clock seconds a warm-started solve may take (Ipopt's ``max_wall_time``), or
    ``None`` for no limit.  A solve that reaches it ends as a failed step: the closed loop
    records its status and applies the previous plan shifted by one interval, as after any
    failed solve, so a real-time controller never waits for a late solution and never
    applies an unconverged one.  The first solve, from rest before the run starts, is not
    limited.  Set it below ``dt`` (the time the plant waits for its input)."""

    restarts: int = 0
    """Alternative initial guesses solved at a step whose warm-started solve failed or did not
    decrease the value as relaxed dynamic programming asks, ``V(x+) <= V(x) - a l(x, u)`` with
    ``a = restart_decrease`` (theory note, Section 12).  Each guess is a smooth, bounded
    manoeuvre from the measured state, solved with the first solve's options; the lowest
    optimum found, warm one included, is applied and followed.  Where the guesses find nothing
    lower, the next tries wait 1, 2, 4, ... steps (until one does).  The problem (6) of a
    vehicle with trailers has local optima where it stands still short of the setpoint, at
    which a warm-started solver stays; ``0`` solves once per step (the paper's controller).
    The guesses' solves take the first solve's options, without ``time_limit``: a step that
    restarts is not a real-time step (the run reports its time)."""

    restart_decrease: float = 0.1
    """The fraction ``a`` of the stage cost below which a step's decrease starts the
    ``restarts`` (``0 < a <= 1``)."""

    fallbacks: bool | None = None
    """Compare the solve's plan with the plans a step can apply without it, each rolled out
    from the measured state (``designer.control._fallbacks``): the previous plan shifted by one
    interval, a failed solve's last iterate and standing still, and apply the lowest; a
    converged solve is valued by its inputs rolled out too (an "acceptable" termination leaves
    dynamics gaps).  ``None``: with ``restarts`` (the paper's controller, ``restarts = 0``,
    applies its solution, or after a failed solve the shifted plan)."""

    terminal_rest: bool = False
    """End every plan at rest: the velocity states of the second-order extension (5) are
    bounded to 0 at the horizon's end, ``v(T) = 0``, a terminal constraint that (6) does not
    have (the paper's Theorem 3.5 needs none).  With it the previous plan, shifted by one
    interval and held at rest over its new last interval (``u = 0``), is again a plan that
    ends at rest, of cost ``V - l_0 + dt l(x_N, 0)`` (``l_0`` the cost of its first interval).
    Where it is a candidate (with ``restarts``) and the plant follows the prediction, the value
    can then rise at a step only where the plan ends costlier than it started.  Without it
    the plans end in motion, and holding any motion for one more interval moves the deepest
    coordinates, whose cost weights are the largest (the car with two trailers: the shifted
    plan cost 5 to 400 times the value, and the value rose at 42 of its 150 steps).  Needs
    velocity states driven by the inputs alone, ``d/dt v = D u``; the applied plan's last
    interval brakes them where a solve's iterate did not end at rest."""

    solver_options: Mapping[str, object] | tuple = ()
    """Extra options passed verbatim to the solver (e.g. ``{"print_level": 5}``)."""

    def __post_init__(self) -> None:
        dt = _number(self.dt, "dt")
        if not (dt > 0 and math.isfinite(dt)):
            raise SettingsError(f"dt must be a positive sampling time in seconds, got {self.dt!r}.")
        object.__setattr__(self, "dt", dt)
        if not _positive_integer(self.horizon):
            raise SettingsError(f"the horizon N must be a positive integer number of intervals, got {self.horizon!r}.")
        object.__setattr__(self, "horizon", int(self.horizon))
        object.__setattr__(self, "input_bounds", _bounds_pairs(self.input_bounds, "input bound"))
        object.__setattr__(self, "state_bounds", _bounds_pairs(self.state_bounds, "state bound"))
        if self.integrator not in INTEGRATORS:
            raise SettingsError(f"unknown integrator {self.integrator!r}; choose one of {', '.join(INTEGRATORS)}.")
        if not _positive_integer(self.steps):
            raise SettingsError(f"steps must be a positive integer, got {self.steps!r}.")
        object.__setattr__(self, "steps", int(self.steps))
        if self.cost_rule not in COST_RULES:
            raise SettingsError(f"unknown cost_rule {self.cost_rule!r}; choose one of {', '.join(COST_RULES)}.")
        if self.solver not in SOLVERS:
            raise SettingsError(f"unknown solver {self.solver!r}; choose one of {', '.join(SOLVERS)}.")
        tolerance = _number(self.tolerance, "tolerance")
        if not (tolerance > 0 and math.isfinite(tolerance)):
            raise SettingsError(f"the solver tolerance must be a positive finite number, got {self.tolerance!r}.")
        object.__setattr__(self, "tolerance", tolerance)
        if not _positive_integer(self.max_iterations):
            raise SettingsError(f"max_iterations must be a positive integer, got {self.max_iterations!r}.")
        if self.cold_max_iterations is not None and not _positive_integer(self.cold_max_iterations):
            raise SettingsError(f"cold_max_iterations must be a positive integer (or none), got {self.cold_max_iterations!r}.")
        object.__setattr__(self, "max_iterations", int(self.max_iterations))
        if self.cold_max_iterations is not None:
            object.__setattr__(self, "cold_max_iterations", int(self.cold_max_iterations))
        if self.mu_strategy not in ("monotone", "adaptive"):
            raise SettingsError(f"mu_strategy must be 'monotone' or 'adaptive', got {self.mu_strategy!r}.")
        if self.objective_scale != "value":
            scale = _number(self.objective_scale, "objective_scale")
            if not (scale > 0 and math.isfinite(scale)):
                raise SettingsError(f"objective_scale must be a positive number or 'value', got {self.objective_scale!r}.")
            object.__setattr__(self, "objective_scale", scale)
        if self.variable_scaling not in VARIABLE_SCALINGS:
            raise SettingsError(f"variable_scaling must be one of {', '.join(VARIABLE_SCALINGS)}, got {self.variable_scaling!r}.")
        if self.warm_mu_init is not None:
            object.__setattr__(self, "warm_mu_init", _number(self.warm_mu_init, "warm_mu_init"))
        if self.warm_mu_init is not None and not self.warm_mu_init > 0:
            raise SettingsError(f"warm_mu_init must be positive, got {self.warm_mu_init!r}.")
        if self.warm_start not in WARM_STARTS:
            raise SettingsError(f"warm_start must be one of {', '.join(WARM_STARTS)}, got {self.warm_start!r}.")
        if not isinstance(self.jit, bool):
            raise SettingsError(f"jit must be true or false, got {self.jit!r}.")
        if self.expand is not None and not isinstance(self.expand, bool):
            raise SettingsError(f"expand must be true or false (or unset), got {self.expand!r}.")
        if self.jit and self.integrator != "rk4":
            raise SettingsError(
                f"jit=True compiles the RK4 interval map; {self.integrator!r} calls a numerical integrator. "
                "Use integrator='rk4' or jit=False."
            )
        if self.jit and self.expand:
            raise SettingsError(
                "jit=True keeps the NLP as MX calls of the compiled interval map; expand=True would inline "
                "them again. Leave expand unset (or False) with jit=True."
            )
        if self.expand and self.integrator != "rk4":
            raise SettingsError(
                f"expand=True needs a symbolic integrator; {self.integrator!r} calls a numerical one. "
                "Use integrator='rk4' or expand=False."
            )
        if self.time_limit is not None:
            limit = _number(self.time_limit, "time_limit")
            if not (limit > 0 and math.isfinite(limit)):
                raise SettingsError(f"time_limit must be a positive number of seconds (or None for no limit), got {self.time_limit!r}.")
            if self.solver != "ipopt":
                raise SettingsError(
                    f"time_limit stops a solve through Ipopt's max_wall_time; {self.solver!r} has no such option. "
                    "Use solver='ipopt' or time_limit=None."
                )
            object.__setattr__(self, "time_limit", limit)
        if not (_whole(self.restarts) and 0 <= self.restarts <= 100):
            raise SettingsError(f"restarts must be a whole number of initial guesses from 0 to 100, got {self.restarts!r}.")
        object.__setattr__(self, "restarts", int(self.restarts))
        decrease = _number(self.restart_decrease, "restart_decrease")
        if not 0 < decrease <= 1:
            raise SettingsError(
                f"restart_decrease is the fraction a of the stage cost in V(x+) <= V(x) - a l(x, u), "
                f"between 0 (exclusive) and 1; got {self.restart_decrease!r}."
            )
        object.__setattr__(self, "restart_decrease", decrease)
        if not isinstance(self.terminal_rest, bool):
            raise SettingsError(f"terminal_rest must be true or false, got {self.terminal_rest!r}.")
        if self.fallbacks is not None and not isinstance(self.fallbacks, bool):
            raise SettingsError(f"fallbacks must be true or false (or left out: with restarts), got {self.fallbacks!r}.")
        object.__setattr__(self, "solver_options", _solver_option_pairs(self.solver_options))

    @property
    def compares_plans(self) -> bool:
        """Whether a step compares its solve with the fallback plans (``fallbacks`` resolved)."""
        return bool(self.restarts) if self.fallbacks is None else self.fallbacks

    @property
    def expanded(self) -> bool:
        """Whether the NLP is built in SX (``expand`` resolved: ``None`` means yes for ``rk4``
        without ``jit``)."""
        if self.expand is None:
            return self.integrator == "rk4" and not self.jit
        return bool(self.expand)

    @property
    def input_bounds_dict(self) -> dict[str, tuple[float, float]]:
        return dict(self.input_bounds)

    @property
    def state_bounds_dict(self) -> dict[str, tuple[float, float]]:
        return dict(self.state_bounds)

    def replace(self, **changes: object) -> "ControllerSettings":
        """A copy with some fields changed (validated again)."""
        from dataclasses import replace

        return replace(self, **changes)
