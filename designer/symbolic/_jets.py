"""Truncated Taylor jets of vector fields and functions at a point.

Every quantity the design needs at the setpoint ``p`` (brackets up to length ``r``,
Lie derivatives of coordinates up to order ``r``, the weighted-degree ``w_j - 1``
part of the fields in privileged coordinates) depends only on finitely many
derivatives of the fields at ``p``.  Working with their Taylor polynomials in
``xi = q - p``, truncated to the order that is still exact, replaces the
expression swell of naive symbolic bracketing by sparse polynomial arithmetic
(``sympy.polys.rings``).

A :class:`Jet` is a polynomial together with its *precision*: every monomial of
total degree ``<= precision`` is exact, higher ones are dropped.  Products keep the
smaller precision, a derivative loses one order.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from math import factorial
from typing import Iterable, Sequence

import sympy as sp
from sympy.polys.constructor import construct_domain
from sympy.polys.polyerrors import CoercionFailed
from sympy.polys.rings import PolyElement, PolyRing, ring

from ._budget import check_budget, symbolic_stage
from ._domains import CoefficientField, coefficient_field, exact_point, reference_domain_only

__all__ = ["Jet", "JetSpace", "VectorJet"]

EXACT = 10**9  # precision of a polynomial known exactly


@dataclass(frozen=True)
class Jet:
    """A function's Taylor polynomial, exact up to total degree ``precision``."""

    poly: PolyElement
    precision: int

    def __add__(self, other: "Jet") -> "Jet":
        prec = min(self.precision, other.precision)
        return Jet(_truncate(self.poly + other.poly, prec), prec)

    def __sub__(self, other: "Jet") -> "Jet":
        prec = min(self.precision, other.precision)
        return Jet(_truncate(self.poly - other.poly, prec), prec)

    def scale(self, c) -> "Jet":
        return Jet(self.poly * c, self.precision)

    def value(self):
        """The value at the expansion point (the constant term)."""
        if self.precision < 0:
            raise ValueError("jet precision exhausted: increase the expansion order")
        return self.poly.coeff(1) if self.poly else self.poly.ring.domain.zero

    def is_zero(self) -> bool:
        return not self.poly


def _diff(p: PolyElement, k: int) -> PolyElement:
    """``dp/dxi_k`` by the variable's index (``PolyElement.diff`` looks the generator up by
    equality of polynomials, which dominated the privileged coordinates of long chains)."""
    R = p.ring
    out = {}
    domain = R.domain
    for m, c in p.items():
        e = m[k]
        if e:
            out[m[:k] + (e - 1,) + m[k + 1:]] = c * domain.convert(e) if e != 1 else c
    return R.from_dict(out) if out else R.zero


def _truncate(p: PolyElement, order: int) -> PolyElement:
    if order >= EXACT or not p:
        return p
    if order < 0:
        return p.ring.zero
    R = p.ring
    return R({m: c for m, c in p.items() if sum(m) <= order})


def _mul(a: PolyElement, b: PolyElement, order: int) -> PolyElement:
    """Product truncated to total degree ``order`` without forming the dropped terms."""
    if order >= EXACT:
        return a * b
    if not a or not b:
        return a.ring.zero
    R = a.ring
    out: dict = {}
    zero = R.domain.zero
    b_items = sorted(((sum(m), m, c) for m, c in b.items()), key=lambda t: t[0])
    for ma, ca in a.items():
        check_budget()  # one product of large jets can take long: look at the clock per row
        da = sum(ma)
        if da > order:
            continue
        for db, mb, cb in b_items:
            if da + db > order:
                break
            m = tuple(i + j for i, j in zip(ma, mb))
            out[m] = out.get(m, zero) + ca * cb
    return R({m: c for m, c in out.items() if c})


@dataclass(frozen=True)
class VectorJet:
    """A vector field ``sum_k a_k(xi) d/dxi_k`` as jets of its components."""

    components: tuple[Jet, ...]

    @cached_property
    def precision(self) -> int:
        return min(c.precision for c in self.components)

    def value(self) -> tuple:
        return tuple(c.value() for c in self.components)

    def __add__(self, other: "VectorJet") -> "VectorJet":
        return VectorJet(tuple(a + b for a, b in zip(self.components, other.components)))

    def scale(self, c) -> "VectorJet":
        return VectorJet(tuple(a.scale(c) for a in self.components))


