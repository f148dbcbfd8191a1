"""The model moved to its setpoint: the dynamics and stage cost in the deviations ``q - p``,
which the NLP, its roll-outs and the plant integrate (``MPCController.f_dev``, ``F_dev``)."""

from __future__ import annotations

import sympy as sp

from ..model._model import Model

__all__ = ["centred_model", "setpoint_shift"]


def setpoint_shift(model: Model) -> dict[sp.Symbol, sp.Expr]:
    """``{q: q + p}`` for each state ``q`` whose setpoint ``p`` is not 0 (empty at the origin): the
    substitution that moves an expression in the states to the setpoint."""
    return {q: q + sp.sympify(v) for q, v in zip(model.states, model.setpoint) if sp.sympify(v) != 0}


def centred_model(model: Model, cost: sp.Expr) -> tuple[sp.ImmutableMatrix, sp.Expr] | None:
    """The dynamics and the stage cost of ``model`` moved to its setpoint, ``q -> p + q``, in
    SymPy (where ``cos(theta + pi/2)`` is ``-sin(theta)`` and ``(x + 2) - 2`` is ``x``,
    exactly), or ``None`` for a setpoint at the origin.  The states then stand for the
    deviations from the setpoint."""
    moved = setpoint_shift(model)
    if not moved:
        return None
    return model.f.xreplace(moved), sp.sympify(cost).xreplace(moved)
