"""The plans a step of :class:`~designer.control.controller.MPCController` may apply besides its
solve's own: the previous plan shifted by one interval, a failed solve's last iterate, standing
still, each rolled out from the measured state through the NLP's interval map, so that each is
feasible and its value is what its inputs cost (suboptimal MPC: feasibility implies stability;
Scokaert, Mayne and Rawlings 1999)."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np

#: A plan rolled out from the measured state meets the state bounds to the plant's departure
#: from the prediction: it may cross one by this much (relative) and still count as inside (a
#: measured state may lie farther past, ``PAST_BOUND``).  With 1e-6, the solver's tolerance, the
#: rolling ball's shifted plans, riding its pitch bound 1.2, crossed it rolled out by 1.2e-6 to
#: 4.2e-6 rad, were refused at 4 of its first 8 steps, and at the 8th standing still (2.3 times
#: the value) was applied: the value rose by a factor 2.31 (2026-12-25).
PLAN_SLACK = 1e-4
#: Largest rise of the value between two steps, relative to the value before it, still read
#: as falling: the solver's relative accuracy.  The mixed-exponent costs (7) of the deeper
#: vehicles fall by 30 orders of magnitude and more, so a rise of 10^4 times the value in the
#: end game is far below ``1e-9 V(0)``: "fell at every step" is judged step by step.
VALUE_STEP_TOLERANCE = 1e-6
#: Solves, each of up to ``max_iterations``, that continue a failed solve from its last iterate
#: and multipliers where every plan of the step would raise the value.  The car with two
#: trailers' solve 141 ended on the iteration limit 0.14 % above the value before it; continued,
#: its rolled-out iterates fell 0.04 % above, then 0.05 % and 0.15 % below (0.5 s each).
CONTINUATIONS = 3


def bound_margin(bound: float, slack: float = PLAN_SLACK) -> float:
    """How far past ``bound`` a state may lie: ``slack`` relative to ``max(1, |bound|)`` (0 for
    an infinite bound); by default the solver's tolerance on a plan."""
    return slack * max(1.0, abs(bound)) if math.isfinite(bound) else 0.0


def widened_box(lb: np.ndarray, ub: np.ndarray, slack: float = PLAN_SLACK) -> tuple[np.ndarray, np.ndarray]:
    """The box ``[lb, ub]`` widened at each bound by its :func:`bound_margin`."""
    margin = np.vectorize(lambda b: bound_margin(b, slack))
    return lb - margin(lb), ub + margin(ub)
#: The status of a step that applied the shifted plan because the solve ended above it.
KEPT_SHIFT_STATUS = "shifted plan (below the solve's)"
#: Appended to a failed solve's status when its last iterate, rolled out, was applied.
ITERATE_APPLIED = "; its last iterate, rolled out, applied (below the shifted plan)"
#: The status of a step that applied the plan of standing still (``FallbackPlans._at_rest``).
REST_STATUS = "standing still (below the solve's plan)"
#: In the status of a step whose failed solve was continued (``FallbackPlans._continued``).
CONTINUED = "; continued from its last iterate"


@dataclass(frozen=True)
class _Attempt:
    """One solver call of :meth:`~designer.control.controller.MPCController.solve`: the solver's
    result, its plan ``w``, the unscaled value, the objective scale, status, convergence,
    iterations and seconds."""

    res: dict
    w: np.ndarray
    value: float
    scale: float
    status: str
    success: bool
    iterations: int
    seconds: float