class JetSpace:
    """Polynomial ring in ``xi = q - p`` with the operations on jets.

    Parameters
    ----------
    states: the model's state symbols ``q``.
    point: the expansion point ``p`` (exact numbers or floats).
    coefficients: sample of the coefficients to expect, used to pick the
        coefficient domain (``QQ``, ``ZZ(l)``, ``QQ<sqrt(3)>``, ``EX``, ``RR``).
    """

    def __init__(self, states: Sequence[sp.Symbol], point: Sequence[sp.Expr], domain) -> None:
        self.states = tuple(states)
        self.point = tuple(point)
        self.xi = tuple(sp.Dummy(f"xi_{s.name}") for s in self.states)
        self.ring: PolyRing
        self.ring, *self.gens = ring(self.xi, domain)
        self.domain = domain
        self.field = CoefficientField(domain, faithful=domain != sp.EX)

    # -- construction ---------------------------------------------------------
    @classmethod
    @symbolic_stage("Taylor expansion", translate=False)  # its callers handle CoercionFailed
    def for_fields(
        cls,
        fields: Sequence[Sequence[sp.Expr]],
        states,
        point,
        order: int,
        numeric: bool = False,
        xi: Sequence[sp.Symbol] | None = None,
        coefficients: CoefficientField | None = None,
    ) -> tuple["JetSpace", list[VectorJet]]:
        """Expand the fields (lists of components) at ``point`` to ``order``.

        ``xi`` reuses the shift variables of another space, and ``coefficients`` its
        coefficient field (:mod:`._domains`), so that jets of both live in one ring.
        Floats in ``point`` are read as the decimals they were written as (``0.3 = 3/10``).
        """
        xi = tuple(xi) if xi is not None else tuple(sp.Dummy(f"xi_{s.name}") for s in states)
        fields = [[sp.sympify(c) for c in X] for X in fields]
        point = tuple(sp.sympify(p) for p in point) if numeric else exact_point(point)
        params = sorted(set().union(*(c.free_symbols for X in fields for c in X)) - set(states), key=lambda s: s.name)
        polys, cf = None, None
        candidates = []
        if coefficients is not None:
            candidates.append(coefficients)
            if coefficients.parent is not None:
                candidates.append(coefficients.parent)  # the same symbols, with the generators it dropped
        if numeric:
            candidates.append(CoefficientField(sp.RR))
        elif not reference_domain_only():
            fast = _fast_domain(fields, states, point, params)
            if fast is not None:
                candidates.append(CoefficientField(fast))
        for cand in candidates:
            R, *gens = ring(xi, cand.domain)
            try:
                polys = _expand_fields(fields, states, point, R, gens, order, cand.from_sympy, cand.real)
                cf = cand
                break
            except (CoercionFailed, ValueError):
                polys = None  # a value outside QQ(params, pi) (sqrt(3), sin(1), ...)
        if polys is not None and sp.pi in getattr(cf.domain, "symbols", ()):
            # pi enters only through the point (angles like pi/2); the jets' own
            # coefficients are usually free of it, and QQ is much cheaper than QQ(pi).
            domain = cf.domain
            coeffs = [domain.to_sympy(v) for X in polys for c in X for v in c.values()]
            smaller = construct_domain(coeffs or [sp.Integer(1)], field=True)[0]
            if smaller != domain:
                R, *gens = ring(xi, smaller)
                polys = [[R.from_dict({m: smaller.from_sympy(domain.to_sympy(v)) for m, v in c.items()}) for c in X]
                         for X in polys]
                cf = CoefficientField(smaller)
        if polys is None and not reference_domain_only():
            # sin(1/4), sqrt(3)/2, exp(1/2): the exact field of _domains, from the constants of a
            # first-order expansion (the higher orders bring no new constants) and the point itself
            # (pi/6 is the constant term of theta's jet, the argument of cos)
            R_ex, *gens_ex = ring(xi, sp.EX)
            low = _expand_fields(fields, states, point, R_ex, gens_ex, min(order, 1))
            constants = [v.ex for X in low for c in X for v in c.values()] + [p for p in point if p != 0]
            cand = coefficient_field(constants or [sp.Integer(1)], params)
            if cand is not None:
                R, *gens = ring(xi, cand.domain)
                try:
                    polys = _expand_fields(fields, states, point, R, gens, order, cand.from_sympy, cand.real)
                    cf = cand
                except (CoercionFailed, ValueError):
                    polys = None
        if polys is not None and cf.back and cf is not coefficients:
            # a generator only the arguments needed (pi of pi/6) is dropped: QQ<sqrt(3)>(d), not
            # QQ<sqrt(3)>(d, pi), and a faithful field decides zeros without evaluating them.  The
            # generators of ``coefficients`` stay, so that its jets convert into this space.
            used = cf.used_generators(v for X in polys for c in X for v in c.values())
            smaller = cf.restricted(used | set(coefficients.back if coefficients is not None else ()))
            if smaller is not cf:
                R, *gens = ring(xi, smaller.domain)
                polys = [[R.from_dict({m: smaller.from_sympy(cf.to_expr(v)) for m, v in c.items()}) for c in X]
                         for X in polys]
                cf = smaller
        if polys is None:
            # the reference (slow) path: SymPy expressions, every zero decided by value.  Jets of
            # ``coefficients`` converted into it keep that field's symbols: ``back`` reads them
            cf = CoefficientField(sp.EX, back=dict(coefficients.back) if coefficients is not None else {},
                                  faithful=False)
            R, *gens = ring(xi, sp.EX)
            polys = _expand_fields(fields, states, point, R, gens, order)
        space = cls.__new__(cls)
        space.states = tuple(states)
        space.point = point
        space.xi = xi
        space.ring, space.gens, space.domain, space.field = R, gens, cf.domain, cf
        jets = [VectorJet(tuple(Jet(c, order) for c in X)) for X in polys]
        return space, jets

    def convert(self, f: Jet) -> Jet:
        """The same jet as an element of this space's ring."""
        if f.poly.ring == self.ring:
            return f
        return Jet(self._from_expr(f.poly.as_expr()) if f.poly else self.ring.zero, f.precision)

    def _from_expr(self, expr: sp.Expr) -> PolyElement:
        return self.field.poly_from_expr(self.ring, expr)

    def exact(self, expr: sp.Expr) -> Jet:
        """A polynomial in ``xi`` known exactly."""
        expr = sp.expand(sp.sympify(expr))
        return Jet(self._from_expr(expr) if expr != 0 else self.ring.zero, EXACT)

    def linear(self, coefficients: Sequence) -> Jet:
        """The exact linear form ``sum c_k xi_k``."""
        p = self.ring.zero
        for c, g in zip(coefficients, self.gens):
            c = sp.sympify(c)
            if c != 0:
                p += g * self.from_sympy(c)
        return Jet(p, EXACT)

    # -- coefficients -------------------------------------------------------------
    def from_sympy(self, expr: sp.Expr):
        """A number or expression (parameters, generator symbols, ``cos(1/4)``) in the domain."""
        return self.field.from_sympy(expr)

    def real(self, expr: sp.Expr) -> sp.Expr:
        """``expr`` with the coefficient field's generator symbols as the numbers they stand for."""
        return self.field.real(expr)

    def readable(self, expr: sp.Expr) -> sp.Expr:
        """:meth:`real` in the functions of the model (``cos(1/4)``, not its half-angle form): what
        the stages return for the user to read (:meth:`CoefficientField.readable`)."""
        return self.field.readable(expr)

    def value_is_zero(self, c, parameter_values=None) -> bool:
        """Whether the coefficient ``c`` vanishes at the parameters' values (decided exactly)."""
        return self.field.value_is_zero(c, parameter_values or {})

    # -- calculus ---------------------------------------------------------------
    def derivative(self, f: Jet, k: int) -> Jet:
        return Jet(_diff(f.poly, k), f.precision - 1 if f.precision < EXACT else EXACT)

    def lie_derivative(self, X: VectorJet, f: Jet) -> Jet:
        """``X f = sum_k X_k df/dxi_k``."""
        check_budget()
        df_prec = f.precision - 1 if f.precision < EXACT else EXACT
        prec = min(X.precision, df_prec)
        out = self.ring.zero
        if not f.poly:
            return Jet(out, prec)
        present = set()  # the variables f depends on: most derivatives of sparse jets vanish
        for m in f.poly.keys():
            present.update(k for k, e in enumerate(m) if e)
        for k in sorted(present):
            a = X.components[k]
            if not a.poly:
                continue
            d = _diff(f.poly, k)
            if d:
                out += _mul(a.poly, d, prec)
        return Jet(out, prec)

    def bracket(self, X: VectorJet, Y: VectorJet) -> VectorJet:
        """``[X, Y] = DY X - DX Y`` (theory note, section 2)."""
        return VectorJet(
            tuple(self.lie_derivative(X, Yk) - self.lie_derivative(Y, Xk) for Xk, Yk in zip(X.components, Y.components))
        )

    def to_expr(self, coefficient) -> sp.Expr:
        return self.domain.to_sympy(coefficient)

    def poly_to_expr(self, p: PolyElement, variables: Iterable[sp.Symbol] | None = None) -> sp.Expr:
        expr = p.as_expr()
        if variables is not None:
            expr = expr.xreplace(dict(zip(self.xi, variables)))
        return expr


