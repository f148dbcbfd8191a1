"""Certified constants ``rho, M, eta`` of the residual bound (4).

Condition (4) asks, for every component of the residual ``R = G v - h``,

    ``|R_i(Lambda_a z, Delta_a v)| <= M a^(r_i + tau + eta)``
    for ``|z_k|, |v_l| <= rho`` and ``a in (0, 1]``.

:mod:`designer.symbolic.residual` finds the exponent (the lowest power of ``a``); this module
finds a constant ``M`` that is *proved*, not sampled.

How (theory note, Section 6).  Fix a component, write ``f(a) = R_i(Lambda_a z, Delta_a v)``
and ``K = r_i + tau + eta``.  All Taylor coefficients of ``f`` below ``a^K`` vanish
identically (``eta`` does not exceed the margin ``order_i - r_i - tau``), so Taylor's
theorem with the integral remainder gives the exact identity

    ``f(a) / a^K = int_0^1 K (1 - s)^(K-1) phi(s a) ds``,   ``phi = f^(K) / K!``.

The weight ``K (1 - s)^(K-1)`` puts most of the mass near ``s = 0``, so splitting
``[0, 1]`` into cells and bounding ``|phi|`` on each cell (``a``-cell times box) gives a
bound of ``sup |f(a)| / a^K`` close to the true one (the plain Lagrange bound
``sup_{[0,1]} |phi|`` would be far off where ``phi`` grows, e.g. near a pole of
``tan``).  ``phi`` is enclosed with ball arithmetic (python-flint's ``arb_series``:
Taylor arithmetic in ``a`` with interval coefficients) over the whitelisted
functions; the box is bisected adaptively (on the widest variable that enters
nonlinearly) until the bound is within a tolerance of point values or a bounded
number of pieces is used.  Every rounding is outward, so the constants are rigorous.

The box must stay inside the domain where the residual is analytic: ``tan(g)``
needs ``g`` away from ``pi/2 + k pi``, a division, ``log``, ``sqrt`` or ``Abs`` needs
its argument away from zero.  :func:`admissible_radius` computes the largest such
``rho`` (exactly when the arguments are affine, otherwise a rigorous lower bound by
interval bisection); a ``rho`` beyond it is refused.

The box is the max-norm box ``|z_k|, |v_l| <= rho``; it contains the Euclidean balls
``||z||, ||v|| <= rho`` of the paper's Proposition 3.1, so the certificate is (if
anything) stronger than (4) requires.

Examples
--------
>>> from designer import analyze, load_model
>>> a = analyze(load_model("car"))
>>> cert = residual_certificate(a.residual, parameter_values=a.model.parameter_values)
>>> (cert.rho, cert.eta, cert.M <= 1)
(1, 2, True)
"""

from __future__ import annotations

import heapq
import itertools
import math
from dataclasses import dataclass, field
from fractions import Fraction
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np
import sympy as sp

from .errors import SettingsError, VerificationError

__all__ = [
    "AdmissibleRadius",
    "ResidualCertificate",
    "SampleReport",
    "admissible_radius",
    "analysis_certificate",
    "certificate_to_dict",
    "residual_certificate",
    "sample_violations",
]

DEFAULT_CELLS = 16
"""Number of ``a``-cells ``[k/N, (k+1)/N]`` (and of ``s``-pieces of the remainder integral)."""

DEFAULT_SUBDIVISIONS = 1000
"""Default budget: box pieces evaluated per residual component (beyond the first pass)."""

DEFAULT_RTOL = 0.01
"""Refinement stops once the certified bound is within this factor of a point value."""

SAFE_FRACTION = sp.Rational(3, 4)
"""Default ``rho = min(1, SAFE_FRACTION * admissible bound)``."""

SIGNIFICANT_DIGITS = 4
"""Certified constants are rounded *up* to this many significant digits."""


# ---------------------------------------------------------------------------------------
# results
# ---------------------------------------------------------------------------------------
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


@dataclass(frozen=True)
class ResidualCertificate:
    """Certified constants of condition (4): ``|R_i(Lambda_a z, Delta_a v)| <= M a^K_i``.

    Attributes
    ----------
    rho: radius of the box ``|z_k|, |v_l| <= rho`` (an exact positive number).
    eta: the exponent ``eta > 0`` of (4) (exact rational).
    M: the certified constant, ``max_i M_i`` (a float rounded up).
    components: per component the certified ``M_i`` (``None`` where ``R_i = 0``).
    exponents: per component ``K_i = r_i + tau + eta`` (``None`` where ``R_i = 0``).
    lower: per component the largest value of ``|R_i| / a^K_i`` met while refining
        (a lower bound on the best possible ``M_i``: it says how tight ``M_i`` is).
    method: how the constants were obtained, in words.
    box: ``(name, -rho, rho)`` per variable of the residual (states, then inputs).
    admissible: the domain limit on ``rho``.
    parameter_values: the numeric parameter values used, as ``(symbol, value)`` pairs.
    evaluations: ball-arithmetic evaluations spent.
    residual: the residual certified (not compared, not printed).
    """

    rho: sp.Expr
    eta: sp.Rational
    M: float
    components: tuple[float | None, ...]
    exponents: tuple[sp.Rational | None, ...]
    lower: tuple[float | None, ...]
    method: str
    box: tuple[tuple[str, sp.Rational, sp.Rational], ...]
    admissible: AdmissibleRadius
    parameter_values: tuple[tuple[sp.Symbol, sp.Expr], ...] = ()
    evaluations: int = 0
    residual: Any = field(default=None, compare=False, repr=False)

    def bound(self, i: int) -> float | None:
        """The constant that bounds component ``i`` (0-based): ``M_i``."""
        return self.components[i]

    def to_dict(self) -> dict:
        """The JSON object ``residual.certificate`` (see :func:`certificate_to_dict`)."""
        return certificate_to_dict(self)

    def _repr_latex_(self) -> str:
        return (
            f"$\\varrho = {sp.latex(self.rho)},\\ \\eta = {sp.latex(self.eta)},\\ "
            f"M = {format_constant(self.M)}$"
        )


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


def _json_number(x) -> int | float:
    x = sp.sympify(x)
    if x.is_Integer:
        return int(x)
    return float(x)


