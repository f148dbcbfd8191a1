"""Weights, linear adapted coordinates and privileged coordinates (theory §3-4).

Construction (Bellaïche; Jean 2014, Sec. 2.1.3):

1. linear adapted coordinates ``y = B (q - p)`` whose rows of weight ``s`` vanish on
   ``L^{s-1}(p)``.  Where a state axis itself qualifies we take it (``y_j = q_k - p_k``),
   so that a model already written in privileged coordinates keeps them, with their
   names and signs (the paper's ``r = (1, 3, 2, 1)`` over ``(x, y, theta, phi)``);
2. ``z_j = y_j - sum_{k=2}^{w_j-1} h_{j,k}(y_1..y_{j-1})`` with
   ``h_{j,k} = sum_{|a|=k, w(a)<w_j} [Y_1^{a_1} ... Y_{j-1}^{a_{j-1}}(y_j - sum_{q<k} h_{j,q})](p) y^a / a!``,
   ``Y`` the frame dual to ``y``;
3. the inverse ``y(z)`` by back substitution (the map is triangular).

Every result is verified: ``ord_p(z_j) = w_j`` is recomputed from the model's own
fields by iterated Lie derivatives; a mismatch raises :class:`VerificationError`.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from math import factorial
from typing import Sequence

import sympy as sp

from sympy.polys.matrices import DomainMatrix

from ..errors import VerificationError
from ._budget import check_budget, symbolic_stage
from ._jets import Jet, JetSpace, VectorJet, _truncate
from .lie_algebra import LieAlgebra, lie_algebra
from ..model._model import Model

__all__ = ["PrivilegedCoordinates", "privileged_coordinates", "nonholonomic_order"]


@dataclass(frozen=True)
class PrivilegedCoordinates:
    """Privileged coordinates ``z(q)`` at the setpoint, with their inverse.

    Attributes
    ----------
    algebra: the Lie algebra data they were built from.
    symbols: ``z1, ..., zn`` in output order.
    weights: ``w_j`` per coordinate (output order).
    z_of_q: ``z_j`` as expressions in the model's states and parameters.
    q_of_z: each state ``q_k`` as a polynomial in ``z`` (the explicit inverse).
    linear: the matrix ``B`` of the linear adapted coordinates ``y = B (q - p)``.
    orders: the verified nonholonomic orders ``ord_p(z_j)`` (equal to ``weights``).
    aligned: whether ``z_j`` starts with the state of the same index (the model's
        coordinates are linear adapted ones, up to the corrections).
    """

    algebra: LieAlgebra
    symbols: tuple[sp.Symbol, ...]
    weights: tuple[int, ...]
    z_of_q: tuple[sp.Expr, ...]
    q_of_z: tuple[sp.Expr, ...]
    linear: sp.ImmutableMatrix
    orders: tuple[int, ...]
    aligned: bool
    # construction-order data for the later stages
    construction_order: tuple[int, ...]  # output index of each construction index
    z_jets: tuple[Jet, ...]  # construction order, exact polynomials in xi
    xi_of_z: tuple[sp.Expr, ...]  # xi_k = q_k - p_k as polynomials in the z symbols

    @property
    def model(self) -> Model:
        return self.algebra.model

    @property
    def substitution(self) -> dict[sp.Symbol, sp.Expr]:
        """``{z_j: z_j(q)}``, to write formulas in the model's states."""
        return dict(zip(self.symbols, self.z_of_q))

    def _repr_latex_(self) -> str:
        rows = " \\\\ ".join(
            f"{sp.latex(s)} &= {sp.latex(e)} & (w={w})" for s, e, w in zip(self.symbols, self.z_of_q, self.weights)
        )
        return f"$\\begin{{aligned}}{rows}\\end{{aligned}}$"