def _fast_domain(fields, states, point, params):
    """``QQ(parameters)`` (with ``pi`` where the point has it, e.g. a trailer at ``pi/2``);
    ``None`` when the point needs a richer domain."""
    gens = params + ([sp.pi] if any(p.has(sp.pi) for p in point) else [])
    domain = sp.QQ.frac_field(*gens) if gens else sp.QQ
    try:
        for p in point:
            domain.from_sympy(p)
    except CoercionFailed:
        return None
    return domain


def _expand_fields(fields, states, point, R: PolyRing, gens, order: int, conv=None, real=None) -> list[list[PolyElement]]:
    conv = conv or R.domain.from_sympy
    shift = {q: (p, g) for q, p, g in zip(states, point, gens)}
    cache: dict = {"__conv__": lambda c: R.ground_new(conv(sp.sympify(c)))}
    if real is not None:
        cache["__real__"] = real
    return [[taylor_polynomial(c, shift, R, order, cache) for c in X] for X in fields]


def _constant(a: PolyElement, cache: dict | None = None) -> sp.Expr:
    """The constant term of a polynomial as a SymPy number or expression (the real number,
    not the coefficient field's generator symbols: it is an argument of the next function)."""
    c = a.coeff(1)
    if not c:
        return sp.Integer(0)
    value = a.ring.domain.to_sympy(c)
    real = (cache or {}).get("__real__")
    return real(value) if real is not None else value