def certificate_to_dict(cert: ResidualCertificate) -> dict:
    """The JSON object ``residual.certificate`` of ``designer analyze --json``.

    Keys: ``rho`` (a number; ``rho_exact`` the exact value as text), ``eta``, ``M``
    (the global constant of (4), ``max_i M_i``), ``method`` (in words), ``components``
    (``M_i`` per residual component, ``null`` where ``R_i = 0``), ``exponents``
    (``K_i = r_i + tau + eta``, ``null`` where ``R_i = 0``), ``attained`` (the largest
    ``|R_i| / alpha^K_i`` met, a lower bound on the best possible ``M_i``) and
    ``admissible_radius`` (``null`` when no singularity limits ``rho``) with its
    ``admissible_reason``.

    Examples
    --------
    >>> from designer import analyze, load_model
    >>> a = analyze(load_model("diffdrive"))
    >>> d = certificate_to_dict(analysis_certificate(a))
    >>> (d["rho"], d["eta"], d["components"][2])
    (1, 2, None)
    """
    adm = cert.admissible
    return {
        "rho": _json_number(cert.rho),
        "rho_exact": str(cert.rho),
        "eta": _json_number(cert.eta),
        "M": cert.M,
        "method": cert.method,
        "components": list(cert.components),
        "exponents": [None if k is None else _json_number(k) for k in cert.exponents],
        "attained": list(cert.lower),
        "admissible_radius": float(adm.bound) if adm.is_finite else None,
        "admissible_reason": adm.reason,
    }


# ---------------------------------------------------------------------------------------
# exact helpers
# ---------------------------------------------------------------------------------------
def _positive(value: object, what: str, *, rational: bool) -> sp.Expr:
    """An exact positive number from a number, a SymPy number or a string like ``"pi/3"``."""
    from .errors import ParseError
    from .model._parsing import parse_number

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


# ---------------------------------------------------------------------------------------
# ball-arithmetic evaluator over the whitelisted functions
# ---------------------------------------------------------------------------------------
def _flint():
    try:
        import flint
    except ImportError as exc:  # pragma: no cover - a declared dependency
        raise SettingsError(
            "certified residual constants need python-flint; install it with `pip install python-flint`."
        ) from exc
    return flint


_UNARY = ("sin", "cos", "tan", "exp", "log", "atan", "sinh", "cosh", "tanh")


class _Program:
    """A SymPy expression compiled to straight-line code over arb or arb_series values.

    Only the whitelist of the model parser is accepted: ``+ * **`` (integer and
    rational exponents), rationals, ``pi``, ``E``, ``sin cos tan exp log sqrt atan atan2
    sinh cosh tanh Abs``.  ``tan`` over a ball that reaches a pole, a division by a
    ball containing zero, ``log`` or ``sqrt`` of a ball reaching zero come out as
    non-finite balls, which the callers treat as "unbounded".
    """

    def __init__(self, expr: sp.Expr, variables: Sequence[sp.Symbol]):
        self.expr = expr
        self.variables = tuple(variables)
        self.code: list[tuple[str, Any, tuple[int, ...]]] = []
        index: dict[sp.Basic, int] = {}
        slots = {v: i for i, v in enumerate(self.variables)}

        def visit(e: sp.Basic) -> int:
            if e in index:
                return index[e]
            if e in slots:
                instr = ("var", slots[e], ())
            elif e.is_Rational:
                instr = ("const", sp.Rational(e), ())
            elif e is sp.pi:
                instr = ("pi", None, ())
            elif e is sp.E:
                instr = ("e", None, ())
            elif e.is_Float:
                instr = ("const", sp.Rational(str(e)), ())
            elif e.is_Symbol:
                raise SettingsError(
                    f"the residual contains the symbol {e} without a numeric value; pass "
                    "parameter_values=analysis.model.parameter_values."
                )
            elif e.is_Add:
                instr = ("add", None, tuple(visit(a) for a in e.args))
            elif e.is_Mul:
                instr = ("mul", None, tuple(visit(a) for a in e.args))
            elif e.is_Pow:
                base, ex = e.args
                if ex.is_Integer:
                    instr = ("powi", int(ex), (visit(base),))
                elif ex == sp.S.Half:
                    instr = ("sqrt", None, (visit(base),))
                elif ex == -sp.S.Half:
                    instr = ("rsqrt", None, (visit(base),))
                elif base is sp.E:
                    instr = ("exp", None, (visit(ex),))
                else:
                    instr = ("powg", None, (visit(base), visit(ex)))
            elif isinstance(e, sp.exp):
                instr = ("exp", None, (visit(e.args[0]),))
            elif isinstance(e, sp.Abs):
                instr = ("abs", None, (visit(e.args[0]),))
            elif isinstance(e, sp.atan2):
                instr = ("atan2", None, (visit(e.args[0]), visit(e.args[1])))
            elif isinstance(e, sp.Function) and type(e).__name__ in _UNARY and len(e.args) == 1:
                instr = (type(e).__name__, None, (visit(e.args[0]),))
            else:
                raise SettingsError(
                    f"cannot certify the residual: {e} uses {type(e).__name__}, outside the functions the "
                    "certificate evaluates (sin cos tan exp log sqrt atan atan2 sinh cosh tanh Abs, powers)."
                )
            self.code.append(instr)
            index[e] = len(self.code) - 1
            return index[e]

        self.result = visit(sp.sympify(expr))

    def run(self, values: Sequence[Any], ops: "_Ops") -> Any:
        regs: list[Any] = []
        for op, data, args in self.code:
            if op == "var":
                regs.append(values[data])
            elif op == "const":
                regs.append(ops.const(data))
            elif op == "pi":
                regs.append(ops.pi())
            elif op == "e":
                regs.append(ops.e())
            elif op == "add":
                acc = regs[args[0]]
                for a in args[1:]:
                    acc = acc + regs[a]
                regs.append(acc)
            elif op == "mul":
                acc = regs[args[0]]
                for a in args[1:]:
                    acc = acc * regs[a]
                regs.append(acc)
            elif op == "powi":
                regs.append(ops.powi(regs[args[0]], data))
            elif op == "powg":
                regs.append(ops.exp(ops.log(regs[args[0]]) * regs[args[1]]))
            elif op == "atan2":
                regs.append(ops.atan2(regs[args[0]], regs[args[1]]))
            else:
                regs.append(getattr(ops, op)(regs[args[0]]))
        return regs[self.result]


