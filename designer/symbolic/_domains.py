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
    """

    domain: object
    forward: Mapping[sp.Expr, sp.Expr] = field(default_factory=dict)
    back: Mapping[sp.Symbol, sp.Expr] = field(default_factory=dict)
    parameters: tuple[sp.Symbol, ...] = ()
    faithful: bool = True

    def from_sympy(self, expr: sp.Expr):
        expr = sp.sympify(expr)
        if self.forward:
            expr = expr.xreplace(self.forward)
        return self.domain.from_sympy(expr)

    def to_expr(self, c) -> sp.Expr:
        """``c`` as an expression in the parameters and the generator symbols."""
        return self.domain.to_sympy(c)

    def real(self, expr: sp.Expr) -> sp.Expr:
        """An expression with the generator symbols replaced by the numbers they stand for."""
        return sp.sympify(expr).xreplace(dict(self.back)) if self.back else sp.sympify(expr)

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
    faithful = True
    for a in sorted(atoms, key=sp.default_sort_key):
        if a.free_symbols:
            return None  # a function of a symbolic parameter (cos(l)): EX
        if a.func in _TRIG:
            c = a.args[0]
            if c not in angle:
                angle[c] = sp.Dummy("t")
                back[angle[c]] = sp.tan(c / 2)
                faithful &= not c.has(sp.pi)  # tan(pi/14) is algebraic
            t = angle[c]
            s, k = 2 * t / (1 + t**2), (1 - t**2) / (1 + t**2)
            forward[a] = {sp.sin: s, sp.cos: k, sp.tan: s / k, sp.cot: k / s, sp.sec: 1 / k, sp.csc: 1 / s}[a.func]
        elif a.func in _HYPERBOLIC:
            c = a.args[0]
            key = -c if c.could_extract_minus_sign() else c
            if key not in growth:
                growth[key] = sp.Dummy("u")
                back[growth[key]] = sp.exp(key)
            u = growth[key] if key == c else 1 / growth[key]
            forward[a] = {sp.exp: u, sp.sinh: (u - 1 / u) / 2, sp.cosh: (u + 1 / u) / 2,
                          sp.tanh: (u**2 - 1) / (u**2 + 1)}[a.func]
        else:
            g = sp.Dummy("g")
            back[g] = a
            forward[a] = g
            faithful &= a.is_transcendental is True or a in (sp.pi, sp.E)
    faithful &= len(back) <= 1
    try:
        ground = sp.QQ.algebraic_field(*sorted(algebraic, key=sp.default_sort_key)) if algebraic else sp.QQ
        gens = [*sorted(params, key=lambda s: s.name), *back]
        domain = ground.frac_field(*gens) if gens else ground
        cf = CoefficientField(domain, forward, back, tuple(sorted(params, key=lambda s: s.name)), faithful)
        for c in constants:
            cf.from_sympy(c)
    except (CoercionFailed, ValueError, NotImplementedError, TypeError):
        return None
    return cf
