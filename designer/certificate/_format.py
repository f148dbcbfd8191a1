"""How certified constants are printed: ``SIGNIFICANT_DIGITS`` digits, rounded the safe way.

A certified bound is rounded *up* (:func:`_round_up`) so that the printed ``M`` of (4) is still
an upper bound; a value known to be attained is rounded *down* (:func:`format_lower`) so that
it is still attained.
"""

from __future__ import annotations

import math
from fractions import Fraction


SIGNIFICANT_DIGITS = 4
"""Certified constants are rounded *up* to this many significant digits."""


def format_constant(x: float | None) -> str:
    """A certified constant as printed in reports: ``SIGNIFICANT_DIGITS`` digits."""
    if x is None:
        return "0"
    return f"{x:.{SIGNIFICANT_DIGITS}g}"


def format_lower(x: float | None) -> str:
    """A value known to be attained, rounded *down* to ``SIGNIFICANT_DIGITS`` digits."""
    if x is None or x <= 0:
        return "0"
    e = math.floor(math.log10(x)) - (SIGNIFICANT_DIGITS - 1)
    q = Fraction(x) / Fraction(10) ** e
    digits = q.numerator // q.denominator
    return f"{float(Fraction(digits) * Fraction(10) ** e):.{SIGNIFICANT_DIGITS}g}"


def _round_up(x: Fraction) -> float:
    """``x`` rounded up to ``SIGNIFICANT_DIGITS`` significant digits, as a float >= that."""
    if x <= 0:
        return 0.0
    e = math.floor(math.log10(x)) - (SIGNIFICANT_DIGITS - 1)
    scale = Fraction(10) ** e
    q = x / scale
    digits = q.numerator // q.denominator + (1 if q.numerator % q.denominator else 0)
    value = Fraction(digits) * scale
    # the float nearest to the decimal, unless that falls below the bound itself
    f = float(value)
    while Fraction(f) < x:
        f = math.nextafter(f, math.inf)
    return f
