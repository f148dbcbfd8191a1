"""The residual ``R = f - h`` of a system with drift and its exponent ``eta`` of (4) (theory §9).

The orders come from Taylor monomials: no privileged coordinates are involved, and the
setpoint's shift ``x -> p + x`` is the only change of variables.
"""

from __future__ import annotations

from math import ceil, floor

import sympy as sp

from ..errors import VerificationError
from ..model._model import Model
from ..symbolic._budget import check_budget, symbolic_stage
from ..symbolic._zero import is_zero
from ..symbolic.homogeneity import HomogeneityParameters
from ..symbolic.residual import Residual
from ._equilibrium import _numeric
from ._numbers import _fraction, _rational
from ._taylor import _analytic_form, _component_monomials, _degree

__all__ = ["drift_residual"]


def _shifted_f(model: Model) -> list[sp.Expr]:
    """``f(p + x, u)``, with ``Abs``, ``sign``, ... resolved as they are near the setpoint."""
    shift = {x: p + x for x, p in zip(model.states, model.setpoint) if p != 0}
    out = []
    for i in range(model.n):
        e = _analytic_form(sp.sympify(model.f[i]), model, i)
        out.append(e.xreplace(shift) if shift else e)
    return out


@symbolic_stage("residual")
def drift_residual(model: Model, hp: HomogeneityParameters, *, max_order: int = 40) -> Residual:
    """``R = f(p + x, u) - h(x, u)`` with the orders of (4), from Taylor monomials.

    The order of ``R_i`` is the lowest weighted degree of the monomials of ``f_i`` that
    ``h_i`` drops; it is certain once every monomial of higher total degree has a larger
    weighted degree (total degree ``k`` gives at least ``k * min(r, s)``), and the Taylor
    order is raised until then.

    Parameters
    ----------
    model: the model with drift.
    hp: the homogeneity parameters ``(r, s, tau)`` and the approximation ``h``.
    max_order: highest Taylor order tried for one component.

    Returns
    -------
    :class:`designer.symbolic.residual.Residual` with ``eta = min_i (order_i - r_i - tau)``.

    Raises
    ------
    VerificationError: if ``eta <= 0`` (``h`` is no approximation in the sense of (4)), or
        a nonzero component has no Taylor monomial up to ``max_order``.
    BudgetExceeded: past the time budget of the stage (:mod:`designer.symbolic._budget`).

    Examples
    --------
    >>> import sympy as sp
    >>> from designer.model._loading import load_model
    >>> from designer.symbolic.homogeneity import HomogeneityParameters
    >>> boat = load_model("boat")
    >>> x1, x2, x3, x4, x5, x6 = boat.states
    >>> (u1, u2), (m, I) = boat.inputs, sp.symbols("m I")
    >>> h = (x4, x5, x6, u1 / m, u1 * x3 / m, u2 / I)
    >>> hp = HomogeneityParameters(boat.states, boat.inputs, h, r=(1, 2, 1, 1, 2, 1), s=(1, 1), tau=0)
    >>> res = drift_residual(boat, hp)
    >>> res.orders, res.eta
    ((None, None, None, 3, 4, None), 2)
    """
    n = model.n
    r = [_fraction(v, "r") for v in hp.r]
    s = [_fraction(v, "s") for v in hp.s]
    tau = _fraction(hp.tau, "tau")
    w_min = min(r + s)
    comps = [sp.expand(fi - hi) for fi, hi in zip(_shifted_f(model), hp.h)]
    orders: list[sp.Rational | None] = []
    for i in range(n):
        if is_zero(_numeric(comps[i], model)):
            comps[i] = sp.Integer(0) if is_zero(comps[i]) else comps[i]
            orders.append(None)
            continue
        order = max(1, floor((r[i] + tau) / w_min) + 1)
        while True:
            check_budget()  # the Taylor order doubles: the expansions grow fast
            dropped = [
                _degree(e, r, s)
                for e, _ in _component_monomials(model, i, order)
                if _degree(e, r, s) != r[i] + tau
            ]
            low = min(dropped) if dropped else None
            if low is not None and low <= (order + 1) * w_min:
                orders.append(_rational(low))
                break
            if order >= max_order:
                raise VerificationError(
                    f"model {model.name!r}: residual component {i + 1} is not zero but has no Taylor monomial of total "
                    f"degree <= {max_order}; its order in alpha could not be found."
                )
            order = min(max_order, max(2 * order, ceil(low / w_min) if low is not None else 0))
    margins = [o - hp.r[i] - hp.tau for i, o in enumerate(orders) if o is not None]
    eta = min(margins) if margins else None
    if eta is not None and eta <= 0:
        raise VerificationError(f"residual exponent eta = {eta} <= 0: h is not an approximation in the sense of (4).")
    return Residual(
        states=tuple(model.states),
        inputs=tuple(model.inputs),
        components=tuple(comps),
        orders=tuple(orders),
        eta=eta,
        r=tuple(hp.r),
        s=tuple(hp.s),
        tau=hp.tau,
    )
