"""Ball-arithmetic evaluator over the whitelisted functions of the model parser.

A SymPy expression is compiled once (:class:`_Program`) and run on python-flint's ``arb``
balls or on ``arb_series`` (Taylor arithmetic in ``a`` with interval coefficients) through
:class:`_Ops`.  Every rounding is outward, so what comes out encloses every value; a ball
that reaches a singularity (a pole of ``tan``, a division by a ball containing zero, ...)
comes out non-finite, which the callers treat as "unbounded".  flint is imported on first
use (:func:`_flint`).
"""

from __future__ import annotations

import contextlib
import math
from fractions import Fraction
from typing import Any, Sequence

import sympy as sp

from ..errors import SettingsError


def _flint():
    try:
        import flint
    except ImportError as exc:  # pragma: no cover - a declared dependency
        raise SettingsError(
            "certified residual constants need python-flint; install it with `pip install python-flint`."
        ) from exc
    return flint


@contextlib.contextmanager
def _series_length(length: int):
    """Let flint's series arithmetic keep ``length`` terms (``flint.ctx.cap``, 10 by default,
    silently truncates every series operation; a truncated coefficient would read as zero)."""
    flint = _flint()
    old = flint.ctx.cap
    flint.ctx.cap = max(old, int(length))
    try:
        yield
    finally:
        flint.ctx.cap = old


_UNARY = ("sin", "cos", "tan", "exp", "log", "atan", "sinh", "cosh", "tanh")