def _tan_like(c: sp.Expr, order: int, value: sp.Expr, sign: int) -> list[sp.Expr]:
    """Taylor coefficients of ``tan`` (``sign = 1``) or ``tanh`` (``sign = -1``) at ``c``.

    Their derivatives are polynomials in ``T = tan``: ``P_{k+1} = P_k'(T) (1 + sign T^2)``,
    so no symbolic differentiation of nested quotients is needed.
    """
    T = sp.Dummy("T")
    P = sp.Poly(T, T)
    out = []
    step = sp.Poly(1 + sign * T**2, T)
    for k in range(order + 1):
        out.append(sp.expand(P.as_expr().subs(T, value)) / factorial(k))
        P = P.diff(T) * step
    return out


def _call_text(f, c: sp.Expr) -> str:
    """``log(0)`` or ``0**(-1/2)``: a function applied to the point, as the user would write it."""
    if isinstance(f, sp.Lambda):
        return str(f.expr.xreplace({f.variables[0]: sp.UnevaluatedExpr(c)}))
    return f"{getattr(f, '__name__', f)}({c})"


def _value_text(value: object) -> str:
    """What a value at a singularity is, in words rather than SymPy's ``zoo``, ``oo``, ``nan``."""
    value = sp.sympify(value)
    if value.has(sp.zoo):
        return "infinite (complex infinity)"
    if value.has(sp.oo, -sp.oo):
        return "infinite"
    if value.has(sp.nan):
        return "undefined"
    return f"{value} with an infinite derivative"


def _derivatives_at(f, c: sp.Expr, order: int, cache: dict) -> list[sp.Expr]:
    """``f^(k)(c) / k!`` for ``k = 0..order``.

    Closed forms for the whitelisted functions (their derivatives cycle or are
    polynomials in the function itself); ``sympy.diff`` only for the rest.
    """
    key = (f, c)
    if key in cache and len(cache[key]) > order:
        return cache[key][: order + 1]
    from ..errors import DomainError

    def singular() -> DomainError:
        # name the function and the point (``log(0)``), never SymPy's value of it (``zoo``)
        return DomainError(
            f"{_call_text(f, c)} is {_value_text(f(c))}, so the model is not analytic at the expansion point; "
            "choose another setpoint.",
            field="setpoint",
        )

    ks = range(order + 1)
    if f is sp.sin or f is sp.cos:
        # the derivatives cycle through +-sin(c), +-cos(c); written so, they bring no new constants
        # (SymPy writes sin(pi/7 + pi/2) as sin(5*pi/14) and cos(pi/7 + 2*pi) as cos(15*pi/7))
        s, k_ = sp.sin(c), sp.cos(c)
        cycle = (s, k_, -s, -k_) if f is sp.sin else (k_, -s, -k_, s)
        out = [cycle[k % 4] / factorial(k) for k in ks]
    elif f is sp.exp:
        out = [sp.exp(c) / factorial(k) for k in ks]
    elif f is sp.sinh or f is sp.cosh:
        pair = (sp.sinh(c), sp.cosh(c)) if f is sp.sinh else (sp.cosh(c), sp.sinh(c))
        out = [pair[k % 2] / factorial(k) for k in ks]
    elif f is sp.tan:
        value = sp.tan(c)
        if value.has(sp.zoo, sp.oo, sp.nan):
            raise singular()
        out = _tan_like(c, order, value, 1)
    elif f is sp.tanh:
        out = _tan_like(c, order, sp.tanh(c), -1)
    elif f is sp.log:
        if c == 0:
            raise singular()
        out = [sp.log(c)] + [sp.Integer(-1) ** (k - 1) / (k * c**k) for k in ks if k > 0]
    else:
        t = sp.Dummy("t")
        g = f(t)
        out = []
        for k in ks:
            out.append(sp.simplify(g.subs(t, c)) / factorial(k))
            g = sp.diff(g, t)
    if any(sp.sympify(v).has(sp.zoo, sp.oo, -sp.oo, sp.nan) for v in out):
        raise singular()
    cache[key] = out
    return out


