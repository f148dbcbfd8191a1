"""The min-plus fixed-point equations for the weights ``r`` (theory §9, paper Section 4).

Every ``h_i`` of Definition 2.1 is nonzero exactly when

    ``r_i + tau = min over the monomials x^a u^b of f_i of (a.r + b.s)``,

a monotone fixed-point equation ``r = T(r)`` for fixed ``s`` and ``tau``.  It is solved
on a grid of small weights by interval propagation (the inequalities ``a.r + b.s >= r_i
+ tau`` and the equalities a single attainable monomial forces) and branching; the
work is bounded by a node budget.
"""

from __future__ import annotations

import itertools
from fractions import Fraction
from math import floor
from typing import Iterable, Sequence

import sympy as sp

from ..errors import NoHomogeneityFound, SettingsError
from ..model._model import Model
from ..symbolic._budget import check_budget, symbolic_stage
from ._equilibrium import _require_drift
from ._numbers import _fraction, _lcm, _rational
from ._taylor import Exponents, taylor_monomials

__all__ = ["fixed_point_weights"]


class _OutOfWork(Exception):
    pass


class _Budget:
    """The node budget of the search; each node also looks at the stage's clock."""

    def __init__(self, limit: int) -> None:
        self.limit = limit
        self.used = 0

    def spend(self) -> None:
        self.used += 1
        if self.used > self.limit:
            raise _OutOfWork
        check_budget()  # BudgetExceeded past the time budget, however many nodes are left


def _terms(exps: Iterable[Exponents], n: int, s: Sequence[int], tau: int) -> list[tuple[Exponents, int]]:
    """``(a, c)`` with ``c = b.s - tau`` (integer units) per monomial, dominated ones removed.

    ``(a, c)`` is dominated by ``(a', c')`` when ``a' <= a`` and ``c' <= c``: its degree is
    then never smaller, so it neither bounds nor attains the minimum alone.
    """
    best: dict[Exponents, int] = {}
    for e in exps:
        a = e[:n]
        c = sum(b * sj for b, sj in zip(e[n:], s)) - tau
        if a not in best or c < best[a]:
            best[a] = c
    items = sorted(best.items(), key=lambda kv: (sum(kv[0]), kv[1]))
    kept: list[tuple[Exponents, int]] = []
    for a, c in items:
        if not any(c2 <= c and all(x <= y for x, y in zip(a2, a)) for a2, c2 in kept):
            kept.append((a, c))
    return kept


def _value(a: Exponents, c: int, r: Sequence[int]) -> int:
    return c + sum(ak * rk for ak, rk in zip(a, r) if ak)


