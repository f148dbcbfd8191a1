"""Exact weights: the search runs on :class:`fractions.Fraction`, the results are SymPy rationals.

``Fraction`` arithmetic is what keeps the min-plus propagation of the weights (theory §9)
cheap; the parameters ``(r, s, tau)`` of Definition 2.1 leave :mod:`designer.drift` as
``sympy.Rational`` like everywhere else in the pipeline.
"""

from __future__ import annotations

from fractions import Fraction
from functools import reduce
from math import gcd

import sympy as sp

from ..errors import SettingsError


def _fraction(value: object, what: str) -> Fraction:
    v = sp.nsimplify(value, rational=True) if not isinstance(value, (int, Fraction)) else value
    if isinstance(v, sp.Rational):
        return Fraction(int(v.p), int(v.q))
    if isinstance(v, (int, Fraction)):
        return Fraction(v)
    raise SettingsError(f"{what} must be a rational number, got {value!r}.")


def _rational(v: Fraction) -> sp.Rational:
    return sp.Rational(v.numerator, v.denominator)


def _lcm(*values: int) -> int:
    return reduce(lambda a, b: a * b // gcd(a, b), values, 1)
