"""The standing assumptions of Section 4: a model with drift whose setpoint is an equilibrium.

Every stage of :mod:`designer.drift` expands ``f`` at ``(p, 0)``; that expansion is a
homogeneous approximation (Definition 2.1) only when ``f(p, 0) = 0``, and the MPC's
setpoint needs the same (theory §9).
"""

from __future__ import annotations

import sympy as sp

from ..errors import ModelError
from ..model._model import Model
from ..symbolic._budget import check_budget, symbolic_stage
from ..symbolic._zero import is_zero

__all__ = ["check_equilibrium"]


def _state_name(model: Model, i: int) -> str:
    return f"d{model.states[i].name}/dt = {model.f[i]}"


def _numeric(expr: sp.Expr, model: Model) -> sp.Expr:
    return sp.sympify(expr).subs(model.parameter_values)


def _require_drift(model: Model) -> None:
    if model.kind != "drift":
        raise ModelError(
            f"model {model.name!r} is driftless kinematics; drift analysis needs xdot = f(x, u) "
            "(use designer.analysis.analyze, or model.second_order())."
        )


@symbolic_stage("equilibrium check")
def check_equilibrium(model: Model) -> None:
    """Raise :class:`ModelError` unless ``f(p, 0) = 0`` (the design's standing assumption).

    Parameters
    ----------
    model: a model with drift ``xdot = f(x, u)``.

    Raises
    ------
    ModelError: naming the values ``f(p, 0)``, symbolic and with the parameters' values.

    Examples
    --------
    >>> import sympy as sp
    >>> from designer.model._model import Model
    >>> x, v, u = sp.symbols("x v u")
    >>> check_equilibrium(Model("pendulum", (x, v), (u,), f=sp.Matrix([v, -sp.sin(x) + u])))
    >>> check_equilibrium(Model("offset", (x, v), (u,), f=sp.Matrix([v + 1, u])))  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    designer.errors.ModelError: model 'offset': the setpoint is not an equilibrium: f(p, 0) = [1, 0] ...
    """
    at = dict(zip(model.states, model.setpoint))
    at.update({u: sp.Integer(0) for u in model.inputs})
    values = []
    for e in model.f:
        check_budget()  # one simplify per component
        values.append(sp.simplify(sp.sympify(e).xreplace(at)))
    if any(not is_zero(_numeric(v, model)) for v in values):
        shown = ", ".join(str(v) for v in values)
        nums = [sp.nsimplify(_numeric(v, model)) for v in values]
        numeric = "" if nums == values else f" (= [{', '.join(map(str, nums))}] with the parameters' values)"
        raise ModelError(
            f"model {model.name!r}: the setpoint is not an equilibrium: f(p, 0) = [{shown}]{numeric} at "
            f"p = {model.setpoint_dict_str()}, u = 0; a homogeneous approximation (and the MPC's setpoint) needs "
            "f(p, 0) = 0. Choose a setpoint where the system rests with zero input, or shift the input."
        )
