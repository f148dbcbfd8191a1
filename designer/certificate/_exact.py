"""Exact numbers for the certificate: user input, floats and irrational radii made exact.

The ball arithmetic starts from exact rationals, so nothing is rounded before the outward
rounding of ``_interval``.
"""

from __future__ import annotations

from fractions import Fraction

import sympy as sp

from ..errors import SettingsError


def _positive(value: object, what: str, *, rational: bool) -> sp.Expr:
    """An exact positive number from a number, a SymPy number or a string like ``"pi/3"``."""
    from ..errors import ParseError
    from ..model._parsing import parse_number

    example = "a rational such as 2 or 3/2" if rational else "e.g. 1 or pi/4"
    try:
        if isinstance(value, str):
            q = parse_number(value, where=what)
        elif isinstance(value, float):
            q = sp.Rational(str(value))
        elif isinstance(value, Fraction):
            q = sp.Rational(value.numerator, value.denominator)
        else:
            q = _exact(sp.sympify(value, strict=True))
    except (ParseError, sp.SympifyError, TypeError, ValueError) as exc:
        raise SettingsError(f"{what} must be a positive number ({example}), got {value!r}.") from exc
    if not (q.is_number and q.is_real and q.is_finite and q > 0):
        raise SettingsError(f"{what} must be a positive number ({example}), got {value!r}.")
    if rational and not q.is_Rational:
        raise SettingsError(f"{what} must be a positive rational number (e.g. 2 or 3/2), got {value!r}.")
    return q


def _fraction_above(x: sp.Expr) -> Fraction:
    """A dyadic rational ``>= x`` within ``2^-40`` (``x`` itself if rational)."""
    if x.is_Rational:
        return Fraction(int(x.p), int(x.q))
    n = int(sp.ceiling(x * 2**40))
    f = Fraction(n, 2**40)
    if not sp.Rational(n, 2**40) >= x:  # pragma: no cover - ceiling is exact
        f += Fraction(1, 2**40)
    return f


def _exact(expr: sp.Expr) -> sp.Expr:
    """Floats to exact rationals (by their decimal representation)."""
    expr = sp.sympify(expr)
    floats = expr.atoms(sp.Float)
    return expr.xreplace({x: sp.Rational(str(x)) for x in floats}) if floats else expr