class _Ops:
    """Functions on arb balls (``series=False``) or arb_series (``series=True``)."""

    def __init__(self, series: bool):
        self.flint = _flint()
        self.series = series
        self._const: dict[sp.Rational, Any] = {}

    # constants are plain arbs; arb_series arithmetic accepts them
    def const(self, q: sp.Rational):
        c = self._const.get(q)
        if c is None:
            c = self.flint.arb(self.flint.fmpq(int(q.p), int(q.q)))
            self._const[q] = c
        return c

    def pi(self):
        return self.flint.arb.pi()

    def e(self):
        return self.flint.arb.const_e()

    def _value(self, x):
        """The range of the value (constant term for series)."""
        if self.series and isinstance(x, self.flint.arb_series):
            return x.coeffs()[0] if x.length() else self.flint.arb(0)
        return x

    def _nan_like(self, x):
        nan = self.flint.arb.nan()
        if self.series and isinstance(x, self.flint.arb_series):
            return self.flint.arb_series([nan] * max(x.length(), 1), prec=x.prec)
        return nan

    def powi(self, x, n: int):
        arb = self.flint.arb
        if n == 0:
            return self.const(sp.Integer(1)) + 0 * x
        if n < 0:
            v = self._value(x)
            if not isinstance(v, arb) or v.contains(0):
                return self._nan_like(x)
            inv = (1 / x) if not self.series or not isinstance(x, self.flint.arb_series) else x.inv()
            return self.powi(inv, -n)
        if not (self.series and isinstance(x, self.flint.arb_series)) and n % 2 == 0 and x.contains(0):
            # the exact range of an even power of a ball around zero
            return arb(0).union(x.abs_upper() ** n)
        result = None
        base = x
        while n:
            if n & 1:
                result = base if result is None else result * base
            n >>= 1
            if n:
                base = base * base
        return result

    def _positive(self, x) -> bool:
        v = self._value(x)
        return bool(v > 0)

    def sqrt(self, x):
        return x.sqrt() if self._positive(x) else self._nan_like(x)

    def rsqrt(self, x):
        return x.rsqrt() if self._positive(x) else self._nan_like(x)

    def log(self, x):
        return x.log() if self._positive(x) else self._nan_like(x)

    def exp(self, x):
        return x.exp()

    def sin(self, x):
        return x.sin()

    def cos(self, x):
        return x.cos()

    def tan(self, x):
        v = self._value(x)
        # a ball reaching a pole of tan gives nan; so does the series
        return x.tan() if v.cos().abs_lower() > 0 else self._nan_like(x)

    def atan(self, x):
        return x.atan()

    def sinh(self, x):
        if not self.series:
            return x.sinh()
        ex = x.exp()
        return (ex - ex.inv()) / 2

    def cosh(self, x):
        if not self.series:
            return x.cosh()
        ex = x.exp()
        return (ex + ex.inv()) / 2

    def tanh(self, x):
        if not self.series:
            return x.tanh()
        e2 = (2 * x).exp()
        return 1 - 2 * (e2 + 1).inv()

    def abs(self, x):
        v = self._value(x)
        if v > 0:
            return x
        if v < 0:
            return -x
        if not self.series:
            return x.abs_upper().union(x.abs_lower()) if not x.contains(0) else self.flint.arb(0).union(x.abs_upper())
        return self._nan_like(x)

    def atan2(self, y, x):
        vx, vy = self._value(x), self._value(y)
        if not self.series:
            if vx > 0 or vy > 0 or vy < 0:
                return y.atan2(x)
            return self.flint.arb.nan()
        pi = self.pi()
        if vx > 0:
            return (y * x.inv()).atan()
        if vy > 0:
            return pi / 2 - (x * y.inv()).atan()
        if vy < 0:
            return -pi / 2 - (x * y.inv()).atan()
        return self._nan_like(x)


def _ball(lo: Fraction, hi: Fraction):
    """The arb enclosing ``[lo, hi]``."""
    flint = _flint()
    a = flint.arb(flint.fmpq(lo.numerator, lo.denominator))
    if lo == hi:
        return a
    return a.union(flint.arb(flint.fmpq(hi.numerator, hi.denominator)))


def _point(x: Fraction):
    flint = _flint()
    return flint.arb(flint.fmpq(x.numerator, x.denominator))


def _finite(x) -> bool:
    return bool(x.is_finite())


# ---------------------------------------------------------------------------------------
# the domain of analyticity
# ---------------------------------------------------------------------------------------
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


# ---------------------------------------------------------------------------------------
# one component
# ---------------------------------------------------------------------------------------
def _nonlinear_variables(expr: sp.Expr, variables: Sequence[sp.Symbol]) -> list[int]:
    """Indices of the variables that enter ``expr`` nonlinearly (worth bisecting)."""
    return [i for i, v in enumerate(variables) if v in sp.diff(expr, v).free_symbols]


def _up(x) -> float:
    """A float >= every point of the arb ``|x|`` (``inf`` for a non-finite ball)."""
    if not _finite(x):
        return math.inf
    return math.nextafter(float(x.abs_upper().upper()), math.inf)


def _low(x) -> float:
    """A float <= every point of ``|x|`` (0 for a non-finite ball)."""
    if not _finite(x):
        return 0.0
    return max(0.0, math.nextafter(float(x.abs_lower().lower()), -math.inf))


class _Cells:
    """Pieces of the box per cell: a heap of splittable ones and those too small to split."""

    def __init__(self, n: int):
        self.heaps: list[list] = [[] for _ in range(n)]
        self.frozen: list[list] = [[] for _ in range(n)]
        self.counter = itertools.count()

    def push(self, k: int, key: float, box, data) -> None:
        heapq.heappush(self.heaps[k], (-key, next(self.counter), box, data))

    def pop(self, k: int):
        return heapq.heappop(self.heaps[k])

    def freeze(self, k: int, entry) -> None:
        self.frozen[k].append(entry)

    def entries(self, k: int):
        return self.heaps[k] + self.frozen[k]

    def splittable(self, k: int) -> bool:
        return bool(self.heaps[k])