def _choose_linear_coordinates(A: sp.Matrix, zero, weights: Sequence[int], space, params) -> sp.Matrix:
    """Rows ``b_j`` with ``b_j`` vanishing on ``L^{w_j-1}(p)``, preferring state axes.

    ``zero[i][k]`` says whether ``A[i, k]`` vanishes at the true values; ranks are taken
    in the jets' domain with the same decision.
    """
    n = A.shape[0]
    rows: list[sp.Matrix] = []

    def rank(M: sp.Matrix) -> int:
        if M.rows == 0 or M.cols == 0:
            return 0
        dm = DomainMatrix([[space.from_sympy(e) for e in r] for r in M.tolist()], M.shape, space.domain)
        return _rank(dm, lambda c: space.value_is_zero(c, params))

    for s in sorted(set(weights)):
        block = [k for k, w in enumerate(weights) if w == s]
        lower = [k for k, w in enumerate(weights) if w < s]

        def restricted(bs):
            return sp.Matrix([[(b * A[:, k])[0] for k in block] for b in bs]) if bs else sp.zeros(0, len(block))

        chosen: list[sp.Matrix] = []
        for i in range(n):
            if len(chosen) == len(block):
                break
            if any(not zero[i][k] for k in lower):
                continue
            e = sp.zeros(1, n)
            e[i] = 1
            if rank(restricted(chosen + [e])) > len(chosen):
                chosen.append(e)
        if len(chosen) < len(block):
            lowerA = A[:, lower] if lower else sp.zeros(n, 0)
            basis = lowerA.T.nullspace() if lower else [sp.eye(n)[:, i] for i in range(n)]
            for b in basis:
                if len(chosen) == len(block):
                    break
                b = b.T
                if rank(restricted(chosen + [b])) > len(chosen):
                    chosen.append(b)
        if len(chosen) < len(block):  # pragma: no cover - impossible for a true flag
            raise VerificationError("could not complete linear adapted coordinates; the flag is inconsistent")
        rows.extend(chosen)
    return sp.Matrix.vstack(*rows)


def _rank(M: DomainMatrix, is_zero) -> int:
    """Rank by elimination with pivots decided at the true values."""
    rows = [list(r) for r in M.to_list()]
    rank = 0
    ncols = M.shape[1]
    for col in range(ncols):
        pivot = next((i for i in range(rank, len(rows)) if rows[i][col] and not is_zero(rows[i][col])), None)
        if pivot is None:
            continue
        rows[rank], rows[pivot] = rows[pivot], rows[rank]
        p = rows[rank][col]
        for i in range(rank + 1, len(rows)):
            c = rows[i][col]
            if c:
                f = c / p
                rows[i] = [a - f * b for a, b in zip(rows[i], rows[rank])]
        rank += 1
    return rank


def _words(m: int, length: int):
    return itertools.product(range(m), repeat=length)


def _truncated(f: Jet, degree: int) -> Jet:
    """``f`` without its monomials above ``degree`` (still exact up to ``degree``)."""
    if f.precision <= degree:
        return f
    return Jet(_truncate(f.poly, degree), degree)


def nonholonomic_order(space: JetSpace, fields: Sequence[VectorJet], f: Jet, limit: int, is_zero=None) -> int:
    """Least ``k`` with some ``X_{i1}..X_{ik} f (p) != 0`` (``limit + 1`` if none up to ``limit``)."""
    is_zero = is_zero or (lambda c: c == space.domain.zero)
    if not is_zero(f.value()):
        return 0
    # After k derivatives only the monomials of degree <= limit - k can still reach the
    # value at p, so each level is truncated there (this keeps long words cheap).
    level = [_truncated(f, limit)]
    for k in range(1, limit + 1):
        nxt = []
        seen: set = set()
        for g in level:
            check_budget()  # m^k Lie derivatives at level k
            for X in fields:
                h = space.lie_derivative(X, g)
                if h.precision < 0:
                    raise VerificationError("Taylor order too small to verify the nonholonomic order")
                if not is_zero(h.value()):
                    return k
                h = _truncated(h, limit - k)
                if h.poly and h.poly not in seen:  # zero and repeated jets add no new words
                    seen.add(h.poly)
                    nxt.append(h)
        level = nxt
    return limit + 1


