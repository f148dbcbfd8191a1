"""The domain of analyticity: how large the box of the certificate of (4) may be.

The box must stay inside the domain where the residual is analytic: ``tan(g)``
needs ``g`` away from ``pi/2 + k pi``, a division, ``log``, ``sqrt`` or ``Abs`` needs
its argument away from zero.  :func:`admissible_radius` computes the largest such
``rho`` (exactly when the arguments are affine, otherwise a rigorous lower bound by
interval bisection); a ``rho`` beyond it is refused.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
from typing import Iterable, Sequence

import sympy as sp

from ._interval import _ball, _finite, _Ops, _Program


@dataclass(frozen=True)
class AdmissibleRadius:
    """The largest box radius keeping the residual analytic.

    Attributes
    ----------
    bound: ``rho`` must stay below this (``sympy.oo`` when nothing limits it).
    exact: ``True`` when ``bound`` is the exact supremum (affine arguments); otherwise
        it is a rigorous lower bound found by interval bisection and ``rho <= bound``
        is accepted.
    reason: the subexpression that sets the bound, in words (``"tan(z4) needs
        |z4| < pi/2"``), or ``""``.
    kind: ``"tan"``, ``"nonzero"``, ``"positive"``, ``"atan2"`` or ``""`` (nothing limits).
    subexpression: the singular subexpression (``tan(z4)``), or ``None``.
    argument: what must stay away from the singularity (``z4``), or ``None``.
    """

    bound: sp.Expr
    exact: bool
    reason: str
    kind: str = ""
    subexpression: sp.Expr | None = None
    argument: sp.Expr | None = None

    @property
    def is_finite(self) -> bool:
        return bool(self.bound != sp.oo)

    def allows(self, rho: sp.Expr) -> bool:
        """Whether the box of radius ``rho`` stays in the domain of analyticity."""
        if not self.is_finite:
            return True
        return bool(rho < self.bound) if self.exact else bool(rho <= self.bound)

    def __str__(self) -> str:
        if not self.is_finite:
            return "no singularity limits rho"
        rel = "<" if self.exact else "<="
        return f"rho {rel} {self.bound} (~{float(self.bound):.6g}): {self.reason}"


def _guards(expr: sp.Expr) -> list[tuple[str, sp.Expr, sp.Expr]]:
    """``(kind, argument, subexpression)`` for every place the expression can be singular.

    kinds: ``"tan"`` (argument away from ``pi/2 + k pi``), ``"nonzero"``, ``"positive"``,
    ``"atan2"`` (argument is the pair ``(y, x)``: ``x > 0`` or ``y != 0``).
    """
    out = []
    for e in sp.preorder_traversal(expr):
        if isinstance(e, sp.tan):
            out.append(("tan", e.args[0], e))
        elif e.is_Pow:
            base, ex = e.args
            if base.is_number:
                continue
            if ex.is_Integer:
                if ex < 0:
                    out.append(("nonzero", base, e))
            else:
                out.append(("positive", base, e))
        elif isinstance(e, sp.log):
            out.append(("positive", e.args[0], e))
        elif isinstance(e, sp.Abs):
            out.append(("nonzero", e.args[0], e))
        elif isinstance(e, sp.atan2):
            out.append(("atan2", sp.Tuple(*e.args), e))
    return out


def _box_range(expr: sp.Expr, variables: Sequence[sp.Symbol], rho: Fraction, pieces: int = 64):
    """A rigorous enclosure of ``expr`` over ``[-rho, rho]^d`` (as a list of piece balls)."""
    vs = [v for v in variables if v in expr.free_symbols]
    prog = _Program(expr, vs)
    ops = _Ops(series=False)
    if not vs:
        return [prog.run([], ops)]
    work = [tuple((-rho, rho) for _ in vs)]
    out = []
    # bisect the widest variable until the budget is used; keep all pieces
    while work and len(work) + len(out) < pieces:
        box = work.pop(0)
        k = max(range(len(vs)), key=lambda i: box[i][1] - box[i][0])
        lo, hi = box[k]
        mid = (lo + hi) / 2
        work.append(box[:k] + ((lo, mid),) + box[k + 1 :])
        work.append(box[:k] + ((mid, hi),) + box[k + 1 :])
    out.extend(work)
    res = []
    for box in out:
        res.append(prog.run([_ball(lo, hi) for lo, hi in box], ops))
    return res


def _guard_holds(kind: str, arg: sp.Expr, variables, rho: Fraction) -> bool:
    if kind == "atan2":
        y, x = arg.args
        return _guard_holds("positive", x, variables, rho) or _guard_holds("nonzero", y, variables, rho)
    balls = _box_range(arg, variables, rho)
    if not all(_finite(b) for b in balls):
        return False
    if kind == "tan":
        # connected range: every piece must avoid the poles, and the union too
        whole = balls[0]
        for b in balls[1:]:
            whole = whole.union(b)
        return bool(whole.cos().abs_lower() > 0)
    whole = balls[0]
    for b in balls[1:]:
        whole = whole.union(b)
    if kind == "nonzero":
        return not whole.contains(0)
    return bool(whole > 0)


def _affine(arg: sp.Expr, variables) -> tuple[sp.Expr, list[sp.Expr]] | None:
    vs = [v for v in variables if v in arg.free_symbols]
    if not vs:
        return sp.nsimplify(arg), []
    try:
        poly = sp.Poly(arg, *vs)
    except sp.PolynomialError:
        return None
    if poly.total_degree() > 1:
        return None
    c0 = poly.coeff_monomial(1)
    coeffs = [poly.coeff_monomial(v) for v in vs]
    if not all(sp.sympify(c).is_number for c in [c0, *coeffs]):
        return None
    return sp.sympify(c0), [sp.sympify(c) for c in coeffs]


def _describe(kind: str, sub: sp.Expr, arg: sp.Expr, bound: sp.Expr) -> str:
    if kind == "tan":
        return f"{sub} needs {arg} to stay between the poles of tan, so rho < {bound}"
    if kind == "positive":
        return f"{sub} needs {arg} > 0 on the box, so rho < {bound}"
    if kind == "atan2":
        return f"{sub} needs its second argument positive or its first nonzero, so rho < {bound}"
    return f"{sub} needs {arg} != 0 on the box, so rho < {bound}"


def _guard_radius(kind: str, arg: sp.Expr, sub: sp.Expr, variables) -> AdmissibleRadius:
    """The supremum of admissible radii for one guard."""
    if kind != "atan2":
        aff = _affine(arg, variables)
    else:
        aff = None
    if aff is not None:
        c0, coeffs = aff
        S = sp.Add(*[sp.Abs(c) for c in coeffs])
        if kind == "tan":
            k = sp.floor(c0 / sp.pi + sp.Rational(1, 2))
            dist = sp.Min(c0 - (k * sp.pi - sp.pi / 2), (k * sp.pi + sp.pi / 2) - c0)
        elif kind == "nonzero":
            dist = sp.Abs(c0)
        else:
            dist = c0 if c0 > 0 else sp.Integer(0)
        dist = sp.nsimplify(sp.simplify(dist))
        if dist <= 0:
            return AdmissibleRadius(sp.Integer(0), True, f"{sub} is singular at the setpoint", kind, sub, arg)
        if S == 0:
            return AdmissibleRadius(sp.oo, True, "")
        bound = sp.simplify(dist / S)
        return AdmissibleRadius(bound, True, _describe(kind, sub, arg, bound), kind, sub, arg)
    # nonlinear argument: rigorous lower bound by bisection on rho
    holds = lambda r: _guard_holds(kind, arg, variables, r)  # noqa: E731
    lo, hi = Fraction(0), None
    r = Fraction(1)
    if holds(r):
        lo = r
        while r < 2**20:
            r *= 2
            if not holds(r):
                hi = r
                break
            lo = r
        if hi is None:
            return AdmissibleRadius(sp.oo, True, "")
    else:
        hi = r
        while r > Fraction(1, 2**20):
            r /= 2
            if holds(r):
                lo = r
                break
            hi = r
        if lo == 0:
            return AdmissibleRadius(
                sp.Integer(0), False, f"{sub} is singular at (or next to) the setpoint", kind, sub, arg
            )
    for _ in range(24):
        mid = (lo + hi) / 2
        if holds(mid):
            lo = mid
        else:
            hi = mid
    bound = sp.Rational(lo.numerator, lo.denominator)
    reason = _describe(kind, sub, arg, sp.Float(bound, 6)).replace("rho <", "rho <=")
    return AdmissibleRadius(bound, False, reason, kind, sub, arg)


def admissible_radius(
    components: Iterable[sp.Expr], variables: Sequence[sp.Symbol]
) -> AdmissibleRadius:
    """The largest ``rho`` such that the components are analytic on ``[-rho, rho]^d``.

    Because ``a in [0, 1]`` shrinks the box, the scaled arguments
    ``(Lambda_a z, Delta_a v)`` stay in the same box, so this also keeps
    ``a -> R_i(Lambda_a z, Delta_a v)`` analytic on ``[0, 1]``.

    Examples
    --------
    >>> import sympy as sp
    >>> z, v = sp.symbols("z v")
    >>> admissible_radius([v * (sp.tan(z) - z)], [z, v]).bound
    pi/2
    """
    best = AdmissibleRadius(sp.oo, True, "")
    for comp in components:
        for kind, arg, sub in _guards(comp):
            g = _guard_radius(kind, arg, sub, variables)
            if g.bound < best.bound:
                best = g
    return best
