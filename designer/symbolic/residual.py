"""The residual ``R = G v - h`` in privileged coordinates and its exponent in (4).

Condition (4) asks ``|R_i(Lambda_a z, Delta_a v)| <= M a^(r_i + tau + eta)``.  Here we
find, for each component, the lowest power of ``a`` in ``R_i(Lambda_a z, Delta_a v)``
(its *order*) and ``eta = min_i (order_i - r_i - tau)`` over the nonzero components,
from Taylor jets of the fields of increasing precision.  Certified constants
``rho, M`` are computed by :mod:`designer.certificate`.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from ._budget import check_budget, symbolic_stage
from .approximation import vanishing_part, weighted_terms
from ..errors import VerificationError
from .homogeneity import HomogeneityParameters
from ._jets import JetSpace
from .privileged import PrivilegedCoordinates
from ._zero import is_zero

__all__ = ["Residual", "residual"]


@dataclass(frozen=True)
class Residual:
    """``R = G v - h`` with the orders of (4).

    Attributes
    ----------
    states, inputs: ``z1..zn`` and ``v``.
    components: exact ``R_j(z, v)`` (output order).
    orders: lowest power of ``alpha`` in ``R_j(Lambda_a z, Delta_a v)``; ``None`` where ``R_j = 0``.
    eta: ``min_j (orders_j - r_j - tau)`` over the nonzero components (``None`` if ``R = 0``).
    r, s, tau: the homogeneity parameters used.
    """

    states: tuple[sp.Symbol, ...]
    inputs: tuple[sp.Symbol, ...]
    components: tuple[sp.Expr, ...]
    orders: tuple[int | None, ...]
    eta: sp.Rational | None
    r: tuple[sp.Rational, ...]
    s: tuple[sp.Rational, ...]
    tau: sp.Rational

    @property
    def margins(self) -> tuple[sp.Rational | None, ...]:
        """``orders_j - r_j - tau`` per component."""
        return tuple(None if o is None else o - r - self.tau for o, r in zip(self.orders, self.r))


def _exact_components(pc: PrivilegedCoordinates, h) -> list[sp.Expr]:
    model = pc.model
    q_sub = dict(zip(model.states, pc.q_of_z))
    out = []
    dyn = model.dynamics()
    for zq, hj in zip(pc.z_of_q, h):
        check_budget()
        grad = [sp.diff(zq, q) for q in model.states]
        zdot = sum(g * f for g, f in zip(grad, dyn) if g != 0)
        out.append(sp.expand(sp.sympify(zdot).xreplace(q_sub)) - hj)
    return out


@symbolic_stage("residual")
def residual(pc: PrivilegedCoordinates, hp: HomogeneityParameters, *, max_order: int | None = None) -> Residual:
    """Residual components and their orders in ``alpha`` (condition (4)).

    Parameters
    ----------
    pc: privileged coordinates of the kinematics.
    hp: the kinematic homogeneity parameters (``r = w``, ``s``, ``tau``).
    max_order: highest weighted degree to search for the leading residual term
        (default ``4 r + 4`` with ``r`` the degree of nonholonomy).
    """
    la = pc.algebra
    model = la.model
    params = model.parameter_values
    comps = _exact_components(pc, hp.h)
    r_deg = la.degree_of_nonholonomy
    cap = max_order if max_order is not None else 4 * r_deg + 4
    fields = [list(X) for X in model.vector_fields]
    s_min_per_input = list(hp.s)
    orders: list[int | None] = [None] * model.n
    pending = [j for j in range(model.n) if not is_zero(comps[j])]
    # Residual orders are usually w_j + 1 or w_j + 2: start just above the weights and
    # widen slowly, since the jets' size grows steeply with their order.
    P = max(la.order, max(pc.weights) + 2)
    while pending:
        space, jets = JetSpace.for_fields(fields, model.states, model.setpoint, P, xi=la.space.xi,
                                          coefficients=la.space.field)
        still = []
        for j in pending:
            jc = pc.construction_order.index(j)
            zj = space.convert(pc.z_jets[jc])
            wj = pc.weights[j]
            best = None
            for i, X in enumerate(jets):
                check_budget()
                parts = weighted_terms(space, pc, space.lie_derivative(X, zj), P)
                for d in sorted(parts):
                    if d <= wj - 1:
                        continue  # the approximation's degree (and below, checked zero)
                    if not vanishing_part(space, parts[d], params):
                        cand = s_min_per_input[i] + d
                        best = cand if best is None else min(best, cand)
                        break
            if best is None:
                still.append(j)
            else:
                orders[j] = best
        pending = still
        if pending:
            if P >= cap:
                raise VerificationError(
                    f"residual components {[j + 1 for j in pending]} are not zero but have no term of weighted "
                    f"degree <= {cap}; raise max_order."
                )
            P = min(P + 2, cap)
    margins = [o - r - hp.tau for o, r in zip(orders, hp.r) if o is not None]
    eta = min(margins) if margins else None
    if eta is not None and eta <= 0:
        raise VerificationError(f"residual exponent eta = {eta} <= 0: h is not an approximation in the sense of (4).")
    return Residual(
        states=pc.symbols,
        inputs=model.inputs,
        components=tuple(comps),
        orders=tuple(orders),
        eta=eta,
        r=hp.r,
        s=hp.s,
        tau=hp.tau,
    )
