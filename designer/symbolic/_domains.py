"""Exact coefficient fields for the jets at any setpoint (theory note, Section 2).

The Taylor coefficients of the fields at ``p`` are numbers such as ``cos(1/4)``, ``sqrt(3)/2``
or ``exp(1/2)``, and rational functions of the symbolic parameters.  SymPy's generic ``EX``
domain calls ``cancel`` on every operation and does not know that ``sin(c)^2 + cos(c)^2 = 1``,
so it is slow and its zero test is wrong at such points.  This module builds a field in which
the arithmetic is polynomial and the zero test is exact:

- ``sin(c)``, ``cos(c)``, ``tan(c)`` of one argument ``c`` become rational functions of one
  symbol ``t = tan(c/2)`` (``sin c = 2t/(1+t^2)``, ...), which removes the Pythagorean relation;
- ``exp(c)``, ``sinh(c)``, ``cosh(c)``, ``tanh(c)`` become rational functions of ``u = exp(c)``;
- algebraic numbers (``sqrt(3)``) go into an algebraic field ``QQ<sqrt(3)>``;
- any other constant (``log(2)``, ``pi``, ``atan(1/3)``) becomes a symbol of its own.

A generator that no coefficient uses is dropped again (:meth:`CoefficientField.restricted`): ``pi``
of a setpoint at ``pi/6`` enters the arithmetic only through the arguments of ``sin`` and ``cos``,
whose values ``1/2`` and ``sqrt(3)/2`` live in ``QQ<sqrt(3)>``, with or without parameters.

What the user reads is written back in the model's own terms (:meth:`CoefficientField.readable`):
a rational function of ``t = tan(c/2)`` is the unique ``e(cos c) + sin(c) f(cos c)`` with ``e, f``
rational (``{1, sin c}`` is a basis of ``QQ(t)`` over ``QQ(cos c)``), so ``cos(1/4)`` reads
``cos(1/4)``, not ``(1 - tan(1/8)**2)/(1 + tan(1/8)**2)``.

An element that is zero in this field is zero at the true values (the map to the real numbers
is a ring homomorphism).  The converse holds when the field is *faithful*: at most one
generator besides the parameters, which is then transcendental (Lindemann-Weierstrass: ``tan``
and ``exp`` of a nonzero algebraic number are transcendental), so ``QQ<a>(t)`` embeds in the
reals.  Otherwise (two angles, an angle with ``pi`` in it) a nonzero element is evaluated with
error control; only if the evaluation cannot tell it from zero is it simplified, and if that
cannot decide either, the stage says so (:class:`~designer.errors.DomainError`), never guesses.
"""

from __future__ import annotations

import contextlib
from contextvars import ContextVar
from dataclasses import dataclass, field
from typing import Iterator, Mapping, Sequence

import sympy as sp
from sympy.core.evalf import PrecisionExhausted
from sympy.polys.polyerrors import CoercionFailed
from sympy.polys.rings import ring

from ..errors import DomainError

__all__ = ["CoefficientField", "coefficient_field", "exact_point", "numeric_is_zero", "reference_domain",
           "reference_domain_only"]

_TRIG = (sp.sin, sp.cos, sp.tan, sp.cot, sp.sec, sp.csc)
_HYPERBOLIC = (sp.exp, sp.sinh, sp.cosh, sp.tanh)
_DIGITS = 30


_REFERENCE: ContextVar[bool] = ContextVar("designer_reference_domain", default=False)


@contextlib.contextmanager
def reference_domain() -> Iterator[None]:
    """Run the stages in SymPy's ``EX`` domain with every zero decided by value: the slow
    reference path that the tests compare the fast fields with."""
    token = _REFERENCE.set(True)
    try:
        yield
    finally:
        _REFERENCE.reset(token)


def reference_domain_only() -> bool:
    """Whether :func:`reference_domain` is in force."""
    return _REFERENCE.get()


