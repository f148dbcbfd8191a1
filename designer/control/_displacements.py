"""How far a unit manoeuvre moves each privileged coordinate: the characteristic sizes' scale.

The homogeneous approximation ``zdot = h(z, v)`` (theory note, Section 5) moves a coordinate
``z_i`` of weight ``r_i >= 2`` only through brackets: a manoeuvre of speed ``|v_j| <= 1`` and
duration ``t`` that brings every other coordinate of weight at most ``r_i`` back to 0 displaces
``z_i`` by at most ``kappa_i t^(r_i)`` (the box of the ball-box theorem; the factor ``t^(r_i)``
is the dilation of Definition 2.1, so one number per coordinate says it all).  For a car with
trailers ``kappa = (1, 1, 1/8, 1/128, 3.2e-4, 9.4e-6, ...)``: the pure displacements fall by one
to two orders of magnitude per weight.

The deeper coordinates are left free: what a manoeuvre leaves in them is of higher order, for
the next, smaller manoeuvre to undo, and the triangular form of ``h`` (``zdot_k`` depends on
lighter coordinates only) then makes ``kappa_i`` a property of the brackets up to weight ``r_i``:
the cars with two and with five trailers share theirs up to weight 5.  Requiring every
coordinate back at 0 made the light coordinates' NLPs carry the deepest, largest polynomials
(ten times the cost per iteration for the perpendicular 3-trailer configuration) and let the
trailers added behind a car shrink its ``kappa_3`` five-fold.

Why this matters for the cost (7): with sizes ``eps_i = a^(r_i)`` a state whose ``z_6`` is off
costs ``(z_6 / a^5)^2``, but undoing it needs a shunt of amplitude ``(z_6 / kappa_6)^(1/5)`` in
``x``, which costs ``1 / kappa_6^2`` (10^10) times as much per second: standing still is the
optimum of (6) for any horizon of practical length (the car with two trailers stalled 0.5 m
short of its setpoint).  With ``eps_i = kappa_i a^(r_i)`` both are of one size, and the
manoeuvre pays back within the horizon.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import casadi as ca
import numpy as np
import sympy as sp

from ._casadi import to_casadi_function
from ._transcription import rk4

__all__ = ["Displacements", "bracket_displacements", "unit_coefficients"]

#: Intervals of the unit manoeuvre (piecewise-constant speeds, RK4 per interval).
INTERVALS = 32
#: A coordinate counts as returned to 0 when it is within this of it.
RETURN_TOLERANCE = 1e-8
#: NLP solves for all coordinates (the car with two trailers needs 40); the coordinates whose
#: solves no longer fit are extrapolated.  A count, not seconds: the same model gets the same
#: sizes on any machine and under any load.
SOLVE_BUDGET = 48
#: ``q`` of the extrapolation ``kappa_r = A q^r / r!`` when no weight past 1 was solved.
DEFAULT_GROWTH = 0.25


@dataclass(frozen=True)
class Displacements:
    """The pure displacement ``kappa_i`` of every privileged coordinate by a manoeuvre of
    unit speed and unit duration on the homogeneous approximation.

    Attributes
    ----------
    weights: ``r_i`` of the coordinates.
    coefficients: ``kappa_i`` (1 for the coordinates of weight 1, which the inputs move
        directly; ``None`` where no manoeuvre tried moved the coordinate).
    estimated: per coordinate, whether ``kappa_i`` was extrapolated from the lower weights
        (geometrically, per weight) because the time budget ended before its NLPs.
    """

    weights: tuple[int, ...]
    coefficients: tuple[float | None, ...]
    estimated: tuple[bool, ...] = ()


def bracket_displacements(approximation, parameter_values=None, solve_budget: int = SOLVE_BUDGET) -> Displacements:
    """``kappa_i``: the largest ``|z_i(1)|`` over speeds ``|v_j| <= 1`` on ``[0, 1]`` from
    ``z(0) = 0`` with every other coordinate of weight at most ``r_i`` back at 0 at ``t = 1``,
    for the homogeneous approximation ``h`` (theory note, Section 5); one small NLP per
    weight, solved for each coordinate and sign from sinusoidal manoeuvres (the classical
    bracket-generating inputs: one speed at frequency 1, another at frequencies up to the
    weight).

    The result is a lower estimate of the box of the ball-box theorem (a local optimum of a
    non-convex problem), which is all a characteristic size needs.  The coordinates are
    solved by increasing weight within ``solve_budget`` NLP solves; those whose solves no
    longer fit (a degree of nonholonomy of 8 needs hundreds) are extrapolated from the lower
    weights."""
    z = list(approximation.states)
    v = list(approximation.inputs)
    n, m = len(z), len(v)
    r = _weights(approximation)
    problems: dict[int, tuple] = {}
    t = (np.arange(INTERVALS) + 0.5) / INTERVALS
    out: list[float | None] = [1.0 if w <= 1 else None for w in r]
    estimated = [False] * n
    left = solve_budget
    for i in sorted(range(n), key=lambda k: r[k]):
        if r[i] <= 1:
            continue
        # the dilation by -1 (z_k -> (-1)^(r_k) z_k, v -> -v) maps manoeuvres to manoeuvres:
        # for an odd weight, the largest -z_i is the largest z_i
        signs = (1.0,) if r[i] % 2 else (1.0, -1.0)
        solves = len(signs) * m * (m - 1) * r[i]
        if solves > left:
            out[i], estimated[i] = _extrapolated(r, out, estimated, r[i]), True
            continue
        left -= solves
        if r[i] not in problems:
            problems[r[i]] = _problem(approximation, r, r[i], parameter_values)
        solver, kept = problems[r[i]]
        at = kept.index(i)
        free = np.zeros(len(kept))
        free[at] = np.inf
        best = 0.0
        for sign in signs:
            for guess in _manoeuvres(m, r[i], t):
                res = solver(x0=ca.vec(guess), p=sign * (free > 0), lbx=-1, ubx=1, lbg=-free, ubg=free)
                g = np.abs(np.array(res["g"]).ravel())
                if np.delete(g, at).max(initial=0.0) > RETURN_TOLERANCE:
                    continue
                best = max(best, -float(res["f"]))
        out[i] = best if best > 0 else None
    return Displacements(weights=tuple(r), coefficients=tuple(out), estimated=tuple(estimated))


def unit_coefficients(approximation, parameter_values=None):
    """The approximation with the coefficient of every monomial of ``h`` replaced by its sign,
    or ``None`` where they all are ``+-1`` already: for a car with trailers its chained form
    (``zdot_3 = v z_2 / l`` becomes ``v z_2``), the same brackets without the vehicle's lengths."""
    gens = [*approximation.states, *approximation.inputs]
    values = dict(parameter_values or {})
    h, changed = [], False
    for entry in approximation.h:
        entry = sp.expand(sp.sympify(entry).xreplace(values))
        if entry == 0:
            h.append(entry)
            continue
        terms = sp.Poly(entry, *gens).terms()
        changed |= any(abs(c) != 1 for _, c in terms)
        h.append(sp.Add(*(sp.sign(c) * sp.Mul(*(g**k for g, k in zip(gens, powers))) for powers, c in terms)))
    return replace(approximation, h=tuple(h)) if changed else None