class _Program:
    """A SymPy expression (or a list of them) compiled to straight-line code over arb or
    arb_series values.

    A list of expressions (a function and its partial derivatives) shares its common
    subexpressions: each distinct subexpression is computed once per run, and :meth:`run`
    returns the list of values.

    Only the whitelist of the model parser is accepted: ``+ * **`` (integer and
    rational exponents), rationals, ``pi``, ``E``, ``sin cos tan exp log sqrt atan atan2
    sinh cosh tanh Abs``.  ``tan`` over a ball that reaches a pole, a division by a
    ball containing zero, ``log`` or ``sqrt`` of a ball reaching zero come out as
    non-finite balls, which the callers treat as "unbounded".
    """

    def __init__(self, expr, variables: Sequence[sp.Symbol]):
        # constants become balls once, here: converting a SymPy Rational on every run (hashing it
        # to find a cached ball) took an eighth of the certificate's time on large residuals
        flint = _flint()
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
                instr = ("const", _arb_rational(sp.Rational(e)), ())
            elif e is sp.pi:
                instr = ("const", flint.arb.pi(), ())
            elif e is sp.E:
                instr = ("const", flint.arb.const_e(), ())
            elif e.is_Float:
                instr = ("const", _arb_rational(sp.Rational(str(e))), ())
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

        self.many = isinstance(expr, (list, tuple))
        self.results = [visit(sp.sympify(e)) for e in (expr if self.many else [expr])]
        self.result = self.results[0]

    def with_partials(self, slots: Sequence[int], value: bool = True) -> "_Program":
        """A program for ``[f, df/dx_k for k in slots]`` (without ``f`` if not ``value``), ``f`` this
        program's (first) result.

        Forward differentiation of the straight-line code: each instruction gets one for its
        partial in ``x_k``, by the rules of the whitelisted functions.  Evaluated in ball
        arithmetic, these enclose the partials like any expression for them; the symbolic
        partials (``sympy.diff``) of a residual of 2000 operations in 15 variables took seconds
        each.  An ``Abs`` or ``log`` argument is nonzero (positive) on the box, which the
        admissible radius ensures.
        """
        code = list(self.code)
        seen: dict[tuple, int] = {}
        consts: dict[sp.Rational, int] = {}

        def emit(op: str, data, args: tuple) -> int:
            key = (op, data, args)
            if key not in seen:
                code.append((op, data, args))
                seen[key] = len(code) - 1
            return seen[key]

        def const(q) -> int:
            q = sp.Rational(q)
            if q not in consts:
                code.append(("const", _arb_rational(q), ()))
                consts[q] = len(code) - 1
            return consts[q]

        def mul(*args) -> int:
            return emit("mul", None, tuple(args)) if len(args) > 1 else args[0]

        def add(*args) -> int:
            return emit("add", None, tuple(args)) if len(args) > 1 else args[0]

        def neg(a: int) -> int:
            return mul(const(-1), a)

        def inv(a: int) -> int:
            return emit("powi", -1, (a,))

        results = [self.result] if value else []
        n = len(self.code)
        for k in slots:
            d: list[int | None] = []
            for i, (op, data, args) in enumerate(self.code[:n]):
                ds = [d[a] for a in args]
                x = args[0] if args else None
                dx = ds[0] if ds else None
                if op == "var":
                    out = const(1) if data == k else None
                elif op == "const" or all(t is None for t in ds):
                    out = None
                elif op == "add":
                    out = add(*[t for t in ds if t is not None])
                elif op == "mul":
                    out = add(*[mul(*args[:j], *args[j + 1:], t) for j, t in enumerate(ds) if t is not None])
                elif op == "powi":
                    m = data
                    if m == 0:
                        out = None
                    else:
                        out = mul(const(m), dx) if m == 1 else mul(const(m), emit("powi", m - 1, (x,)), dx)
                elif op == "sqrt":
                    out = mul(const(sp.Rational(1, 2)), emit("rsqrt", None, (x,)), dx)
                elif op == "rsqrt":
                    out = mul(const(sp.Rational(-1, 2)), emit("powi", 3, (i,)), dx)
                elif op == "exp":
                    out = mul(i, dx)
                elif op == "log":
                    out = mul(inv(x), dx)
                elif op == "sin":
                    out = mul(emit("cos", None, (x,)), dx)
                elif op == "cos":
                    out = mul(const(-1), emit("sin", None, (x,)), dx)
                elif op == "tan":
                    out = mul(add(const(1), emit("powi", 2, (i,))), dx)
                elif op == "tanh":
                    out = mul(add(const(1), neg(emit("powi", 2, (i,)))), dx)
                elif op == "atan":
                    out = mul(inv(add(const(1), emit("powi", 2, (x,)))), dx)
                elif op == "sinh":
                    out = mul(emit("cosh", None, (x,)), dx)
                elif op == "cosh":
                    out = mul(emit("sinh", None, (x,)), dx)
                elif op == "abs":
                    out = mul(x, inv(i), dx)  # d|x| = x / |x| dx, the argument nonzero on the box
                elif op == "atan2":
                    yy, xx = args
                    dy, dxx = ds
                    num = add(*([mul(xx, dy)] if dy is not None else []), *([neg(mul(yy, dxx))] if dxx is not None else []))
                    out = mul(num, inv(add(emit("powi", 2, (xx,)), emit("powi", 2, (yy,)))))
                elif op == "powg":  # a^b = exp(b log a): its derivative a^b (b' log a + b a' / a)
                    a_, b_ = args
                    da, db = ds
                    parts = ([mul(db, emit("log", None, (a_,)))] if db is not None else []) + (
                        [mul(b_, da, inv(a_))] if da is not None else [])
                    out = mul(i, add(*parts))
                else:  # pragma: no cover - every whitelisted instruction is above
                    raise SettingsError(f"cannot differentiate the instruction {op!r} of the certificate's program.")
                d.append(out)
            r = d[self.result]
            results.append(const(0) if r is None else r)
        prog = object.__new__(_Program)
        prog.expr, prog.variables, prog.code = self.expr, self.variables, code
        # a list of values, as for a list of expressions; a single partial alone is one value
        prog.many, prog.results, prog.result = value or len(slots) != 1, results, results[0]
        return prog

    def run(self, values: Sequence[Any], ops: "_Ops") -> Any:
        regs: list[Any] = []
        for op, data, args in self.code:
            # the most frequent instructions first (products, then sums)
            if op == "mul":
                acc = regs[args[0]]
                for a in args[1:]:
                    acc = acc * regs[a]
                regs.append(acc)
            elif op == "add":
                acc = regs[args[0]]
                for a in args[1:]:
                    acc = acc + regs[a]
                regs.append(acc)
            elif op == "const":  # a ball made when the program was compiled (arb_series accepts it)
                regs.append(data)
            elif op == "var":
                regs.append(values[data])
            elif op == "powi":
                regs.append(ops.powi(regs[args[0]], data))
            elif op == "powg":
                regs.append(ops.exp(ops.log(regs[args[0]]) * regs[args[1]]))
            elif op == "atan2":
                regs.append(ops.atan2(regs[args[0]], regs[args[1]]))
            else:
                regs.append(getattr(ops, op)(regs[args[0]]))
        if self.many:
            return [regs[i] for i in self.results]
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
        if not (self.series and isinstance(x, self.flint.arb_series)):
            if n % 2 == 0 and x.contains(0):
                # the exact range of an even power of a ball around zero
                return arb(0).union(x.abs_upper() ** n)
            if n > 1 and x.is_finite():
                # x^n is monotone on each side of zero: the powers of the ends (repeated ball
                # products would widen a wide ball, [1/2, 3/4]^5 would reach below zero)
                return (x.lower() ** n).union(x.upper() ** n)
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
                return self.flint.arb.atan2(y, x)
            return self.flint.arb.nan()
        pi = self.pi()
        if vx > 0:
            return (y * x.inv()).atan()
        if vy > 0:
            return pi / 2 - (x * y.inv()).atan()
        if vy < 0:
            return -pi / 2 - (x * y.inv()).atan()
        return self._nan_like(x)


def _arb_rational(q: sp.Rational):
    """The ball of an exact rational (a point when it is dyadic and fits, else a tight ball)."""
    flint = _flint()
    return flint.arb(flint.fmpq(int(q.p), int(q.q)))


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
