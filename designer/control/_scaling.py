"""The sizes by which ``variable_scaling = "dilation"`` divides the NLP's variables.

Near the setpoint the coordinates of a deep system are far below 1 (a coordinate of weight
``r_i`` is of the size ``eps_i rho^r_i`` at the homogeneous norm ``rho``), where the solver's
absolute tolerances and its tiny-step test no longer see them.  The size of variable ``i`` at
a state ``x`` is ``t_i`` with ``l(p + t_i e_i, 0) = l(x, 0)``: the size it has alone at the
state's level of the stage cost.  For the cost (7), ``c_i |z_i|^(d / r_i)``, that is
``eps_i rho^r_i``, the dilation of the homogeneous approximation that takes the cost's unit
sphere to ``x`` (theory note, Section 12), computed here from the cost itself, whatever its
coordinates.

The generated module (:mod:`designer.products.codegen`) holds this file's code from the
comment "Sizes of the dilation" on, so that it scales exactly as the library does: keep it to
numpy and casadi.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

__all__ = ["axis_cost", "dilation_sizes"]


# Sizes of the dilation (variable_scaling = "dilation"), as designer computes them.
def axis_cost(stage_cost, setpoint, n, m, name="axis_cost"):
    """``t -> (l(p + t_i e_i, 0))_i``, ``i`` over the ``n`` states and ``m`` inputs: the stage cost
    ``stage_cost(x, u)`` with one variable at ``t_i`` and the others at the setpoint ``p`` (inputs 0);
    ``name``: the function's (the C controller's is ``mpc_axis_cost``)."""
    t = ca.SX.sym("t", n + m)
    rows = []
    for i in range(n + m):
        e = ca.SX.zeros(n + m)
        e[i] = t[i]
        rows.append(stage_cost(ca.DM(setpoint) + e[:n], e[n:]))
    return ca.Function(name, [t], [ca.vertcat(*rows)], ["t"], ["l"])


def dilation_sizes(axis, level, X, U, setpoint):
    """The size of each state and input (``n + m`` numbers in ``(0, 1]``) at the cost level
    ``level = l(x, 0)`` of the measured state: ``t_i`` with ``axis(t)_i = level`` (a bisection in
    ``log10 t`` over ``[-300, 300]``), at least the largest ``|X - setpoint|`` and ``|U|`` of the
    initial guess's states ``X`` and inputs ``U`` (its scaled plan stays within 1), at most 1
    (far from the setpoint nothing is scaled), and 1 where the cost does not reach the level
    along that axis or the level is not positive."""
    k = axis.size1_in(0)
    if not 0 < level < np.inf:
        return np.ones(k)
    lo, hi = np.full(k, -300.0), np.full(k, 300.0)
    with np.errstate(over="ignore"):
        reaches = np.array(axis(np.full(k, 1e300))).ravel() > level
    for _ in range(60):  # to 1e-15 of a decade
        mid = (lo + hi) / 2
        below = np.array(axis(10.0 ** mid)).ravel() <= level
        lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
    guess = np.concatenate([np.abs(np.asarray(X) - setpoint).max(axis=0), np.abs(np.asarray(U)).max(axis=0)])
    sizes = np.where(reaches, np.fmax(10.0 ** hi, guess), 1.0)
    return np.where(np.isfinite(sizes), np.minimum(sizes, 1.0), 1.0)