def exact_point(point: Sequence[object]) -> tuple[sp.Expr, ...]:
    """The setpoint with floats as the exact decimals they were written as (``0.3 -> 3/10``).

    A float ``0.3`` is not ``3/10`` in binary; the user meant the decimal, and only an exact
    number gives exact coefficients.
    """
    out = []
    for p in point:
        p = sp.sympify(p)
        if p.has(sp.Float):
            p = p.xreplace({f: sp.nsimplify(f, rational=True) for f in p.atoms(sp.Float)})
        out.append(p)
    return tuple(out)


@dataclass(frozen=True)
class CoefficientField:
    """A coefficient domain of the jets with its translation to and from SymPy numbers.

    Attributes
    ----------
    domain: the SymPy domain (``QQ``, ``QQ<sqrt(3)>(l, t)``, ``EX``, ``RR``).
    forward: constant atoms -> expressions in the generator symbols (``cos(1/4) -> (1-t^2)/(1+t^2)``).
    back: generator symbol -> the real number it stands for (``t -> tan(1/8)``).
    parameters: the symbolic parameters among the domain's generators.
    faithful: whether a nonzero element (at rational parameter values) is a nonzero number.
    transcendental: generator symbol -> whether it is transcendental on its own (``tan(1/8)``,
        ``pi``: yes; ``tan(pi/14)``: no), from which :meth:`restricted` decides ``faithful`` again.
    parent: the field this one was restricted from (:meth:`restricted`), with the same symbols: a
        later expansion that needs a dropped generator again (the point's ``pi/6``) uses it.
    """

    domain: object
    forward: Mapping[sp.Expr, sp.Expr] = field(default_factory=dict)
    back: Mapping[sp.Symbol, sp.Expr] = field(default_factory=dict)
    parameters: tuple[sp.Symbol, ...] = ()
    faithful: bool = True
    transcendental: Mapping[sp.Symbol, bool] = field(default_factory=dict)
    parent: "CoefficientField | None" = field(default=None, compare=False, repr=False)
    _numbers: dict = field(default_factory=dict, compare=False, repr=False)  # algebraic number -> element
    _cache: dict = field(default_factory=dict, compare=False, repr=False)  # the converter of readable()

    def from_sympy(self, expr: sp.Expr):
        expr = sp.sympify(expr)
        if self.forward:
            expr = expr.xreplace(self.forward)
        ground = self.domain.domain if self.domain.is_FractionField else self.domain
        if not getattr(ground, "is_AlgebraicField", False):
            return self.domain.from_sympy(expr)
        # SymPy converts an algebraic number by a minimal polynomial and a field isomorphism
        # (tens of milliseconds each time): rebuild the expression here and convert each
        # irrational number once
        return self._rebuild(expr, ground)

    def poly_from_expr(self, R, expr: sp.Expr):
        """``expr``, a polynomial in ``R``'s symbols with coefficients in this field, as an element of
        ``R`` (``R.from_expr``, with the algebraic numbers converted once each as in :meth:`from_sympy`)."""
        expr = sp.sympify(expr)
        if self.forward:
            expr = expr.xreplace(self.forward)
        ground = self.domain.domain if self.domain.is_FractionField else self.domain
        if not getattr(ground, "is_AlgebraicField", False):
            return R.from_expr(expr) if expr != 0 else R.zero
        gens = dict(zip(R.symbols, R.gens))
        variables = set(gens)

        def rebuild(e):
            if e in gens:
                return gens[e]
            if not (e.free_symbols & variables):
                return R.ground_new(self._rebuild(e, ground))
            if e.is_Add:
                out = R.zero
                for a in e.args:
                    out += rebuild(a)
                return out
            if e.is_Mul:
                out = R.one
                for a in e.args:
                    out *= rebuild(a)
                return out
            if e.is_Pow and e.exp.is_Integer and e.exp >= 0:
                return rebuild(e.base) ** int(e.exp)
            raise ValueError(f"expected a polynomial in {R.symbols}, got {e}")

        return rebuild(expr)

    def _rebuild(self, e: sp.Expr, ground):
        if e.is_Rational or e.is_Symbol:
            return self.domain.from_sympy(e)
        if e.is_Add:
            out = self.domain.zero
            for a in e.args:
                out += self._rebuild(a, ground)
            return out
        if e.is_Mul:
            out = self.domain.one
            for a in e.args:
                out *= self._rebuild(a, ground)
            return out
        if e.is_Pow and e.exp.is_Integer and not e.is_number:
            base = self._rebuild(e.base, ground)
            return base ** int(e.exp) if e.exp >= 0 else self.domain.one / base ** int(-e.exp)
        if e.is_number:
            c = self._numbers.get(e)
            if c is None:
                c = ground.from_sympy(e)
                self._numbers[e] = c
            return self.domain.convert_from(c, ground) if self.domain != ground else c
        return self.domain.from_sympy(e)

    def to_expr(self, c) -> sp.Expr:
        """``c`` as an expression in the parameters and the generator symbols."""
        return self.domain.to_sympy(c)

    def real(self, expr: sp.Expr) -> sp.Expr:
        """An expression with the generator symbols replaced by the numbers they stand for."""
        return sp.sympify(expr).xreplace(dict(self.back)) if self.back else sp.sympify(expr)

    def readable(self, expr: sp.Expr) -> sp.Expr:
        """:meth:`real`, with the half-angle forms of each angle ``c`` written in ``sin(c)`` and
        ``cos(c)``: the same number, in the functions the model was written with.

        ``expr`` is a polynomial (in states, privileged coordinates, inputs) whose coefficients
        are in the field; each coefficient becomes ``e(cos c) + sin(c) f(cos c)`` (canonical, see
        the module docstring), angle after angle.
        """
        expr = sp.sympify(expr)
        angles = [(t, 2 * v.args[0]) for t, v in self.back.items() if isinstance(v, sp.tan) and t in expr.free_symbols]
        if not angles:
            return self.real(expr)
        constants = set(self.back) | set(self.parameters)
        variables = sorted(expr.free_symbols - constants, key=sp.default_sort_key)
        try:  # in the field's own polynomial arithmetic (fast)
            if variables:
                R = ring(variables, self.domain)[0]
                terms = self.poly_from_expr(R, expr).terms()
            else:
                terms = [((), self.from_sympy(expr))]
        except (CoercionFailed, ValueError, TypeError):  # a number outside the field (the point's pi/6)
            terms = None
        if terms is not None:
            convert = self._cache.get("sin_cos")
            if convert is None:
                convert = self._cache["sin_cos"] = _SinCos(self)
            return sp.Add(*[convert(c) * sp.Mul(*[v**e for v, e in zip(variables, m)]) for m, c in terms])
        grouped: dict[sp.Expr, sp.Expr] = {}
        for term in sp.Add.make_args(sp.expand(expr)):
            coefficient, monomial = term.as_independent(*variables, as_Add=False) if variables else (term, sp.S.One)
            grouped[monomial] = grouped.get(monomial, sp.S.Zero) + coefficient
        out = sp.S.Zero
        for monomial, coefficient in grouped.items():
            out += _in_sin_cos(coefficient, sorted(angles, key=lambda a: sp.default_sort_key(a[1]))) * monomial
        return self.real(out)

    def restricted(self, used: set[sp.Symbol]) -> "CoefficientField":
        """The field without the generators outside ``used`` (parameters are kept), or ``self``.

        The caller has checked that no coefficient needs a dropped generator; a later value that
        does fails to convert (``CoercionFailed``), and the caller builds a field again.
        """
        keep = {g: v for g, v in self.back.items() if g in used}
        if len(keep) == len(self.back) or not self.domain.is_FractionField:
            return self
        if self.parent is not None:
            return self.parent.restricted(used)
        transcendental = {g: self.transcendental.get(g, False) for g in keep}
        forward = {a: e for a, e in self.forward.items() if e.free_symbols <= set(keep)}
        gens = [*self.parameters, *keep]
        ground = self.domain.domain
        domain = ground.frac_field(*gens) if gens else ground
        faithful = len(keep) <= 1 and all(transcendental.values())
        return CoefficientField(domain, forward, keep, self.parameters, faithful, transcendental, self)

    def used_generators(self, coefficients) -> set[sp.Symbol]:
        """The generators of the domain that some element of ``coefficients`` depends on."""
        if not self.domain.is_FractionField:
            return set()
        symbols = self.domain.symbols
        used: set[int] = set()
        for c in coefficients:
            for part in (c.numer, c.denom):
                for monomial in part.keys():
                    used.update(k for k, e in enumerate(monomial) if e)
            if len(used) == len(symbols):
                break
        return {symbols[k] for k in used}

    def value_is_zero(self, c, parameter_values: Mapping[sp.Symbol, sp.Expr]) -> bool:
        """Whether the element ``c`` is zero at the parameters' values and the true constants."""
        if not c:
            return True
        if self.domain == sp.RR:
            return abs(float(c)) < 1e-12
        expr = self.to_expr(c)
        values = {s: v for s, v in parameter_values.items() if s in expr.free_symbols}
        if self.faithful and all(sp.sympify(v).is_Rational for v in values.values()):
            if not values:
                return False  # nonzero in a faithful field
            ground = self.domain.domain if self.domain.is_FractionField else self.domain
            numeric = ground.frac_field(*self.back) if self.back else ground
            try:
                return not numeric.from_sympy(sp.cancel(expr.xreplace(values)))
            except (CoercionFailed, ValueError):  # pragma: no cover - the field's own generators
                pass
        return numeric_is_zero(self.real(expr).xreplace(dict(parameter_values)))


