"""Settings the designer proposes for a model nobody tuned (theory note, Section 12).

:func:`propose_settings` fills in every setting that neither the model file nor the
caller stated (origin ``default``) from what the analysis found, and records for each
that it was ``proposed`` and why.  The rules, measured on the library's vehicles
(docs/choosing-settings.md, ``benchmarks/new_vehicles.py``):

* **Cost degree.** ``d = 2 lcm(r, s)`` makes every exponent of (7) an even integer; past
  :data:`MAX_DEGREE` (a car with one trailer: 24, two trailers: 120) the cost spans more
  orders of magnitude than floating point holds near the setpoint, and ``d = 2 max(r, s)``
  is proposed instead: every exponent ``d / r_i >= 2`` keeps the cost twice continuously
  differentiable and homogeneous of degree ``d``, which is all Theorem 3.5 asks.
* **Objective scaling.** The value falls by many orders of magnitude along a run: each
  solve's objective is divided by the cost of its initial guess and Ipopt's barrier is
  updated adaptively (theory note, Section 11), with the shifted primal warm start.
* **Sampling time and horizon.** What must be long enough is the horizon *time*
  ``T = N dt``, and it grows with the degree of nonholonomy (the shunting manoeuvres get
  longer): :data:`HORIZON_TIME` per degree, at ``dt =`` :data:`SAMPLING_TIME`.
* **Duration.** :data:`RUN_TIME` per degree of nonholonomy, long enough to settle.
* **Input bounds.** None: the proposal does not invent actuator limits; bounds make the
  horizon needed longer (state them in ``[controller]`` where they are known).

A proposal never overrides a stated value: the library's paper vehicles keep the paper's.

>>> from designer import load_model, design
>>> d = design(load_model("unicycle"), {"certify": False})
>>> d.settings.controller.horizon, d.settings.origin("horizon").origin
(30, 'proposed')
"""

from __future__ import annotations

import math
from functools import reduce
from typing import Any

import sympy as sp

from .settings import DesignSettings

__all__ = ["HORIZON_TIME", "MAX_DEGREE", "RUN_TIME", "SAMPLING_TIME", "depth", "propose_settings"]

#: Largest cost degree ``2 lcm(r, s)`` kept as it is; beyond it ``2 max(r, s)`` is proposed.
MAX_DEGREE = 24

#: Proposed sampling time, seconds.
SAMPLING_TIME = 0.2

#: Proposed horizon time ``T = N dt`` by degree of nonholonomy (the deepest weight), seconds.
HORIZON_TIME = {1: 2.0, 2: 6.0, 3: 6.0, 4: 12.0, 5: 16.0}

#: Proposed closed-loop duration by degree of nonholonomy, seconds.
RUN_TIME = {1: 20.0, 2: 40.0, 3: 60.0, 4: 80.0, 5: 100.0}


def depth(analysis) -> int:
    """The degree of nonholonomy of the kinematics (driftless), or the largest homogeneity
    weight of the system with drift: what the horizon has to grow with."""
    la = getattr(analysis, "lie_algebra", None)
    if la is not None:
        return int(la.degree_of_nonholonomy)
    return int(max(sp.ceiling(r) for r in analysis.homogeneity.r))


def _by_depth(table: dict[int, float], k: int) -> float:
    if k in table:
        return table[k]
    top = max(table)
    # past the table: grow linearly with the depth, as between its last two rows
    return table[top] + (k - top) * (table[top] - table[top - 1])


def _weights(analysis) -> tuple[sp.Rational, ...]:
    ext = getattr(analysis, "extension", None)
    hp = ext.homogeneity if ext is not None else analysis.homogeneity
    return tuple(sp.Rational(x) for x in (*hp.r, *hp.s))


def _lcm_degree(weights) -> sp.Rational:
    num = reduce(lambda a, b: a * b // math.gcd(a, b), (int(w.p) for w in weights), 1)
    den = reduce(math.gcd, (int(w.q) for w in weights))
    return sp.Rational(2 * num, den)


def propose_settings(analysis, settings: DesignSettings) -> DesignSettings:
    """``settings`` with a proposal for every setting still at its default (origin
    ``proposed``, with the reason); stated settings are kept as they are."""
    stated = settings.stated()
    changes: dict[str, tuple[Any, str]] = {}
    k = depth(analysis)
    weights = _weights(analysis)

    if "d" not in stated and "d_rule" not in stated:
        d_lcm = _lcm_degree(weights)
        if d_lcm > MAX_DEGREE:
            d = 2 * max(weights)
            changes["d"] = (
                d,
                f"2 lcm(r, s) = {d_lcm} spans too many orders of magnitude for floating point near the setpoint; "
                f"2 max(r, s) = {d} keeps every exponent d/r_i >= 2",
            )
    if "objective_scale" not in stated:
        changes["objective_scale"] = ("value", "the value falls by many orders of magnitude along a run: each solve "
                                               "is scaled by the cost of its initial guess")
        if "mu_strategy" not in stated:
            changes["mu_strategy"] = ("adaptive", "with the scaled objective, Ipopt's adaptive barrier update")
        if "warm_start" not in stated:
            changes["warm_start"] = ("primal", "the previous plan shifted by one interval")
    dt = settings.controller.dt
    if "dt" not in stated:
        dt = SAMPLING_TIME
        changes["dt"] = (dt, f"{SAMPLING_TIME} s: fine enough for the manoeuvres, cheap per closed-loop second")
    if "horizon" not in stated:
        T = _by_depth(HORIZON_TIME, k)
        N = max(1, int(round(T / dt)))
        changes["horizon"] = (N, f"T = N dt = {N * dt:g} s for a degree of nonholonomy of {k}")
    if "duration" not in stated:
        changes["duration"] = (_by_depth(RUN_TIME, k), f"long enough to settle at a degree of nonholonomy of {k}")
    out = settings
    for name, (value, why) in changes.items():
        out = out.with_changes({name: value}, origin="proposed", why=why)
    return out