class FallbackPlans:
    """The rolled-out plans of :class:`~designer.control.controller.MPCController` (a mixin: it
    uses the controller's interval map ``F_dev``, rollout, bounds, brake and cost)."""

    @cached_property
    def _plan_box(self) -> tuple[np.ndarray, np.ndarray]:
        """The state bounds widened by ``PLAN_SLACK`` (:func:`bound_margin`), relative to
        each bound: a rolled-out plan inside them is inside the bounds (computed once, the
        bounds are the controller's)."""
        return widened_box(self.x_lb, self.x_ub)

    def _at_rest(self, x: np.ndarray, found: "_Attempt") -> "_Attempt | None":
        """The plan that stops and stands still, rolled out from ``x``: the velocity states braked to
        0 over the first interval (where the model has them, ``brake_map``), then no input.
        Near the setpoint of the robot towing two trailers the solves ended, on the iteration
        limit, at plans dearer than standing still (2.4e-8 against 8e-9), and the value rose."""
        U = np.zeros((self.N, self.m))
        if self.brake is not None:
            U[0] = self._brake_input(x)
        return self._rolled(x, np.clip(U, self.u_lb, self.u_ub), found.scale, found.res, REST_STATUS)

    def _consistent(self, x: np.ndarray, found: "_Attempt") -> "_Attempt":
        """A converged solve valued by its inputs rolled out from ``x`` (:meth:`_rolled`): what
        they cost through the interval map.  An "acceptable" termination leaves dynamics gaps up
        to Ipopt's ``acceptable_constr_viol_tol`` (of the scaled gaps), and the cost of such an
        iterate understates what its inputs cost: near the setpoint of the robot towing two
        trailers the previous plan, shifted and rolled out, cost ten times the value recorded for
        it.  The iterate stays the next warm start: its multipliers belong to it (warm-started
        from the rolled-out plans, the front-wheel car's solves failed 115 times instead of 15)."""
        if not found.success:
            return found
        rolled = self._rolled(x, self._split(found.w)[1], found.scale, found.res, found.status)
        return found if rolled is None else replace(found, value=rolled.value)

    def _rolled_iterate(self, x: np.ndarray, found: "_Attempt", status: str | None = None) -> "_Attempt | None":
        """A failed solve's last iterate: its inputs rolled out from ``x`` (:meth:`_rolled`), its
        status (``found``'s by default) marked ``ITERATE_APPLIED``; ``None`` where it leaves a
        state bound."""
        status = found.status if status is None else status
        return self._rolled(x, self._split(found.w)[1], found.scale, found.res, status + ITERATE_APPLIED)

    def _rolled_shift(self, x: np.ndarray, shifted: dict) -> "_Attempt | None":
        """The previous plan's inputs shifted by one interval, rolled out from the measured
        state ``x`` through the NLP's interval map: a plan that satisfies the dynamics, with
        its cost (6); ``None`` when it leaves a state bound.

        Its last interval, new to the plan, repeats the last input or, where the model has
        velocity states driven by the inputs alone (``brake_map``), brakes them to 0,
        whichever costs less: the repeated acceleration drives away from where the plan
        ended, and braking keeps the shifted plan's value near ``V - l``, the decrease that
        suboptimal MPC relies on.  With ``terminal_rest`` it brakes (:meth:`_rolled` does)."""
        U = self._split(shifted["w"])[1]
        tails = [U]
        if self.brake is not None and not self.settings.terminal_rest:
            tails.append(self._braked(x, U))
        plans = [self._rolled(x, Uc, shifted["scale"], shifted, KEPT_SHIFT_STATUS) for Uc in tails]
        plans = [p for p in plans if p is not None]
        return min(plans, key=lambda p: p.value) if plans else None

    def _continued(self, x: np.ndarray, found: "_Attempt", fallback: "_Attempt | None",
                   before: float) -> tuple["_Attempt", "_Attempt | None", int, float]:
        """A failed solve ``found`` continued from its last iterate and multipliers, at most
        ``CONTINUATIONS`` warm-started solves, while its step's lowest plan ``fallback``
        would raise the value above ``before`` (the previous step's; by more than
        ``VALUE_STEP_TOLERANCE``): the iteration limit ended it, not a stationary point.

        Returns ``(found, fallback, iterations, seconds)``: a continuation that converges below
        the fallback becomes the solve (its status says it was continued), else the lowest
        continued iterate rolled out from ``x`` below the fallback becomes the fallback."""
        iterations, seconds, current = 0, 0.0, found
        for k in range(1, CONTINUATIONS + 1):
            if fallback is not None and fallback.value <= before * (1 + VALUE_STEP_TOLERANCE):
                break
            current = self._attempt(x, current.w, True, (current.res["lam_x"], current.res["lam_g"], current.scale))
            iterations, seconds = iterations + max(0, current.iterations), seconds + current.seconds
            status = f"{current.status}{CONTINUED} ({k} solves)"
            bar = math.inf if fallback is None else fallback.value
            if current.success:
                solved = replace(self._consistent(x, current), status=status)
                if solved.value < bar:
                    return solved, fallback, iterations, seconds
                continue
            rolled = self._rolled_iterate(x, current, status)
            if rolled is not None and rolled.value < bar:
                fallback = rolled
        return found, fallback, iterations, seconds

    def _brake_input(self, x: np.ndarray) -> np.ndarray:
        """The input that brings the velocity states from ``x`` to 0 in one interval, inside
        the input bounds."""
        return np.clip(self.brake.input(x, self.settings.dt), self.u_lb, self.u_ub)

    def _braked(self, x: np.ndarray, U: np.ndarray) -> np.ndarray:
        """``U`` with its last interval braking the velocity states to 0 from where the
        others, rolled out from ``x``, leave them."""
        braked = U.copy()
        braked[-1] = self._brake_input(x if self.N == 1 else self._states_after(x, U)[self.N - 2])
        return braked

    def _rolled(self, x: np.ndarray, U: np.ndarray, scale: float, duals, status: str) -> "_Attempt | None":
        """The inputs ``U`` rolled out from ``x`` as an :class:`_Attempt` (``duals`` holds the
        ``lam_x`` and ``lam_g`` to warm-start from), ``None`` when it leaves a state bound.
        With ``terminal_rest`` the last interval brakes (:meth:`_brake_input`): a failed solve's
        iterate need not end at rest, and the plan followed must."""
        D, q = self._rolled_out(x, U)
        if self.settings.terminal_rest:  # only the last interval changes: no second roll-out
            U = U.copy()
            before = D[-2] if self.N > 1 else self._deviation(x)
            U[-1] = self._brake_input(self.setpoint + before)
            last, cost = self.F_dev(before, U[-1])
            D[-1], q[-1] = np.array(last).ravel(), float(cost)
        X = np.vstack([x, self.setpoint + D])
        lo, hi = self._plan_box
        if not (np.all(np.isfinite(X)) and np.all(X[1:] >= lo) and np.all(X[1:] <= hi)):
            return None
        w = self._join(np.clip(X, self.x_lb, self.x_ub), U)
        # summed in deviations: valued from the rounded absolute plan, a plan near a setpoint
        # away from the origin would differ from the same plan at the origin from its 8th digit
        value = float(np.sum(q))
        res = {"x": w, "f": value * scale, "lam_x": duals["lam_x"], "lam_g": duals["lam_g"]}
        return _Attempt(res=res, w=w, value=value, scale=scale, status=status,
                        success=True, iterations=0, seconds=0.0)