def numeric_is_zero(expr: sp.Expr) -> bool:
    """Whether a constant expression is zero: nonzero if 30 digits of it can be certified
    (``evalf`` with error control), zero if ``simplify`` shows it; otherwise undecided (an error)."""
    e = sp.sympify(expr)
    if e == 0:
        return True
    if e.is_Rational:
        return False
    try:
        value = e.evalf(_DIGITS, strict=True)
        if value.is_number and value != 0:
            return False
    except PrecisionExhausted:
        pass
    except (TypeError, ValueError):  # pragma: no cover - a value evalf cannot handle
        pass
    if sp.simplify(e) == 0 or sp.nsimplify(sp.expand_trig(sp.simplify(e))) == 0:
        return True
    raise DomainError(
        f"cannot decide whether the value {_short(str(e))} at the setpoint is zero (it agrees with 0 to "
        f"{_DIGITS} digits, and simplify cannot show it); choose a setpoint with simpler values (e.g. 0, or "
        "rational multiples of pi).",
        field="setpoint",
    )


class _SinCos:
    """Elements of a field with half-angle generators ``t_j = tan(c_j/2)`` as expressions in
    ``sin(c_j)``, ``cos(c_j)``, by polynomial arithmetic (SymPy's sparse rings).

    With ``t_j = s_j / (1 + k_j)`` an element ``N/D`` is ``N'/D'``, both homogenized by powers of
    ``1 + k_j``; ``s_j^2 = 1 - k_j^2`` reduces them to degree 1 in each ``s_j``, and multiplying by
    the conjugates ``C - s_j E`` of ``D' = C + s_j E``, one angle after another, clears the ``s_j``
    from the denominator.  What remains is ``sum_S (prod_{j in S} s_j) P_S / D'`` with ``P_S, D'``
    free of the ``s_j``: the canonical form in the basis ``prod_{j in S} sin(c_j)`` over
    ``QQ(parameters, cos(c_1), ...)``.
    """

    def __init__(self, cf: CoefficientField) -> None:
        domain = cf.domain
        self.cf = cf
        self.source = domain.field.ring
        symbols = list(domain.symbols)
        self.angles = [i for i, g in enumerate(symbols) if isinstance(cf.back.get(g), sp.tan)]
        self.others = [i for i in range(len(symbols)) if i not in self.angles]
        sk = []
        for i in self.angles:
            sk += [sp.Dummy("s"), sp.Dummy("k")]
        self.R = ring([symbols[i] for i in self.others] + sk, domain.domain)[0]
        self.F = self.R.to_field()
        no = len(self.others)
        gens = self.R.gens
        self.s = [gens[no + 2 * a] for a in range(len(self.angles))]
        self.k = [gens[no + 2 * a + 1] for a in range(len(self.angles))]
        self.shape = len(gens)
        self.names = {}
        for a, i in enumerate(self.angles):
            c = 2 * cf.back[symbols[i]].args[0]
            self.names[sk[2 * a]] = sp.sin(c)
            self.names[sk[2 * a + 1]] = sp.cos(c)

    def _homogenized(self, p, degrees):
        """``p(t_j = s_j / (1 + k_j)) * prod (1 + k_j)^degrees_j`` in ``R``, reduced."""
        R = self.R
        out = R.zero
        for m, c in p.items():
            mono = [0] * self.shape
            for slot, i in enumerate(self.others):
                mono[slot] = m[i]
            term = R({tuple(mono): c})
            for a, i in enumerate(self.angles):
                e = m[i]
                term = term * self.s[a] ** e * (1 + self.k[a]) ** (degrees[a] - e)
            out += term
        return self._reduce(out)

    def _reduce(self, p):
        """``s_j^2 -> 1 - k_j^2``: every ``s_j`` to the power 0 or 1."""
        R, no = self.R, len(self.others)
        if all(m[no + 2 * a] < 2 for m in p.keys() for a in range(len(self.angles))):
            return p
        out = R.zero
        for m, c in p.items():
            mono = list(m)
            factor = R.one
            for a in range(len(self.angles)):
                e = mono[no + 2 * a]
                mono[no + 2 * a] = e % 2
                if e >= 2:
                    factor *= (1 - self.k[a] ** 2) ** (e // 2)
            out += R({tuple(mono): c}) * factor
        return out

    def __call__(self, c) -> sp.Expr:
        numer, denom = c.numer, c.denom
        degrees = [max(numer.degree(i), denom.degree(i), 0) for i in self.angles]
        N, D = self._homogenized(numer, degrees), self._homogenized(denom, degrees)
        no = len(self.others)
        for a in range(len(self.angles)):
            C = self.R({m: v for m, v in D.items() if m[no + 2 * a] == 0})
            E = D - C
            if not E:
                continue
            conjugate = C - E
            N, D = self._reduce(N * conjugate), self._reduce(D * conjugate)
        parts: dict = {}
        for m, v in N.items():
            pattern = tuple(m[no + 2 * a] for a in range(len(self.angles)))
            mono = list(m)
            for a in range(len(self.angles)):
                mono[no + 2 * a] = 0
            parts.setdefault(pattern, {})[tuple(mono)] = v
        out = sp.S.Zero
        for pattern, terms in parts.items():
            value = (self.F(self.R(terms)) / self.F(D)).as_expr()
            sines = sp.Mul(*[self.names[self.R.symbols[no + 2 * a]] for a, e in enumerate(pattern) if e])
            out += sines * value.xreplace(self.names)
        return self.cf.real(out)


def _in_sin_cos(coefficient: sp.Expr, angles: Sequence[tuple[sp.Symbol, sp.Expr]]) -> sp.Expr:
    """A rational function of the half-angle symbols ``t = tan(c/2)`` (``angles``: ``(t, c)``) as
    ``e(cos c) + sin(c) f(cos c)``, the first angle outermost, with ``e, f`` in the next ones."""
    if not angles:
        return sp.cancel(coefficient)
    (t, c), rest = angles[0], angles[1:]
    coefficient = sp.cancel(sp.together(coefficient))
    if t not in coefficient.free_symbols:
        return _in_sin_cos(coefficient, rest)
    s, k = sp.Dummy("s"), sp.Dummy("k")
    numer, denom = sp.fraction(coefficient)
    P, Q = sp.Poly(numer, t), sp.Poly(denom, t)
    top = max(P.degree(), Q.degree())

    def homogenized(poly: sp.Poly) -> tuple[sp.Expr, sp.Expr]:
        # P(t) (1 + cos c)^top with t = sin c / (1 + cos c), reduced by sin^2 = 1 - cos^2 to A + s B
        e = sum(a * s**i * (1 + k) ** (top - i) for (i,), a in poly.terms())
        e = sp.Poly(sp.expand(e), s)
        A = B = sp.S.Zero
        for (i,), a in e.terms():
            part = a * (1 - k**2) ** (i // 2)
            if i % 2:
                B += part
            else:
                A += part
        return sp.expand(A), sp.expand(B)

    A, B = homogenized(P)
    C, D = homogenized(Q)
    # (A + sB)/(C + sD) = (A + sB)(C - sD) / (C^2 - (1 - k^2) D^2): the norm is nonzero since t -> s/(1+k)
    # embeds QQ(t) into QQ(k)(s)
    norm = sp.expand(C**2 - (1 - k**2) * D**2)
    even = sp.cancel(sp.expand(A * C - (1 - k**2) * B * D) / norm)
    odd = sp.cancel(sp.expand(B * C - A * D) / norm)
    parts = [_in_sin_cos(part, rest) for part in (even, odd)]
    return (parts[0] + sp.sin(c) * parts[1]).xreplace({k: sp.cos(c)})


def _short(text: str, limit: int = 100) -> str:
    return text if len(text) <= limit else text[: limit - 3] + "..."


def coefficient_field(constants: Sequence[sp.Expr], parameters: Sequence[sp.Symbol]) -> CoefficientField | None:
    """A field for coefficients built from ``constants`` (SymPy numbers, possibly with the
    ``parameters``), or ``None`` if some constant has no place in one (then ``EX`` is used)."""
    params = set(parameters)
    atoms: set[sp.Expr] = set()
    algebraic: set[sp.Expr] = set()
    for c in constants:
        c = sp.sympify(c)
        for f in c.atoms(sp.Function):
            if not (f.free_symbols & params) or f.func in _TRIG + _HYPERBOLIC:
                atoms.add(f)
        for p in c.atoms(sp.Pow):
            if p.base.is_Rational and p.exp.is_Rational and not p.exp.is_Integer:
                algebraic.add(p)
        atoms |= {s for s in c.atoms(sp.NumberSymbol)}
    forward: dict[sp.Expr, sp.Expr] = {}
    back: dict[sp.Symbol, sp.Expr] = {}
    angle: dict[sp.Expr, sp.Symbol] = {}
    growth: dict[sp.Expr, sp.Symbol] = {}
    transcendental: dict[sp.Symbol, bool] = {}
    for a in sorted(atoms, key=sp.default_sort_key):
        if a.free_symbols:
            return None  # a function of a symbolic parameter (cos(l)): EX
        if a.func in _TRIG:
            c = a.args[0]
            if c not in angle:
                angle[c] = sp.Dummy("t")
                back[angle[c]] = sp.tan(c / 2)
                transcendental[angle[c]] = not c.has(sp.pi)  # tan(pi/14) is algebraic
            t = angle[c]
            s, k = 2 * t / (1 + t**2), (1 - t**2) / (1 + t**2)
            forward[a] = {sp.sin: s, sp.cos: k, sp.tan: s / k, sp.cot: k / s, sp.sec: 1 / k, sp.csc: 1 / s}[a.func]
        elif a.func in _HYPERBOLIC:
            c = a.args[0]
            key = -c if c.could_extract_minus_sign() else c
            if key not in growth:
                growth[key] = sp.Dummy("u")
                back[growth[key]] = sp.exp(key)
                transcendental[growth[key]] = True  # exp of a nonzero real constant (Lindemann, Gelfond)
            u = growth[key] if key == c else 1 / growth[key]
            forward[a] = {sp.exp: u, sp.sinh: (u - 1 / u) / 2, sp.cosh: (u + 1 / u) / 2,
                          sp.tanh: (u**2 - 1) / (u**2 + 1)}[a.func]
        else:
            g = sp.Dummy("g")
            back[g] = a
            forward[a] = g
            transcendental[g] = a.is_transcendental is True or a in (sp.pi, sp.E)
    faithful = len(back) <= 1 and all(transcendental.values())
    try:
        ground = sp.QQ.algebraic_field(*sorted(algebraic, key=sp.default_sort_key)) if algebraic else sp.QQ
        gens = [*sorted(params, key=lambda s: s.name), *back]
        domain = ground.frac_field(*gens) if gens else ground
        cf = CoefficientField(domain, forward, back, tuple(sorted(params, key=lambda s: s.name)), faithful,
                              transcendental)
        for c in constants:
            cf.from_sympy(c)
    except (CoercionFailed, ValueError, NotImplementedError, TypeError):
        return None
    return cf