def _problem(approximation, r: list[int], weight: int, parameter_values) -> tuple[ca.Function, list[int]]:
    """The unit manoeuvre's NLP on the coordinates of weight at most ``weight``, which the
    approximation's triangular form lets move on their own (``zdot_k`` depends on lighter
    coordinates only), and their indices.  One NLP for each of them and either sign: the
    direction of ``z(1)`` to maximise is a parameter, and which coordinates must return to 0
    is said by the bounds on ``z(1)``."""
    kept = [k for k in range(len(r)) if r[k] <= weight]
    z = [approximation.states[k] for k in kept]
    v = list(approximation.inputs)
    m = len(v)
    h = to_casadi_function([approximation.h[k] for k in kept], [z, v], "h", parameter_values=parameter_values)
    U = ca.SX.sym("U", m, INTERVALS)
    x = ca.SX.zeros(len(kept))
    for k in range(INTERVALS):
        x, _ = rk4(h, x, U[:, k], 1.0 / INTERVALS, 1)
    direction = ca.SX.sym("p", len(kept))
    solver = ca.nlpsol("kappa", "ipopt", {"x": ca.vec(U), "p": direction, "f": -ca.dot(direction, x), "g": x},
                       {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
                        "ipopt.max_iter": 200, "ipopt.tol": 1e-10})
    return solver, kept


def _extrapolated(r: list[int], kappa: list, estimated: list[bool], weight: int) -> float:
    """``kappa`` at ``weight`` from the solved coordinates, as ``A q^r / r!``: ``z_r`` is an
    ``r``-fold iterated integral of speeds bounded by 1, and the simplex of unit time it
    integrates over has the volume ``1 / r!``.  ``q`` is fitted to the two deepest solved
    weights; with only weight 1 solved it is ``1 / 4``, which gives the unicycle's ``1/8`` at
    weight 2."""
    solved: dict[int, float] = {}
    for w, k, e in zip(r, kappa, estimated):
        if k is not None and not e:
            solved[w] = max(k, solved.get(w, 0.0))
    top = max(solved)
    lighter = [w for w in solved if w < top]
    if lighter:
        below = max(lighter)
        ratio = solved[top] / solved[below] * math.factorial(top) / math.factorial(below)
        q = ratio ** (1.0 / (top - below))
    else:
        q = DEFAULT_GROWTH
    return solved[top] * q ** (weight - top) * math.factorial(top) / math.factorial(weight)


def _weights(approximation) -> list[int]:
    w = approximation.coordinates.weights
    return [int(x) for x in w]


def _manoeuvres(m: int, weight: int, t: np.ndarray):
    """Sinusoidal speed profiles: speed j at frequency 1, speed k at 1..weight."""
    for j in range(m):
        for k in range(m):
            if j == k:
                continue
            for f in range(1, weight + 1):
                g = np.zeros((m, t.size))
                g[j] = np.sin(2 * np.pi * t)
                g[k] = np.cos(2 * np.pi * f * t)
                yield g