def _compose(coeffs: list[sp.Expr], delta: PolyElement, order: int, K) -> PolyElement:
    """``sum_k coeffs[k] delta^k`` truncated (Horner), ``delta`` without constant term."""
    R = delta.ring
    out = R.zero
    for c in reversed(coeffs):
        out = _mul(out, delta, order) + K(c)
    return out


def taylor_polynomial(expr: sp.Expr, shift: dict, R: PolyRing, order: int, cache: dict) -> PolyElement:
    """Truncated Taylor polynomial of ``expr`` by jet arithmetic on its expression tree.

    Elementary functions are composed through their derivatives at the constant
    term, which avoids ``sympy.series`` and its expression swell.
    """
    check_budget()  # one call per node of the expression tree
    K = cache.get("__conv__") or R
    if expr in shift:
        p, g = shift[expr]
        return K(p) + g
    if not expr.free_symbols & set(shift):
        return K(expr)
    if expr.is_Add:
        out = R.zero
        for a in expr.args:
            out += taylor_polynomial(a, shift, R, order, cache)
        return out
    if expr.is_Mul:
        out = R.one
        for a in expr.args:
            out = _mul(out, taylor_polynomial(a, shift, R, order, cache), order)
        return out
    if expr.is_Pow:
        base, e = expr.args
        if e.free_symbols & set(shift):
            at = {q: p for q, (p, _) in shift.items()}
            b0 = base.xreplace(at)
            if b0.is_extended_positive is False:
                from ..errors import DomainError

                # exp(e log(base)) below would report log(0); say it in the user's terms
                raise DomainError(
                    f"{expr} is not analytic at the expansion point: a power with a variable exponent needs a "
                    f"positive base, and {base} is {b0} there; choose another setpoint.",
                    field="setpoint",
                )
            return taylor_polynomial(sp.exp(e * sp.log(base)), shift, R, order, cache)
        b = taylor_polynomial(base, shift, R, order, cache)
        if e.is_Integer and e >= 0:
            out = R.one
            for _ in range(int(e)):
                out = _mul(out, b, order)
            return out
        c = _constant(b, cache)
        if c == 0:
            from ..errors import DomainError

            raise DomainError(f"{expr} is not analytic at the expansion point (base vanishes there).")
        t = sp.Dummy("t")
        coeffs = _derivatives_at(sp.Lambda(t, t**e), c, order, cache)
        return _compose(coeffs, b - K(c), order, K)
    if isinstance(expr, sp.Abs):
        a = taylor_polynomial(expr.args[0], shift, R, order, cache)
        c = _constant(a, cache)
        if c == 0:
            from ..errors import DomainError

            raise DomainError(f"{expr} is not analytic where its argument vanishes; choose another setpoint.")
        return a * K(sp.sign(c))
    if isinstance(expr, sp.atan2):
        yv, xv = expr.args
        at = {q: p for q, (p, _) in shift.items()}
        y0, x0 = yv.xreplace(at), xv.xreplace(at)
        if x0 != 0:  # atan(y/x) plus the branch constant
            branch = sp.atan2(y0, x0) - sp.atan(y0 / x0)
            return taylor_polynomial(sp.atan(yv / xv), shift, R, order, cache) + K(branch)
        if y0 != 0:
            return K(sp.pi / 2 * sp.sign(y0)) - taylor_polynomial(sp.atan(xv / yv), shift, R, order, cache)
        from ..errors import DomainError

        raise DomainError(f"{expr} is not defined where both arguments vanish; choose another setpoint.")
    if isinstance(expr, sp.Function) and len(expr.args) == 1:
        a = taylor_polynomial(expr.args[0], shift, R, order, cache)
        c = _constant(a, cache)
        coeffs = _derivatives_at(expr.func, c, order, cache)
        return _compose(coeffs, a - K(c), order, K)
    raise TypeError(f"cannot expand {expr} in a Taylor series")