class _ComponentBound:
    """A certified upper bound of ``sup_{b in (0,1], x in box} |f(b, x)| / b^K``.

    ``f(b, x) = E(b^e1 x1, ..., b^ed xd)`` with all Taylor coefficients of ``f`` in ``b``
    below ``b^K`` zero.  ``(0, 1]`` is cut into ``N`` cells ``B_j = [j/N, (j+1)/N]``; on
    each, the smaller of two bounds is used:

    * *Taylor* (any ``j``).  With ``phi = f^(K)/K!`` and the integral remainder,
      ``f(b)/b^K = int_0^1 K (1-s)^(K-1) phi(s b) ds``; for ``b <= beta = (j+1)/N``,
      ``s b <= s beta``, so ``|f(b)|/b^K <= int_0^1 K (1-s)^(K-1) Phi(s beta) ds`` with
      ``Phi(xi) = sup_{xi' <= xi, x} |phi(xi', x)|``.  ``Phi`` is bounded on ``N S``
      sub-cells: on a cell ``[xi0, xi0 + 1/N]`` and a box piece, ``phi`` is enclosed by
      a Taylor model ``sum_{m<P} C(K+m, m) c_{K+m}(xi0) t^m + C(K+P, P) c_{K+P}(cell) t^P``
      (``c_j`` the Taylor coefficients of ``f`` from ``arb_series``; those at ``xi0`` in
      centred form over the box, with symbolic gradients).  The integral becomes a
      finite sum with exact weights.
    * *direct* (``j >= 1``): ``|f(b, x)|/b^K`` enclosed over ``B_j`` times a box piece,
      in centred form in ``(b, x)``.

    Box pieces are bisected (on the widest variable entering nonlinearly) where the
    bound is most wasteful, until the bound is within ``1 + rtol`` of a value ``|f|/b^K``
    attained at a point, or the budget is spent.
    """

    P = 4  # order of the Taylor model in xi
    S = 8  # sub-cells per cell

    def __init__(self, expr: sp.Expr, variables, exponents, K: int, rho: Fraction, cells: int):
        self.flint = _flint()
        self.variables = tuple(variables)
        self.exponents = tuple(int(e) for e in exponents)
        self.K = int(K)
        self.rho = rho
        self.N = cells
        self.L = self.K + self.P + 1  # series length of the Taylor models
        self.prog = _Program(expr, self.variables)
        self.grads = [_Program(sp.diff(expr, v), self.variables) for v in self.variables]
        self.sops = _Ops(series=True)
        self.pops = _Ops(series=False)
        self.split_vars = _nonlinear_variables(expr, self.variables) or list(range(len(self.variables)))
        self.evaluations = 0
        N, S = cells, self.S
        self.cells = [(Fraction(k, N), Fraction(k + 1, N)) for k in range(N)]
        self.cell_balls = [_ball(lo, hi) for lo, hi in self.cells]
        self.cell_points = [_point(lo) for lo, _ in self.cells]
        self.taus = [_ball(Fraction(s, N * S), Fraction(s + 1, N * S)) for s in range(S)]
        # where the estimates of sup |phi| on a sub-cell look: its two ends and its middle (the
        # ends matter: phi often grows across a sub-cell, and an estimate from the middle alone
        # would leave a gap that no bisection of the box can close)
        self.tau_points = [(s / (N * S), (2 * s + 1) / (2 * N * S), (s + 1) / (N * S)) for s in range(S)]
        self.binom = [self.flint.arb(math.comb(self.K + m, m)) for m in range(self.P + 1)]
        # W[j][q]: weight of sub-cell q in the Taylor bound of b-cell j (exact and float)
        self.W = []
        for j in range(N):
            n = (j + 1) * S
            self.W.append([(1 - Fraction(q, n)) ** self.K - (1 - Fraction(q + 1, n)) ** self.K for q in range(n)])
        self.Wf = [np.array([float(w) for w in row]) for row in self.W]
        self.xi = _Cells(N)  # pieces for Phi, data (ups[S], lows[S])
        self.direct = _Cells(N)  # pieces for the direct bound, data (up, low)
        self.direct_ready = [False] * N
        self.lower = 0.0

    # -- Taylor models of phi ---------------------------------------------------------------
    def _series(self, prog: _Program, centre, values_of, extra_power: int = 0, length: int | None = None):
        """Taylor coefficients of ``b^extra prog(b^e x)`` about ``centre`` (a list)."""
        flint = self.flint
        L = self.L if length is None else length
        t = flint.arb_series([centre, 1], prec=L)
        powers: dict[int, Any] = {0: flint.arb_series([1], prec=L)}

        def power(e):
            if e not in powers:
                powers[e] = self.sops.powi(t, e) if e > 0 else self.sops.powi(t, e)
            return powers[e]

        self.evaluations += 1
        values = [power(e) * x for x, e in zip(values_of, self.exponents)]
        out = prog.run(values, self.sops)
        if extra_power:
            out = out * power(extra_power)
        if not isinstance(out, flint.arb_series):
            out = flint.arb_series([out], prec=L)
        c = list(out.coeffs())
        return c + [flint.arb(0)] * (L - len(c))

    def _phi_model(self, k: int, box):
        """Upper bounds of ``|phi|`` on the sub-cells of xi-cell ``k`` over ``box``, and estimates."""
        K, P = self.K, self.P
        balls = [_ball(lo, hi) for lo, hi in box]
        cpts = [_point((lo + hi) / 2) for lo, hi in box]
        half = [_ball(-(hi - lo) / 2, (hi - lo) / 2) for lo, hi in box]
        x0 = self.cell_points[k]
        nat = self._series(self.prog, x0, balls)
        at_c = self._series(self.prog, x0, cpts)
        cen = list(at_c)
        smear = []
        for v, (g, e) in enumerate(zip(self.grads, self.exponents)):
            dv = self._series(g, x0, balls, extra_power=e)
            cen = [a + d * half[v] for a, d in zip(cen, dv)]
            smear.append(sum(_up(d * half[v]) for d in dv[K : K + P]))
        coeff = []
        for m in range(P):
            a, b = nat[K + m], cen[K + m]
            if not (_finite(a) or _finite(b)):
                return [math.inf] * self.S, [0.0] * self.S, smear
            c = b if not _finite(a) else a if not _finite(b) else (a.intersection(b) if a.overlaps(b) else a)
            coeff.append(self.binom[m] * c)
        ball = self._series(self.prog, self.cell_balls[k], balls)
        if not _finite(ball[K + P]):
            return [math.inf] * self.S, [0.0] * self.S, smear
        coeff.append(self.binom[P] * ball[K + P])
        cap = _up(ball[K])  # the plain enclosure of phi on the whole cell, also valid
        far = [hi if abs(hi) >= abs(lo) else lo for lo, hi in box]
        self.lower = max(self.lower, self._g_point(Fraction(1), far))
        corner = [_point(x) for x in far]
        at_corner = self._series(self.prog, x0, corner)
        est = [
            [float(self.binom[m].mid()) * float(s[K + m].mid()) for m in range(P)] for s in (at_c, at_corner)
        ]
        ups, lows = [], []
        for tau, points in zip(self.taus, self.tau_points):
            acc = coeff[-1]
            for c in reversed(coeff[:-1]):
                acc = acc * tau + c
            ups.append(min(cap, _up(acc)))
            lows.append(max(abs(sum(c * t**m for m, c in enumerate(e))) for e in est for t in points))
        return ups, lows, smear

    # -- the direct bound ---------------------------------------------------------------------
    def _g_point(self, b: Fraction, point) -> float:
        """``|f(b, x)| / b^K`` at one point (a lower bound of the supremum)."""
        if b == 0:
            return 0.0
        self.evaluations += 1
        bb = _point(b)
        values = [_point(x) * bb**e for x, e in zip(point, self.exponents)]
        val = _point(Fraction(0)) + self.prog.run(values, self.pops)
        return _low(val / bb**self.K)

    def _direct_model(self, j: int, box) -> tuple[float, float, list[float]]:
        """Upper bound of ``|f|/b^K`` over ``box`` (its last coordinate is ``b``, ``b > 0``).

        Returns the bound, a value attained at a point, and the smear of each coordinate
        (how much of the enclosure's width it causes; the widest is split next).
        """
        K = self.K
        *xbox, (blo, bhi) = box
        B = _ball(blo, bhi)
        bc = (blo + bhi) / 2
        balls = [_ball(lo, hi) for lo, hi in xbox]
        centre = [(lo + hi) / 2 for lo, hi in xbox]
        half = [_ball(-(hi - lo) / 2, (hi - lo) / 2) for lo, hi in xbox]
        zero = _point(Fraction(0))
        # natural form
        self.evaluations += 1
        scaled = [x * B**e for x, e in zip(balls, self.exponents)]
        nat = (zero + self.prog.run(scaled, self.pops)) / B**K
        # centred form in (x, b): q(c) + sum_k dq/dx_k (X_k - c_k) + dq/db (B - b_c)
        self.evaluations += 1
        bcp = _point(bc)
        q0 = (zero + self.prog.run([_point(x) * bcp**e for x, e in zip(centre, self.exponents)], self.pops)) / bcp**K
        acc = q0
        smear = []
        for v, (g, e) in enumerate(zip(self.grads, self.exponents)):
            self.evaluations += 1
            dv = (zero + g.run(scaled, self.pops)) * B**e / B**K
            term = dv * half[v]
            smear.append(_up(term))
            acc = acc + term
        db = self._series(self.prog, B, balls, extra_power=-K, length=2)[1]
        term = db * _ball(blo - bc, bhi - bc)
        smear.append(_up(term))
        acc = acc + term
        up = min(_up(nat), _up(acc))
        corner = [hi if abs(hi) >= abs(lo) else lo for lo, hi in xbox]
        low = max(self._g_point(bhi, corner), self._g_point(bhi, centre))
        self.lower = max(self.lower, low)
        return up, low, smear

    # -- bookkeeping --------------------------------------------------------------------------
    def _refresh(self, k: int) -> None:
        entries = self.xi.entries(k)
        self.phi_cells[k] = np.max(np.array([p[3][0] for p in entries]), axis=0)
        self.low_cells[k] = np.max(np.array([p[3][1] for p in entries]), axis=0)

    def _phi(self) -> tuple[np.ndarray, np.ndarray]:
        return np.concatenate(self.phi_cells), np.concatenate(self.low_cells)

    def _direct(self, j: int) -> tuple[float, float]:
        if not self.direct_ready[j]:
            return math.inf, 0.0
        entries = self.direct.entries(j)
        return max(p[3][0] for p in entries), max(p[3][1] for p in entries)

    def _add_xi(self, k: int, box, parent_ups=None) -> None:
        ups, lows, smear = self._phi_model(k, box)
        if parent_ups is not None:
            ups = [min(a, b) for a, b in zip(ups, parent_ups)]  # a piece is bounded by its box's bound
        key = sum(ups) if all(math.isfinite(u) for u in ups) else math.inf
        self.xi.push(k, key, box, (ups, lows, smear))

    def _add_direct(self, j: int, box, parent_up=None) -> None:
        up, low, smear = self._direct_model(j, box)
        if parent_up is not None:
            up = min(up, parent_up)
        self.direct.push(j, up, box, (up, low, smear))

    def _split(self, cells: _Cells, k: int, add) -> bool:
        """Bisect the worst splittable piece of cell ``k``; ``False`` if there is none."""
        while cells.splittable(k):
            entry = cells.pop(k)
            box, data = entry[2], entry[3]
            smear = data[2]
            candidates = [i for i in range(len(box)) if box[i][1] - box[i][0] > self.tiny]
            if not candidates:
                cells.freeze(k, entry)
                continue
            if all(math.isfinite(x) for x in smear) and max(smear) > 0:
                idx = max(candidates, key=lambda i: smear[i])
            else:
                pool = [i for i in candidates if i in self.split_vars] or candidates
                idx = max(pool, key=lambda i: box[i][1] - box[i][0])
            lo, hi = box[idx]
            mid = (lo + hi) / 2
            parent = data[0]
            for part in ((lo, mid), (mid, hi)):
                child = box[:idx] + (part,) + box[idx + 1 :]
                add(k, child, parent)
            return True
        return False

    def _taylor(self, j: int, run: np.ndarray) -> float:
        w = self.Wf[j]
        return float(np.dot(w, run[: len(w)]))

    def start(self) -> "_ComponentBound":
        full = tuple((-self.rho, self.rho) for _ in self.variables)
        self.full = full
        self.tiny = self.rho / 2**20
        self.phi_cells: list[np.ndarray] = [None] * self.N  # type: ignore[list-item]
        self.low_cells: list[np.ndarray] = [None] * self.N  # type: ignore[list-item]
        for k in range(self.N):
            self._add_xi(k, full)
            self._refresh(k)
        corner = [hi for _, hi in full]
        centre = [Fraction(0)] * len(full)
        self.lower = max(self._g_point(Fraction(1), corner), self._g_point(Fraction(1), centre),
                         self._g_point(Fraction(1, self.N), corner))
        self.exhausted = False
        # bisections of a cell that lowered nothing in a row: after ``patience`` of them the
        # cell's remaining slack is not the box's (the alpha-discretisation), so stop there
        self.patience = 4 * len(self.variables) + 4
        self.xi_stall = np.zeros(self.N, dtype=int)
        self.direct_stall = np.zeros(self.N, dtype=int)
        return self

    def estimate(self) -> float:
        """The current bound (floating point; :meth:`certified` gives the rigorous one)."""
        phi, _ = self._phi()
        run = np.maximum.accumulate(phi)
        return max(min(self._taylor(j, run), self._direct(j)[0]) for j in range(self.N))

    def refine(self, steps: int, rtol: float, target: float = 0.0) -> int:
        """Bisect up to ``steps`` times; stop early once the bound is within ``1 + rtol`` of
        the attained value or below ``target``.  Returns the steps spent."""
        spent = 0
        while spent < steps and not self.exhausted:
            phi, lows = self._phi()
            run, lowrun = np.maximum.accumulate(phi), np.maximum.accumulate(lows)
            T = [self._taylor(j, run) for j in range(self.N)]
            D = [self._direct(j) for j in range(self.N)]
            bounds = [min(t, d[0]) for t, d in zip(T, D)]
            j = int(np.argmax(bounds))
            if math.isfinite(bounds[j]) and (bounds[j] <= self.lower * (1 + rtol) or bounds[j] <= target):
                break
            spent += 1
            if j >= 1 and not self.direct_ready[j]:
                self.direct_ready[j] = True
                self._add_direct(j, self.full + (self.cells[j],))
                continue
            # refine the bound that decides (the smaller one) while it can still come down
            # (its floor: what it tends to with the attained values), else the other one
            t_floor = self._taylor(j, np.minimum(run, lowrun))
            d_floor = D[j][1] if j >= 1 else math.inf
            t_room = T[j] > t_floor * (1 + rtol / 2)
            d_room = j >= 1 and D[j][0] > d_floor * (1 + rtol / 2)
            if j == 0:
                prefer_taylor = True
            elif T[j] <= D[j][0]:
                prefer_taylor = t_room or not d_room
            else:
                prefer_taylor = not d_room and t_room
            done = False
            for use_taylor in (prefer_taylor, not prefer_taylor):
                if use_taylor:
                    w = self.Wf[j]
                    slack = w * (run[: len(w)] - np.minimum(run, lowrun)[: len(w)])
                    # the running maximum at sub-cell q comes from sub-cell src[q] <= q: credit that one
                    idx = np.arange(len(phi))
                    src = np.maximum.accumulate(np.where(phi >= run, idx, 0))[: len(w)]
                    gain = np.zeros(self.N)
                    np.add.at(gain, src // self.S, slack)
                    if not np.all(np.isfinite(phi)):
                        gain = np.where(np.isfinite(phi.reshape(self.N, self.S)).all(axis=1), 1.0, 0.0)
                        gain = 1.0 - gain
                    gain[self.xi_stall >= self.patience] = 0.0
                    for k in np.argsort(-gain):
                        k = int(k)
                        if gain[k] > 0 and self._split(self.xi, k, self._add_xi):
                            before = float(np.sum(self.phi_cells[k]))
                            self._refresh(k)
                            after = float(np.sum(self.phi_cells[k]))
                            self.xi_stall[k] = 0 if after < before * (1 - 1e-4) else self.xi_stall[k] + 1
                            done = True
                            break
                elif j >= 1 and self.direct_stall[j] < self.patience:
                    before = D[j][0]
                    done = self._split(self.direct, j, self._add_direct)
                    after = self._direct(j)[0]
                    self.direct_stall[j] = 0 if after < before * (1 - 1e-4) else self.direct_stall[j] + 1
                if done:
                    break
            if not done:
                self.exhausted = True
        return spent

    def certified(self) -> Fraction:
        """The rigorous bound from the current pieces (exact rational arithmetic)."""
        phi, _ = self._phi()
        if not np.all(np.isfinite(phi)):
            raise VerificationError(
                "could not bound the residual on the box (a ball reached a singularity); choose a smaller rho "
                "or raise subdivisions."
            )
        run = [Fraction(float(p)) for p in np.maximum.accumulate(phi)]
        best = Fraction(0)
        for j in range(self.N):
            taylor = sum((w * p for w, p in zip(self.W[j], run)), Fraction(0))
            up = self._direct(j)[0]
            bound = min(taylor, Fraction(up)) if math.isfinite(up) else taylor
            best = max(best, bound)
        return best


def _check_lower_coefficients(expr, variables, exponents, K: int, seed: int = 7) -> None:
    """At random exact points, the Taylor coefficients of ``f(b)`` below ``b^K`` contain zero.

    The exponent itself comes from the exact symbolic jets of :mod:`designer.symbolic.residual`;
    this is an independent numerical cross-check (it would catch a wrong order).
    """
    flint = _flint()
    ops = _Ops(series=True)
    prog = _Program(expr, variables)
    rng = np.random.default_rng(seed)
    L = K
    if L == 0:
        return
    t = flint.arb_series([0, 1], prec=L)
    for _ in range(3):
        pt = [Fraction(int(rng.integers(-97, 98)), 97) for _ in variables]
        values = [ops.powi(t, int(e)) * _point(x) if e > 0 else _point(x) for x, e in zip(pt, exponents)]
        series = prog.run(values, ops)
        if not isinstance(series, flint.arb_series):
            series = flint.arb_series([series], prec=L)
        for j, c in enumerate(series.coeffs()[:L]):
            if _finite(c) and not c.contains(0):
                raise VerificationError(
                    f"the residual component {expr} has a nonzero Taylor coefficient of a^{j} (below a^{K}) at "
                    f"{dict(zip(map(str, variables), map(str, pt)))}; its order in alpha is lower than the residual "
                    "claims, so eta is too large."
                )


# ---------------------------------------------------------------------------------------
# the public entry points
# ---------------------------------------------------------------------------------------
def _parameter_substitution(residual, parameter_values) -> dict:
    params = {} if parameter_values is None else dict(parameter_values)
    return {sp.Symbol(str(k)) if isinstance(k, str) else k: _exact(v) for k, v in params.items()}


def residual_certificate(
    residual,
    *,
    rho: object | None = None,
    eta: object | None = None,
    parameter_values: Mapping[sp.Symbol, object] | None = None,
    subdivisions: int = DEFAULT_SUBDIVISIONS,
    cells: int = DEFAULT_CELLS,
    rtol: float = DEFAULT_RTOL,
) -> ResidualCertificate:
    """Certified ``rho, M, eta`` for the residual bound (4).

    Parameters
    ----------
    residual:
        A :class:`designer.symbolic.residual.Residual` (or any object with ``states``, ``inputs``,
        ``components``, ``orders``, ``eta``, ``r``, ``s``, ``tau``; the drift analysis'
        residual qualifies).
    rho:
        Radius of the box ``|z_k|, |v_l| <= rho``.  Default ``min(1, 3/4 of the
        admissible radius)``.  A ``rho`` beyond the admissible radius (a pole of
        ``tan``, a division by zero, ... on the box) raises :class:`SettingsError`.
    eta:
        The exponent of (4), ``0 < eta <= residual.eta`` (default ``residual.eta``).
    parameter_values:
        Numeric values of the model's parameters (``analysis.model.parameter_values``);
        needed when the components contain parameters.
    subdivisions:
        Budget of box pieces evaluated per component while refining (>= 0).
    cells:
        Number of ``a``-cells of ``[0, 1]`` (and pieces of the remainder integral), >= 1.
    rtol:
        Refinement of a component stops once its bound is within ``1 + rtol`` of a
        value actually attained.

    Returns
    -------
    ResidualCertificate

    Raises
    ------
    SettingsError
        For an invalid ``rho``, ``eta`` or budget, or missing parameter values.
    VerificationError
        If a lower Taylor coefficient is not zero or the box cannot be bounded.
    """
    if not (isinstance(subdivisions, int) and subdivisions >= 0):
        raise SettingsError(f"subdivisions must be a non-negative integer, got {subdivisions!r}.")
    if not (isinstance(cells, int) and 1 <= cells <= 256):
        raise SettingsError(f"cells must be an integer between 1 and 256, got {cells!r}.")
    if not (rtol >= 0):
        raise SettingsError(f"rtol must be non-negative, got {rtol!r}.")
    states = tuple(residual.states)
    inputs = tuple(residual.inputs)
    variables = states + inputs
    weights = [sp.nsimplify(w) for w in residual.r] + [sp.nsimplify(w) for w in residual.s]
    tau = sp.nsimplify(residual.tau)
    subs = _parameter_substitution(residual, parameter_values)
    comps = [_exact(sp.sympify(c).xreplace(subs)) for c in residual.components]
    for c in comps:
        extra = c.free_symbols - set(variables)
        if extra:
            raise SettingsError(
                f"the residual uses {sorted(map(str, extra))} without numeric values; pass "
                "parameter_values=analysis.model.parameter_values."
            )
    margins = [None if o is None else sp.nsimplify(o) - sp.nsimplify(r) - tau for o, r in zip(residual.orders, residual.r)]
    known = [m for m in margins if m is not None]
    margin = min(known) if known else None
    if eta is None:
        eta_q = sp.nsimplify(residual.eta) if residual.eta is not None else sp.Integer(1)
    else:
        eta_q = _positive(eta, "eta", rational=True)
        if margin is not None and eta_q > margin:
            raise SettingsError(
                f"eta = {eta_q} is too large: the largest exponent (4) allows is min_i(order_i - r_i - tau) = "
                f"{margin}, since some R_i(Lambda_a z, Delta_a v) has a nonzero term a^(r_i + tau + {margin}) "
                f"and (4) with a larger eta fails for small a; choose 0 < eta <= {margin}."
            )
    adm = admissible_radius(comps, variables)
    if rho is None:
        if adm.is_finite:
            if adm.bound <= 0:
                raise SettingsError(f"no box around the setpoint keeps the residual analytic: {adm.reason}.")
            cap = sp.Rational(math.floor(float(SAFE_FRACTION * adm.bound) * 1000), 1000)
            rho_q = min(sp.Integer(1), cap) if cap > 0 else SAFE_FRACTION * sp.nsimplify(adm.bound)
        else:
            rho_q = sp.Integer(1)
    else:
        rho_q = _positive(rho, "rho", rational=False)
        if not adm.allows(rho_q):
            raise SettingsError(
                f"rho = {rho_q} is beyond the admissible radius: {adm.reason} (~{float(adm.bound):.6g}); "
                f"the residual is not analytic on the box |z|, |v| <= {rho_q}. Choose a smaller rho."
            )
    # the box actually covered: rho itself, or a rational just above an irrational rho
    rho_f = _fraction_above(rho_q)

    # the scaling a = b^q makes every exponent an integer
    dens = [sp.nsimplify(x).q for x in [*weights, tau, eta_q]]
    q = 1
    for d in dens:
        q = q * int(d) // math.gcd(q, int(d))
    M_list: list[float | None] = [None] * len(comps)
    K_list: list[sp.Rational | None] = [None] * len(comps)
    low_list: list[float | None] = [None] * len(comps)
    workers: dict[int, _ComponentBound] = {}
    for i, (c, order) in enumerate(zip(comps, residual.orders)):
        if order is None or sp.expand(c) == 0:
            continue
        K = sp.nsimplify(residual.r[i]) + tau + eta_q
        vs = [v for v in variables if v in c.free_symbols]
        ex = [int(q * weights[variables.index(v)]) for v in vs]
        Kb = int(q * K)
        _check_lower_coefficients(c, vs, ex, Kb)
        K_list[i] = K
        workers[i] = _ComponentBound(c, vs, ex, Kb, rho_f, cells).start()
    # a short pass over every component, then the budget where it lowers M = max_i M_i:
    # a component far below the largest attained value is not refined further
    first = min(subdivisions, max(8, subdivisions // 8))
    for w in workers.values():
        w.refine(first, rtol)
    target = max((w.lower for w in workers.values()), default=0.0)
    for w in workers.values():
        w.refine(subdivisions - first, rtol, target=target)
    evaluations = 0
    for i, w in workers.items():
        M_list[i] = _round_up(w.certified())
        low_list[i] = w.lower
        evaluations += w.evaluations
    nonzero = [m for m in M_list if m is not None]
    M = max(nonzero) if nonzero else 0.0
    method = (
        f"Taylor's theorem in alpha (integral remainder) with python-flint arb ball arithmetic over "
        f"alpha in [0, 1] ({cells} cells) and the box |z_k|, |v_l| <= {rho_q}, bisected adaptively "
        f"(at most {subdivisions} pieces per component); rounded up to {SIGNIFICANT_DIGITS} digits"
    )
    return ResidualCertificate(
        rho=rho_q,
        eta=eta_q,
        M=M,
        components=tuple(M_list),
        exponents=tuple(K_list),
        lower=tuple(low_list),
        method=method,
        box=tuple((v.name, -rho_q, rho_q) for v in variables),
        admissible=adm,
        parameter_values=tuple(subs.items()),
        evaluations=evaluations,
        residual=residual,
    )


def analysis_certificate(analysis, **options) -> ResidualCertificate:
    """:func:`residual_certificate` of ``analysis.residual`` with the model's parameter values.

    Works for the driftless :class:`designer.analysis.Analysis` and for the drift
    analysis alike; ``options`` are passed on (``rho``, ``eta``, ``subdivisions``, ...).
    """
    model = getattr(analysis, "model", None)
    values = options.pop("parameter_values", None)
    if values is None and model is not None:
        values = model.parameter_values
    return residual_certificate(analysis.residual, parameter_values=values, **options)


# ---------------------------------------------------------------------------------------
# sampling (a check, not a proof)
# ---------------------------------------------------------------------------------------
DEFAULT_ALPHAS = tuple(sorted(set(np.round(np.geomspace(1e-3, 1.0, 28), 12)) | set(np.round(np.linspace(0.05, 1.0, 20), 12))))
"""The default grid of ``alpha``: geometric from ``1e-3`` and uniform to ``1``."""


@dataclass(frozen=True)
class SampleReport:
    """Points where ``|R_i(Lambda_a z, Delta_a v)| > M_i a^K_i`` (a sampled check of (4)).

    Attributes
    ----------
    n_points: random points of the box (per component), each tried at every alpha.
    alphas: the grid of alpha.
    violations: number of (point, alpha, component) triples violating the bound.
    max_ratio: per component the largest sampled ``|R_i| / a^K_i`` (``None`` for ``R_i = 0``).
    examples: up to ten violations as ``(component index, alpha, {name: value}, ratio, bound)``.
    """

    n_points: int
    alphas: tuple[float, ...]
    violations: int
    max_ratio: tuple[float | None, ...]
    examples: tuple[tuple[int, float, dict, float, float], ...]

    @property
    def ok(self) -> bool:
        return self.violations == 0


def sample_violations(
    residual,
    certificate: ResidualCertificate,
    n_points: int = 10**5,
    alphas: Sequence[float] | None = None,
    seed: int = 0,
    *,
    rtol: float = 1e-9,
) -> SampleReport:
    """Search the box for violations of ``|R_i(Lambda_a z, Delta_a v)| <= M_i a^K_i``.

    Points are drawn uniformly from the box ``|z_k|, |v_l| <= rho`` (a tenth of them
    with coordinates pushed to the faces, where maxima usually sit) and each is
    tried at every ``alpha`` of the grid; the components are evaluated with NumPy
    (``sympy.lambdify``).  The bound checked for component ``i`` is
    ``min(M, M_i)`` times ``(1 + rtol)`` (floating-point slack).

    Examples
    --------
    >>> from dataclasses import replace
    >>> from designer import analyze, load_model
    >>> a = analyze(load_model("diffdrive"))
    >>> cert = analysis_certificate(a)
    >>> sample_violations(a.residual, cert, n_points=1000).ok
    True
    >>> small = replace(cert, M=cert.M / 10, components=tuple(m and m / 10 for m in cert.components))
    >>> sample_violations(a.residual, small, n_points=1000).ok
    False
    """
    if not (isinstance(n_points, int) and n_points >= 1):
        raise SettingsError(f"n_points must be a positive integer, got {n_points!r}.")
    grid = np.asarray(DEFAULT_ALPHAS if alphas is None else alphas, dtype=float)
    if grid.ndim != 1 or grid.size == 0 or np.any(grid <= 0) or np.any(grid > 1):
        raise SettingsError("alphas must be a non-empty sequence of numbers in (0, 1].")
    rng = np.random.default_rng(seed)
    states, inputs = tuple(residual.states), tuple(residual.inputs)
    variables = states + inputs
    weights = [float(sp.nsimplify(w)) for w in residual.r] + [float(sp.nsimplify(w)) for w in residual.s]
    subs = dict(certificate.parameter_values)
    rho = float(certificate.rho)
    X = rng.uniform(-rho, rho, size=(n_points, len(variables)))
    n_face = n_points // 10
    if n_face:
        snap = rng.random((n_face, len(variables))) < 0.5
        X[:n_face][snap] = np.sign(X[:n_face][snap]) * rho
    violations = 0
    max_ratio: list[float | None] = []
    examples: list[tuple[int, float, dict, float, float]] = []
    for i, comp in enumerate(residual.components):
        K = certificate.exponents[i]
        Mi = certificate.components[i]
        if K is None or Mi is None:
            max_ratio.append(None)
            continue
        bound = min(certificate.M, Mi) * (1 + rtol)
        expr = _exact(sp.sympify(comp).xreplace(subs))
        fn = sp.lambdify(variables, expr, modules="numpy")
        worst = 0.0
        for a in grid:
            scaled = [X[:, k] * a ** weights[k] for k in range(len(variables))]
            with np.errstate(all="ignore"):
                val = np.asarray(fn(*scaled), dtype=float)
            val = np.broadcast_to(val, (n_points,))
            ratio = np.abs(val) / a ** float(K)
            ratio = np.where(np.isfinite(ratio), ratio, np.inf)  # a pole inside the box violates (4)
            worst = max(worst, float(np.max(ratio)))
            over = np.flatnonzero(ratio > bound)
            violations += over.size
            for p in over[: max(0, 10 - len(examples))]:
                examples.append((i, float(a), {v.name: float(X[p, k]) for k, v in enumerate(variables)}, float(ratio[p]), bound))
        max_ratio.append(worst)
    return SampleReport(
        n_points=n_points,
        alphas=tuple(float(a) for a in grid),
        violations=int(violations),
        max_ratio=tuple(max_ratio),
        examples=tuple(examples),
    )