def _propagate(ineqs, terms, lo: list, hi: list, step: int) -> bool:
    """Tighten ``lo <= r <= hi`` (integer units, multiples of ``step``); ``False`` if infeasible."""
    n = len(lo)
    changed = True
    while changed:
        changed = False
        extra = []
        for i in range(n):
            # r_i = min_k (a_k.r + c_k) >= min_k (a_k.lo + c_k), and some term must reach r_i <= hi_i
            lows = [(_value(a, c, lo), a, c) for a, c in terms[i]]
            m_lo = min(v for v, _, _ in lows)
            if m_lo > lo[i]:
                lo[i] = -((-m_lo) // step) * step
                changed = True
            reach = [(a, c) for v, a, c in lows if v <= hi[i]]
            if not reach:
                return False
            if len(reach) == 1:  # the only term that can attain the minimum: an equality
                a, c = reach[0]
                coeffs = {k: -ak for k, ak in enumerate(a) if ak}
                coeffs[i] = coeffs.get(i, 0) + 1
                extra.append(({k: v for k, v in coeffs.items() if v}, -c))
        for coeffs, c in itertools.chain(ineqs, extra):
            # sum_k coeffs_k r_k + c >= 0
            top = c + sum(e * (hi[k] if e > 0 else lo[k]) for k, e in coeffs.items())
            if top < 0:
                return False
            for k, e in coeffs.items():
                rest = top - e * (hi[k] if e > 0 else lo[k])
                if e > 0:
                    bound = -(rest // e)  # ceil(-rest / e)
                    bound = -((-bound) // step) * step
                    if bound > lo[k]:
                        lo[k] = bound
                        changed = True
                else:
                    bound = (rest // -e) // step * step
                    if bound < hi[k]:
                        hi[k] = bound
                        changed = True
                if lo[k] > hi[k]:
                    return False
    return True


def _fixed_points(
    monos: Sequence[Iterable[Exponents]],
    n: int,
    s: Sequence[Fraction],
    tau: Fraction,
    q: int,
    max_weight: Fraction,
    budget: _Budget,
) -> list[tuple[Fraction, ...]]:
    """All ``r`` on the grid ``k/q <= max_weight`` with ``r_i + tau = min_k (a_k.r + b_k.s)``."""
    Q = _lcm(q, tau.denominator, *(sj.denominator for sj in s))
    step = Q // q
    top = floor(max_weight * q) * step
    terms = [_terms(e, n, [int(sj * Q) for sj in s], int(tau * Q)) for e in monos]
    if any(not t for t in terms) or top < step:
        return []
    ineqs = []
    for i in range(n):
        for a, c in terms[i]:
            coeffs = {k: ak for k, ak in enumerate(a) if ak}
            coeffs[i] = coeffs.get(i, 0) - 1
            ineqs.append(({k: v for k, v in coeffs.items() if v}, c))
    found: list[tuple[int, ...]] = []

    def visit(lo: list, hi: list) -> None:
        budget.spend()
        if not _propagate(ineqs, terms, lo, hi, step):
            return
        open_ = [k for k in range(n) if lo[k] < hi[k]]
        if not open_:
            r = tuple(lo)
            if all(min(_value(a, c, r) for a, c in terms[i]) == r[i] for i in range(n)):
                found.append(r)
            return
        k = min(open_, key=lambda j: (hi[j] - lo[j], j))
        for v in range(lo[k], hi[k] + 1, step):
            lo2, hi2 = list(lo), list(hi)
            lo2[k] = hi2[k] = v
            visit(lo2, hi2)

    visit([step] * n, [top] * n)
    return [tuple(Fraction(v, Q) for v in r) for r in found]


def _grid(max_weight, denominator, tau):
    if not isinstance(denominator, int) or denominator < 1:
        raise SettingsError(f"the largest denominator of the weights must be a positive integer, got {denominator!r}.")
    W = _fraction(max_weight, "max_weight")
    if W < 1:
        raise SettingsError(f"max_weight must be at least 1, got {max_weight!r}.")
    raw = tau if isinstance(tau, (list, tuple, range)) else (tau,)
    taus = tuple(sorted({_fraction(t, "tau") for t in raw}, key=lambda t: (abs(t), t)))
    if not taus:
        raise SettingsError("give at least one value of tau.")
    grid = [Fraction(k, denominator) for k in range(1, floor(W * denominator) + 1)]
    return denominator, W, taus, grid


def _search_order(W: Fraction, taus: Sequence[Fraction], q: int) -> int:
    """Total degree beyond which no monomial can be active or violate a constraint."""
    return max(1, floor((W + max(max(taus), Fraction(0))) * q))


@symbolic_stage("homogeneity parameters")
def fixed_point_weights(
    model: Model,
    s: Sequence[object],
    tau: object = 0,
    *,
    max_weight: object = 4,
    denominator: int = 1,
    max_nodes: int = 100_000,
) -> tuple[tuple[sp.Rational, ...], ...]:
    """Every ``r`` on the grid ``{k / denominator : 0 < k / denominator <= max_weight}``
    with ``r_i + tau = min over the monomials of f_i of (a.r + b.s)`` (all ``h_i != 0``).

    Solved by interval propagation of the min-plus equations and branching on the
    variable with the fewest values left; ``max_nodes`` bounds the work.

    Parameters
    ----------
    model: a model with drift and ``f(p, 0) = 0``.
    s: the input weights ``s_j`` (Definition 2.1), one per input.
    tau: the degree of homogeneity.
    max_weight, denominator: the grid of the weights ``r_i``.
    max_nodes: bound on the search nodes.

    Returns
    -------
    The solutions ``r``, sorted.

    Raises
    ------
    NoHomogeneityFound: when the search needs more than ``max_nodes`` nodes.
    BudgetExceeded: past the time budget of the stage (:mod:`designer.symbolic._budget`).
    SettingsError: for a wrong number of input weights or an invalid grid.

    Examples
    --------
    >>> from designer.model._loading import load_model
    >>> fixed_point_weights(load_model("boat"), s=(1, 1))
    ((1, 2, 1, 1, 2, 1),)
    """
    _require_drift(model)
    q, W, taus, grid = _grid(max_weight, denominator, _fraction(tau, "tau"))
    s_f = tuple(_fraction(v, "s_j") for v in s)
    if len(s_f) != model.m:
        raise SettingsError(f"{len(s_f)} input weights for {model.m} inputs.")
    order = _search_order(W, taus, q)
    monos = taylor_monomials(model, order)
    budget = _Budget(max_nodes)
    try:
        found = _fixed_points([tuple(mi) for mi in monos], model.n, s_f, taus[0], q, W, budget)
    except _OutOfWork:
        raise NoHomogeneityFound(
            f"model {model.name!r}: the fixed-point search for s = {list(s)} stopped after {max_nodes} nodes; "
            "raise max_nodes."
        ) from None
    return tuple(tuple(_rational(v) for v in r) for r in sorted(found))