def _apply_sequence(
    space: JetSpace, frame: Sequence[VectorJet], f: Jet, seq: tuple[int, ...], cache: dict, length: int
) -> Jet:
    """``Y_{seq[-1]} ... Y_{seq[0]} f``, kept only to the degree that words of ``length``
    fields can still bring down to the value at p."""
    if seq in cache:
        return cache[seq]
    if not seq:
        return _truncated(f, length)
    prev = _apply_sequence(space, frame, f, seq[:-1], cache, length)
    if not prev.poly:  # a zero prefix: every longer word is zero too
        cache[seq] = prev
        return prev
    out = _truncated(space.lie_derivative(frame[seq[-1]], prev), length - len(seq))
    cache[seq] = out
    return out


@symbolic_stage("privileged coordinates")
def privileged_coordinates(model_or_algebra: Model | LieAlgebra, *, symbols: Sequence[sp.Symbol] | None = None) -> PrivilegedCoordinates:
    """Privileged coordinates at the setpoint, verified (theory §4).

    Parameters
    ----------
    model_or_algebra: a driftless model or its :func:`~designer.symbolic.lie_algebra.lie_algebra`.
    symbols: names for the coordinates (default ``z1..zn``).

    Raises
    ------
    VerificationError: if some ``ord_p(z_j) != w_j`` (never returned silently).
    """
    la = model_or_algebra if isinstance(model_or_algebra, LieAlgebra) else lie_algebra(model_or_algebra)
    model = la.model
    n = model.n
    space = la.space
    params = model.parameter_values
    w = list(la.weights)
    values = [X.value() for X in la.frame_jets]  # Y_j(p) in the jets' domain
    A = sp.Matrix([[space.to_expr(c) for c in v] for v in values]).T  # columns Y_j(p)
    # which entries vanish at the true numbers (parameters' values, cos(1/4), ...)
    zero = [[space.value_is_zero(values[k][i], params) for k in range(n)] for i in range(n)]
    B = _choose_linear_coordinates(A, zero, w, space, params)
    K = space.domain
    BA = DomainMatrix([[space.from_sympy(e) for e in row] for row in (B * A).tolist()], (n, n), K)
    Linv = BA.inv()
    # frame dual to y: Y'_k = sum_i Y_i (L^{-1})_{ik}
    frame: list[VectorJet] = []
    for k in range(n):
        acc = None
        for i in range(n):
            coefficient = Linv[i, k].element
            if not coefficient:
                continue
            term = la.frame_jets[i].scale(coefficient)
            acc = term if acc is None else acc + term
        frame.append(acc)
    ysyms = sp.symbols(f"y1:{n + 1}", cls=sp.Dummy)
    y_lin = [sum(B[j, k] * space.xi[k] for k in range(n)) for j in range(n)]

    def to_jet(expr_in_y: sp.Expr) -> Jet:
        return space.exact(sp.expand(expr_in_y.xreplace(dict(zip(ysyms, y_lin)))))

    corrections: list[sp.Expr] = []  # sum_k h_{j,k}(y), construction order
    for j in range(n):
        total = sp.Integer(0)
        lower = [i for i in range(j) if w[i] < w[j]]
        for k in range(2, w[j]):
            g = to_jet(ysyms[j] - total)
            cache: dict = {}
            h = sp.Integer(0)
            for alpha in _multi_indices(len(lower), k, [w[i] for i in lower], w[j] - 1):
                check_budget()
                seq = tuple(i for i, a in sorted(zip(lower, alpha), reverse=True) for _ in range(a))
                val = _apply_sequence(space, frame, g, seq, cache, k).value()
                if not val or (not space.field.faithful and space.value_is_zero(val, params)):
                    continue
                coeff = space.to_expr(val) / sp.Mul(*[factorial(a) for a in alpha])
                h += coeff * sp.Mul(*[ysyms[i] ** a for i, a in zip(lower, alpha)])
            total += h
        corrections.append(sp.expand(total))
    z_y = [ysyms[j] - corrections[j] for j in range(n)]
    z_jets = tuple(to_jet(e) for e in z_y)

    # independent verification of the orders, with the model's own fields
    def vanishes(c) -> bool:
        return space.value_is_zero(c, params)

    orders = []
    for j in range(n):
        o = nonholonomic_order(space, la.field_jets, z_jets[j], w[j], vanishes)
        orders.append(o)
        if o != w[j]:
            raise VerificationError(
                f"privileged coordinate {j + 1} has nonholonomic order {o} but weight {w[j]}; "
                "the construction failed its check (please report this model)."
            )

    # output order: the model's state order where the linear part is a state axis
    perm = _state_permutation(B)
    aligned = perm is not None
    if perm is None:
        perm = list(range(n))  # construction index j -> output index
    out_syms = tuple(symbols) if symbols is not None else sp.symbols(f"z1:{n + 1}")
    zsyms_c = [out_syms[perm[j]] for j in range(n)]  # construction j -> its symbol
    # inverse: y_j = z_j + corrections_j(y_<j)
    y_of_z: list[sp.Expr] = []
    for j in range(n):
        y_of_z.append(sp.expand(zsyms_c[j] + corrections[j].xreplace(dict(zip(ysyms[:j], y_of_z)))))
    Binv = B.inv()
    xi_of_z = tuple(sp.expand(sum(Binv[k, j] * y_of_z[j] for j in range(n))) for k in range(n))
    point = space.point  # the setpoint as the jets have it (0.3 read as 3/10)
    q_of_z = tuple(sp.expand(space.readable(p + e)) for p, e in zip(point, xi_of_z))
    shift = {ys: sum(B[j, k] * (model.states[k] - point[k]) for k in range(n)) for j, ys in enumerate(ysyms)}
    z_q_c = [sp.expand(space.readable(e.xreplace(shift))) for e in z_y]
    z_of_q = [None] * n
    weights = [0] * n
    out_orders = [0] * n
    for j in range(n):
        z_of_q[perm[j]] = z_q_c[j]
        weights[perm[j]] = w[j]
        out_orders[perm[j]] = orders[j]
    B_out = sp.Matrix.vstack(*[B[perm.index(i), :] for i in range(n)]).applyfunc(space.readable)
    return PrivilegedCoordinates(
        algebra=la,
        symbols=out_syms,
        weights=tuple(weights),
        z_of_q=tuple(z_of_q),
        q_of_z=q_of_z,
        linear=sp.ImmutableMatrix(B_out),
        orders=tuple(out_orders),
        aligned=aligned,
        construction_order=tuple(perm),
        z_jets=z_jets,
        xi_of_z=xi_of_z,
    )


