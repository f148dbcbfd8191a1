"""The braking tail of a shifted plan: the input that stops the velocity states in one interval.

Suboptimal MPC keeps its decrease when the previous plan, shifted by one interval, is still a
candidate (:meth:`~designer.control.controller.MPCController._rolled_shift`).  Its new last
interval needs an input: repeating the last one drives away from where the plan ended, and for
the second-order extension (5), ``d/dt v = D u``, braking the velocities to 0 keeps the plan
where it ended.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sympy as sp

__all__ = ["Brake", "brake_map"]


@dataclass(frozen=True)
class Brake:
    """Velocity states driven by the inputs alone, ``d/dt x[states] = B u`` with ``B``
    constant and invertible (the second-order extension (5): ``d/dt v = D u``)."""

    states: tuple[int, ...]
    inverse: tuple[tuple[float, ...], ...]  # B^-1

    def input(self, x: np.ndarray, dt: float) -> np.ndarray:
        """The input that brings those states from ``x`` to 0 in one interval of ``dt``."""
        return -np.array(self.inverse) @ np.asarray(x, float)[list(self.states)] / dt


def brake_map(model) -> Brake | None:
    """The :class:`Brake` of ``model``, or ``None`` where no ``m`` states have derivatives
    ``B u`` (constant, invertible ``B``, nothing else): a model with drift or with
    first-order inputs."""
    params = model.parameter_values
    inputs = list(model.inputs)
    states, rows = [], []
    for k, fk in enumerate(model.f):
        fk = sp.expand(sp.sympify(fk).subs(params))
        if fk == 0 or fk.free_symbols - set(inputs):
            continue
        row = [fk.coeff(u) for u in inputs]
        if sp.expand(fk - sum(c * u for c, u in zip(row, inputs))) != 0 or any(not c.is_number for c in row):
            continue
        states.append(k)
        rows.append([float(c) for c in row])
    if len(states) != len(inputs):
        return None
    B = np.array(rows)
    if abs(np.linalg.det(B)) < 1e-12:
        return None
    inverse = np.linalg.inv(B)
    return Brake(states=tuple(states), inverse=tuple(tuple(float(v) for v in r) for r in inverse))
