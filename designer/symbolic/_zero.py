"""Small symbolic helpers shared by the pipeline stages."""

from __future__ import annotations

import random

import sympy as sp

from ._budget import check_budget

__all__ = ["is_zero"]

_PROBES = 3
_DIGITS = 30


def is_zero(expr: object) -> bool:
    """Whether ``expr`` is identically zero, without ``simplify`` on the common path.

    ``expand`` settles polynomial identities.  Otherwise the expression is evaluated
    at a few random rational points with ``evalf`` (error-controlled, 30 digits): a
    value clearly away from zero *proves* ``expr != 0``.  Only when every probe is
    numerically zero is the (slow) ``simplify`` asked for the proof of ``expr == 0``.
    """
    check_budget()  # called in the stages' loops, and expand / simplify below can be long
    e = sp.expand(sp.sympify(expr))
    if e == 0:
        return True
    free = sorted(e.free_symbols, key=lambda s: s.name)
    rng = random.Random(20231)
    for _ in range(_PROBES):
        point = {s: sp.Rational(rng.randint(-900, 900), 1009) for s in free}
        try:
            value = sp.N(e.xreplace(point), _DIGITS)
        except (ArithmeticError, ValueError, TypeError):
            continue
        if value.is_number and value.is_finite and abs(complex(value)) > 1e-20:
            return False
    return sp.simplify(e) == 0