def _multi_indices(length: int, total: int, weights: Sequence[int] | None = None, budget: int | None = None):
    """All ``alpha in N^length`` with ``|alpha| = total`` (and ``sum alpha_i weights_i <= budget``).

    The weighted bound prunes while enumerating: the privileged corrections of a coordinate
    of weight 19 need few of the ``C(35, 17)`` multi-indices of its total degree.
    """
    if weights is None:
        weights, budget = [0] * length, 0
    if length == 0:
        if total == 0:
            yield ()
        return
    if length == 1:
        if total * weights[0] <= budget:
            yield (total,)
        return
    rest_min = min(weights[1:])
    for a in range(total, -1, -1):
        left = budget - a * weights[0]
        if left < 0 or (total - a) * rest_min > left:
            continue
        for rest in _multi_indices(length - 1, total - a, weights[1:], left):
            yield (a,) + rest


def _state_permutation(B: sp.Matrix) -> list[int] | None:
    """Construction index -> state index when every row of ``B`` is a unit vector."""
    n = B.shape[0]
    perm = []
    for j in range(n):
        nz = [k for k in range(n) if B[j, k] != 0]
        if len(nz) != 1 or B[j, nz[0]] != 1:
            return None
        perm.append(nz[0])
    return perm if sorted(perm) == list(range(n)) else None
