"""Nilpotent (homogeneous) approximation in privileged coordinates (theory §5).

Each field written in ``z`` has components ``a_ij(z) = (X_i z_j)(q(z))``.  Expanded in
weighted degree (``deg z_k = w_k``) the terms below ``w_j - 1`` vanish (this is what
privileged means, and it is checked), and the approximation keeps the terms of
degree exactly ``w_j - 1``: ``h(z, v) = sum_i v_i Xhat_i(z)``.  It is
``(r, s, 0)``-homogeneous in the sense of Definition 2.1 with ``r = w``,
``s = (1, ..., 1)``; that identity (2) is checked by substitution.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import sympy as sp
from sympy.polys.rings import PolyElement, ring

from ..errors import VerificationError
from ._budget import check_budget, symbolic_stage
from ._jets import Jet, JetSpace
from .privileged import PrivilegedCoordinates
from ._zero import is_zero

__all__ = ["HomogeneousApproximation", "homogeneous_approximation", "weighted_components", "weighted_terms",
           "is_homogeneous"]


@dataclass(frozen=True)
class HomogeneousApproximation:
    """``zdot = h(z, v)``, the homogeneous approximation of the kinematics.

    Attributes
    ----------
    coordinates: the privileged coordinates it is written in.
    states: ``z1..zn``.
    inputs: the model's inputs ``v``.
    h: ``h_j(z, v)`` per coordinate (output order).
    fields: the approximating fields ``Xhat_i`` (tuples of components).
    """

    coordinates: PrivilegedCoordinates
    states: tuple[sp.Symbol, ...]
    inputs: tuple[sp.Symbol, ...]
    h: tuple[sp.Expr, ...]
    fields: tuple[tuple[sp.Expr, ...], ...]

    def _repr_latex_(self) -> str:
        rows = " \\\\ ".join(f"\\dot {sp.latex(s)} &= {sp.latex(e)}" for s, e in zip(self.states, self.h))
        return f"$\\begin{{aligned}}{rows}\\end{{aligned}}$"


def _wdeg(monom: Sequence[int], weights: Sequence[int]) -> int:
    return sum(a * w for a, w in zip(monom, weights))


def _wmul(a: PolyElement, b: PolyElement, weights: Sequence[int], maxdeg: int) -> PolyElement:
    R = a.ring
    out: dict = {}
    zero = R.domain.zero
    bl = [(_wdeg(m, weights), m, c) for m, c in b.items()]
    for ma, ca in a.items():
        check_budget()  # per row of the product, as in _jets._mul
        da = _wdeg(ma, weights)
        if da > maxdeg:
            continue
        for db, mb, cb in bl:
            if da + db <= maxdeg:
                m = tuple(i + j for i, j in zip(ma, mb))
                out[m] = out.get(m, zero) + ca * cb
    return R({m: c for m, c in out.items() if c})


def weighted_components(space: JetSpace, pc: PrivilegedCoordinates, f: Jet, maxdeg: int) -> dict[int, sp.Expr]:
    """``f(q(z))`` split by weighted degree ``<= maxdeg`` (exact up to ``f``'s precision).

    Returns ``{degree: homogeneous part}`` as expressions in ``pc.symbols`` (coefficients as
    ``JetSpace.to_expr`` gives them).
    """
    parts: dict[int, sp.Expr] = {}
    for d, terms in weighted_terms(space, pc, f, maxdeg).items():
        parts[d] = sum((space.to_expr(c) * sp.Mul(*[s**e for s, e in zip(pc.symbols, monom)]) for monom, c in terms),
                       sp.Integer(0))
    return parts


def vanishing_part(space: JetSpace, terms, params) -> bool:
    """Whether every coefficient of ``terms`` (``(monomial, coefficient)`` pairs) vanishes at the
    parameters' values and the true constants."""
    return all(space.value_is_zero(c, params) for _, c in terms)


_XI_IN_Z: dict = {}  # (id of xi_of_z, domain) -> (xi_of_z, ring, polynomials): kept alive with its key


def _xi_in_z(space: JetSpace, pc: PrivilegedCoordinates):
    """``xi = q - p`` as polynomials in ``z`` over the jets' domain, converted once per coordinates
    and domain (the approximation and the residual call :func:`weighted_terms` per field and
    coordinate, and converting the expressions dominated at generic angles)."""
    key = (id(pc.xi_of_z), space.domain)
    hit = _XI_IN_Z.get(key)
    if hit is not None and hit[0] is pc.xi_of_z:
        return hit[1], hit[2]
    Rz = ring(pc.symbols, space.domain)[0]
    xi_z = [space.field.poly_from_expr(Rz, sp.expand(e)) if e != 0 else Rz.zero for e in pc.xi_of_z]
    if len(_XI_IN_Z) > 8:
        _XI_IN_Z.clear()
    _XI_IN_Z[key] = (pc.xi_of_z, Rz, xi_z)
    return Rz, xi_z


def weighted_terms(space: JetSpace, pc: PrivilegedCoordinates, f: Jet, maxdeg: int) -> dict[int, list]:
    """``f(q(z))`` by weighted degree ``<= maxdeg``: ``{degree: [(monomial in z, coefficient)]}``."""
    if f.precision < maxdeg:
        raise VerificationError(f"jet precision {f.precision} is below the weighted degree {maxdeg} asked for")
    Rz, xi_z = _xi_in_z(space, pc)
    wts = pc.weights
    powers: dict[tuple[int, int], PolyElement] = {}

    def power(k: int, e: int) -> PolyElement:
        if e == 0:
            return Rz.one
        key = (k, e)
        if key not in powers:
            powers[key] = _wmul(power(k, e - 1), xi_z[k], wts, maxdeg)
        return powers[key]

    total = Rz.zero
    for monom, c in f.poly.items():
        if sum(monom) > maxdeg:
            continue
        term = Rz.one * c
        for k, e in enumerate(monom):
            if e:
                term = _wmul(term, power(k, e), wts, maxdeg)
                if not term:
                    break
        total += term
    parts: dict[int, list] = {}
    for monom, c in total.items():
        parts.setdefault(_wdeg(monom, wts), []).append((monom, c))
    return parts


@symbolic_stage("homogeneous approximation")
def homogeneous_approximation(pc: PrivilegedCoordinates) -> HomogeneousApproximation:
    """The nilpotent approximation ``h`` (theory §5), verified.

    Raises
    ------
    VerificationError: if a component has terms of weighted degree below ``w_j - 1``
        or the result is not homogeneous (Definition 2.1).
    """
    la = pc.algebra
    model = la.model
    space = la.space
    n, m = model.n, model.m
    params = model.parameter_values
    out_index = pc.construction_order
    fields: list[list[sp.Expr]] = [[sp.Integer(0)] * n for _ in range(m)]
    for i, X in enumerate(la.field_jets):
        for jc, zj in enumerate(pc.z_jets):
            j = out_index[jc]
            wj = pc.weights[j]
            a = space.lie_derivative(X, zj)
            parts = weighted_terms(space, pc, a, wj - 1)
            for d, terms in parts.items():
                if d < wj - 1 and not vanishing_part(space, terms, params):
                    e = sum(space.readable(space.to_expr(c)) * sp.Mul(*[s**k for s, k in zip(pc.symbols, mo)])
                            for mo, c in terms)
                    raise VerificationError(
                        f"field X{i + 1}, coordinate z{j + 1}: a term {e} of weighted degree {d} < w - 1 = {wj - 1}; "
                        "the coordinates are not privileged."
                    )
            top = sum((space.to_expr(c) * sp.Mul(*[s**k for s, k in zip(pc.symbols, mo)])
                       for mo, c in parts.get(wj - 1, ())), sp.Integer(0))
            # top has its coefficients in the field's own symbols (rational functions, no
            # trigonometry); only h, expanded below, is shown, so no simplify where it cannot help
            if space.field.back:  # the numbers the symbols stand for, in the model's functions
                fields[i][j] = sp.factor_terms(space.readable(top))
            elif top.free_symbols - set(pc.symbols):  # parameters: simplify the rational coefficients
                fields[i][j] = sp.simplify(top)
            else:  # a polynomial with rational coefficients is simplest expanded
                fields[i][j] = sp.expand(top)
    h = tuple(sp.expand(sum(v * fields[i][j] for i, v in enumerate(model.inputs))) for j in range(n))
    approx = HomogeneousApproximation(
        coordinates=pc,
        states=pc.symbols,
        inputs=model.inputs,
        h=h,
        fields=tuple(tuple(F) for F in fields),
    )
    if not is_homogeneous(h, pc.symbols, model.inputs, pc.weights, [1] * m, 0):
        raise VerificationError("the approximation fails the homogeneity identity (2); please report this model.")
    return approx


def is_homogeneous(h, states, inputs, r, s, tau) -> bool:
    """Check (2): ``h(Lambda_a x, Delta_a u) == a^tau Lambda_a h(x, u)`` by substitution."""
    a = sp.Symbol("alpha", positive=True)
    sub = {x: a**ri * x for x, ri in zip(states, r)}
    sub.update({u: a**si * u for u, si in zip(inputs, s)})
    for hi, ri in zip(h, r):
        lhs = sp.sympify(hi).xreplace(sub)
        if not is_zero(lhs - a**tau * a**ri * hi):
            return False
    return True
