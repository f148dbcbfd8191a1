"""A certified bound of one residual component of (4) (theory note, Section 6), by branch and bound.

Fix a component, write ``f(b, x) = R_i(b^e1 x1, ..., b^ed xd)`` (``a = b^q`` makes every
weight an integer) and ``K = q (r_i + tau + eta)``.  All Taylor coefficients of ``f`` in
``b`` below ``b^K`` vanish identically (``eta`` does not exceed the margin
``order_i - r_i - tau``), so ``g = f / b^K`` is analytic on ``[0, 1] x box`` and (4) asks
for ``M_i >= sup |g|``.  The supremum is bounded by interval branch and bound over pieces
``[b0, b1] x X`` of ``[0, 1] x box``:

* the *Taylor form*: by Taylor's theorem with the Lagrange remainder,
  ``g(b, x) = sum_{m<P} c_{K+m}(x) b^m + c_{K+P}(xi, x) b^P`` with ``xi in [0, b]``; the
  ``c_j`` are the Taylor coefficients of ``f`` (python-flint's ``arb_series``: Taylor
  arithmetic in ``b`` with ball coefficients), at ``b = 0`` in centred form over ``X``
  (with their gradients) and over the ball ``[0, b1]`` for the remainder.  The cancellation
  of the orders below ``K`` is exact here, which no evaluation of ``f / b^K`` at ``b > 0``
  achieves;
  Used for ``b0 = 0`` and ``b1 <= TAYLOR_UPTO`` only, unless it is no wider than the direct form
  beyond;
* the *direct form* (wherever ``b0 > 0``, intersected with the Taylor form): ``f / b^K``
  in natural and in centred form in ``(b, x)`` (the mean-value form with interval gradients),
  and in Hansen's form (successive mean values: the derivative in ``b`` along ``x = xc``, the
  one in ``x_k`` over a box where only ``x_1 .. x_k`` are intervals), far tighter where the
  terms of the residual cancel.

Where both forms apply, a Taylor form whose bound on a piece is more than ``DOMINANCE`` times
the direct form's is not computed again on that piece's parts (for a generic 12-state system the
direct form is 10^8 times tighter from ``b = 1/8`` on; for the car with 5 trailers the Taylor form
is 10^5 times tighter on ``[1/8, 1/4]``, and the direct form 10^6 times tighter on ``[7/8, 1]``).

``sup |g| = max(sup g, sup -g)``: a piece whose enclosure of ``g`` contains zero becomes two
one-sided pieces (for ``g`` and for ``-g``), each bounded by one end of the enclosure.  A
one-sided piece on which ``g`` is monotone in a coordinate (its gradient enclosure has a
sign) is replaced by the face where the maximum must sit (the monotonicity test of
interval global optimisation), which removes that coordinate.  Otherwise the piece is
bisected on the coordinate whose width costs the enclosure most.  Pieces whose bound is
below a value ``|g|`` attained at a point (confirmed in ball arithmetic; a floating-point
search, ``_search``, finds a good one first) cannot raise the supremum and are set aside.
The certified bound is the largest bound over all pieces, those set aside included, so it
is rigorous whatever the search found.  Every rounding is outward.
"""

from __future__ import annotations

import heapq
import itertools
import math
from fractions import Fraction
from typing import Callable, Sequence

import numpy as np
import sympy as sp

from ..errors import VerificationError
from ._interval import _ball, _finite, _flint, _low, _Ops, _point, _Program, _series_length


TAYLOR_UPTO = Fraction(1, 2)
"""Pieces ``[b0, b1]`` with ``b1`` up to this use the Taylor form at ``b = 0``; beyond, only for a
component whose Taylor form on ``[TAYLOR_UPTO, 1]`` over its first boxes is not wider than
``TAYLOR_FAR`` times the direct form (a residual polynomial in ``b`` of low degree, whose
remainder vanishes; for the trailers the Lagrange remainder over ``[0, 1]`` is ``10^10`` times
the value, as the weights raise the Taylor coefficients of ``b -> R_i(b^e x)``)."""

TAYLOR_FAR = 2.0

TAYLOR, DIRECT = 1, 2
"""The forms of a piece (bits of :attr:`_Piece.forms`)."""

DOMINANCE = 8.0
"""A Taylor form whose bound on a piece exceeds the direct form's by this factor is not computed on
the piece's parts (the intersection gains nothing worth its evaluation there).  The direct form is
always kept: the Lagrange remainder over ``[0, b1]`` does not shrink with the box, so only the
direct form tightens as a piece with ``b0 > 0`` shrinks."""

CACHE_SIZE = 4096
"""Boxes whose Taylor coefficients :meth:`_ComponentBound._taylor` keeps for their pieces' halves in ``b``."""

HANSEN = True
"""Intersect the direct form with Hansen's successive mean-value form (one more gradient run per
free variable; about half the pieces for the trailers)."""


def _lo(x) -> float:
    """A float ``<=`` every point of the arb ``x`` (``-inf`` for a non-finite ball)."""
    return math.nextafter(float(x.lower()), -math.inf) if _finite(x) else -math.inf


def _hi(x) -> float:
    """A float ``>=`` every point of the arb ``x`` (``inf`` for a non-finite ball)."""
    return math.nextafter(float(x.upper()), math.inf) if _finite(x) else math.inf


def _meet(a, b):
    """The intersection of two enclosures of the same value (either alone if the other is not finite)."""
    if not _finite(a):
        return b
    if not _finite(b) or not a.overlaps(b):
        return a
    return a.intersection(b)


def _one_sided(g, sign: int) -> float:
    """The bound an enclosure ``g`` gives a piece of this sign (``inf`` for a non-finite ball)."""
    if sign > 0:
        return _hi(g)
    if sign < 0:
        return -_lo(g)
    return max(-_lo(g), _hi(g))


def _horner(coeffs, x):
    acc = coeffs[-1]
    for c in reversed(coeffs[:-1]):
        acc = acc * x + c
    return acc


class _Piece:
    """``[b0, b1] x box`` with the sign bounded (``+1``: ``sup g``, ``-1``: ``sup -g``, ``0``: ``sup |g|``)."""

    __slots__ = ("b0", "b1", "box", "sign", "lo", "hi", "grads", "smear", "forms")

    def __init__(self, b0, b1, box, sign, lo, hi, grads, smear, forms=TAYLOR | DIRECT):
        self.b0, self.b1, self.box, self.sign = b0, b1, box, sign
        self.lo, self.hi, self.grads, self.smear = lo, hi, grads, smear
        self.forms = forms  # the forms worth computing on the parts of this piece

    @property
    def bound(self) -> float:
        if self.sign > 0:
            return self.hi
        if self.sign < 0:
            return -self.lo
        return max(-self.lo, self.hi)


class _ComponentBound:
    """A certified upper bound of ``sup_{b in [0, 1], x in roots} |f(b, x)| / b^K`` (module docstring).

    ``roots`` are boxes (per variable a pair ``(lo, hi)`` of fractions; a pair with
    ``lo == hi`` fixes that variable, as the vertices of an affine input do).  ``grads`` of
    the free variables come from one program with ``f`` (common subexpressions computed
    once).  :meth:`refine` spends evaluations, :meth:`certified` is the rigorous bound at
    any time, :attr:`lower` the largest ``|g|`` confirmed at a point.
    """

    P = 6  # order of the Taylor form in b

    def __init__(self, expr: sp.Expr, variables, exponents, K: int, rho: Fraction, roots: Sequence,
                 cells: int = 8, tick: Callable[[int], None] | None = None):
        self.cuts = [Fraction(k, cells) for k in range(cells + 1)]
        self.flint = _flint()
        self.variables = tuple(variables)
        self.exponents = tuple(int(e) for e in exponents)
        self.K = int(K)
        self.rho = rho
        self.roots = [tuple(r) for r in roots]
        d = len(self.variables)
        self.free = [k for k in range(d) if any(r[k][0] != r[k][1] for r in self.roots)]
        self.prog = _Program(expr, self.variables)
        # f and its partials in one program (their common subexpressions once), and each partial alone
        self.both = self.prog.with_partials(self.free)
        self.partials = [self.prog.with_partials([k], value=False) for k in self.free]
        self.sops = _Ops(series=True)
        self.pops = _Ops(series=False)
        self.zero = _point(Fraction(0))
        self.evaluations = 0
        self.lower = 0.0
        self.point: tuple | None = None
        self.tick = tick or (lambda n: None)
        self.tiny = rho / 2**30
        self.heap: list = []
        self.counter = itertools.count()
        self.aside = 0.0  # the largest bound of a piece set aside (below the attained value)
        self.frozen: list[_Piece] = []  # pieces too small to split
        self.taylor_far = False  # the Taylor form beyond TAYLOR_UPTO too (decided in start)
        self.memo: dict = {}  # Taylor coefficients per box (and remainders per box and b1), see _taylor
        self.odd = all(all(r[k][0] == -r[k][1] for k in self.free) for r in self.roots) and _is_odd(
            expr, [self.variables[k] for k in self.free], self.prog)

    # -- ball arithmetic ----------------------------------------------------------------------
    def _jets(self, prog: _Program, t0, xs, length: int, extra: int = 0) -> list[list]:
        """Taylor coefficients in ``b`` about ``t0`` of ``b^extra f`` (and of ``df/dx_k``)."""
        flint = self.flint
        t = flint.arb_series([t0, 1], prec=length)
        powers: dict[int, object] = {}

        def power(e: int):
            if e not in powers:
                powers[e] = self.sops.powi(t, e)
            return powers[e]

        self.evaluations += 1
        with _series_length(length):
            values = [power(e) * x for x, e in zip(xs, self.exponents)]
            outs = prog.run(values, self.sops)
            outs = outs if prog.many else [outs]
            series = []
            for i, o in enumerate(outs):
                e = extra + (self.exponents[self.free[i - 1]] if i else 0)
                if e:
                    o = o * power(e)
                if not isinstance(o, flint.arb_series):
                    o = flint.arb_series([o], prec=length)
                series.append(o)
        res = []
        for o in series:
            if o.prec < length:  # pragma: no cover - guarded by _series_length
                raise VerificationError(f"a Taylor series was truncated to {o.prec} < {length} terms.")
            c = list(o.coeffs())
            res.append(c + [flint.arb(0)] * (length - len(c)))
        return res

    def _value(self, b: Fraction, x) -> object:
        """``g(b, x)`` at a point (``b > 0``), as a ball."""
        self.evaluations += 1
        bb = _point(b)
        values = [_point(v) * bb**e for v, e in zip(x, self.exponents)]
        return (self.zero + self.prog.run(values, self.pops)) / bb**self.K

    def _confirm(self, b: Fraction, x) -> None:
        if b > 0:
            low = _low(self._value(b, x))
            if low > self.lower:
                self.lower, self.point = low, (b, tuple(x))

    def _taylor(self, b0, b1, box):
        K, P, L = self.K, self.P, self.K + self.P + 1
        X = [_ball(lo, hi) for lo, hi in box]
        xc = [(lo + hi) / 2 for lo, hi in box]
        half = [_ball(-(box[k][1] - box[k][0]) / 2, (box[k][1] - box[k][0]) / 2) for k in self.free]
        # the coefficients at b = 0 depend on the box only, the remainder on the box and b1: a piece
        # halved in b reuses them (a third of the splits of the trailers are in b)
        near = self._cached(("near", box), lambda: (self._jets(self.both, self.zero, X, L),
                                                    self._jets(self.prog, self.zero, [_point(v) for v in xc], L)[0]))
        nat, cpt = near
        coef = []
        for m in range(P):
            j = K + m
            cen = cpt[j]
            for i in range(len(self.free)):
                cen = cen + nat[1 + i][j] * half[i]
            coef.append(_meet(nat[0][j], cen))
        B = _ball(b0, b1)
        if b1 > 0:
            # the coefficients over the ball [0, b1] from order K on: c_{K+p}(xi) is the Lagrange
            # remainder of the Taylor form of order p, for every p <= P; the orders are intersected
            # (a lower one wins where the higher coefficients grow faster than 1/b1, as the large
            # residuals' do)
            far = self._cached(("far", box, b1),
                               lambda: [f[K:K + P + 1] for f in self._jets(self.both, _ball(Fraction(0), b1), X, L)])
            g, grads = None, [None] * len(self.free)
            for p in range(P + 1):
                gp = _horner(coef[:p] + [far[0][p]], B)
                g = gp if g is None else _meet(g, gp)
                for i in range(len(self.free)):
                    gr = _horner([nat[1 + i][K + m] for m in range(p)] + [far[1 + i][p]], B)
                    grads[i] = gr if grads[i] is None else _meet(grads[i], gr)
            rem = [f[P] for f in far]
        else:
            rem = [self.flint.arb(0)] * (1 + len(self.free))
            g = _horner(coef + [rem[0]], B)
            grads = [_horner([nat[1 + i][K + m] for m in range(P)] + [rem[1 + i]], B) for i in range(len(self.free))]
        smear = [_hi(abs(gr * h)) for gr, h in zip(grads, half)]
        if b1 > b0:
            # the b-derivative of the Taylor polynomial over the piece, times its half width
            slope = _horner([m * coef[m] for m in range(1, P)] + [P * rem[0]], B)
            smear.append(_hi(abs(slope * _ball(-(b1 - b0) / 2, (b1 - b0) / 2))))
        else:
            smear.append(0.0)
        self._confirm(b1, xc)
        return g, grads, None, smear

    def _cached(self, key, make):
        value = self.memo.get(key)
        if value is None:
            if len(self.memo) >= CACHE_SIZE:
                self.memo.clear()  # a bounded memory; the recent pieces' halves come next anyway
            value = self.memo[key] = make()
        return value

    def _direct(self, b0, b1, box):
        K = self.K
        B = _ball(b0, b1)
        X = [_ball(lo, hi) for lo, hi in box]
        xc = [(lo + hi) / 2 for lo, hi in box]
        bc = (b0 + b1) / 2
        half = [_ball(-(box[k][1] - box[k][0]) / 2, (box[k][1] - box[k][0]) / 2) for k in self.free]
        Be = {e: self.pops.powi(B, e) for e in set(self.exponents) | {K}}
        self.evaluations += 1
        outs = self.both.run([x * Be[e] for x, e in zip(X, self.exponents)], self.pops)
        nat = (self.zero + outs[0]) / Be[K]
        grads = [(self.zero + o) * Be[self.exponents[k]] / Be[K] for o, k in zip(outs[1:], self.free)]
        gc = self._value(bc, xc)
        low = _low(gc)
        if low > self.lower:
            self.lower, self.point = low, (bc, tuple(xc))
        if b1 > b0:
            db = self._jets(self.prog, B, X, 2, extra=-K)[0][1]
            hb = _ball(b0 - bc, b1 - bc)
            # g(b, x) - g(bc, xc) = [g(b, x) - g(b, xc)] + [g(b, xc) - g(bc, xc)]: the second
            # difference needs the b-derivative only along x = xc (Hansen's form), far tighter
            # than over the whole box, where the cancellation of the residual's terms blows it up
            db_c = self._jets(self.prog, B, [_point(v) for v in xc], 2, extra=-K)[0][1]
        else:
            db = db_c = hb = self.flint.arb(0)
        cen = gc + db_c * hb
        for gr, h in zip(grads, half):
            cen = cen + gr * h
        if HANSEN:
            han = gc + db_c * hb
            cur = [_point(v) for v in xc]
            for i, k in enumerate(self.free):
                cur[k] = X[k]
                if i == len(self.free) - 1:
                    gr = grads[i]
                else:
                    self.evaluations += 1
                    out = self.partials[i].run([x * Be[e] for x, e in zip(cur, self.exponents)], self.pops)
                    gr = (self.zero + out) * Be[self.exponents[k]] / Be[K]
                han = han + gr * half[i]
            cen = _meet(cen, han)
        smear = [_hi(abs(gr * h)) for gr, h in zip(grads, half)] + [_hi(abs(db * hb))]
        return _meet(nat, cen), grads, db, smear

    def _evaluate(self, b0, b1, box, sign: int, cap: float = math.inf, allowed: int = TAYLOR | DIRECT) -> _Piece:
        taylor = b0 == 0 or b1 <= TAYLOR_UPTO or self.taylor_far
        direct = b0 > 0
        if taylor and direct and allowed != TAYLOR | DIRECT:
            taylor, direct = bool(allowed & TAYLOR), bool(allowed & DIRECT)
        forms = []
        if taylor:
            forms.append(self._taylor(b0, b1, box))
        if direct:
            forms.append(self._direct(b0, b1, box))
        keep = allowed  # with one form computed, the choice made before stands
        if len(forms) == 2:
            # a form far looser than the other on this piece will be on its parts as well
            bt, bd = _one_sided(forms[0][0], sign), _one_sided(forms[1][0], sign)
            # (the direct form is never dropped: it alone tightens as a piece with b0 > 0 shrinks)
            keep = DIRECT if bt > DOMINANCE * bd else TAYLOR | DIRECT
        g, grads, db, smear = forms[0]
        for g2, grads2, db2, smear2 in forms[1:]:
            # both forms enclose the same values: keep the intersection
            g = _meet(g, g2)
            grads = [_meet(a, b) for a, b in zip(grads, grads2)]
            db = db2
            smear = [min(a, b) for a, b in zip(smear, smear2)]
        glist = [(_lo(x), _hi(x)) for x in grads] + [(_lo(db), _hi(db)) if db is not None else (-math.inf, math.inf)]
        piece = _Piece(b0, b1, box, sign, _lo(g), _hi(g), glist, smear, keep)
        if piece.bound > cap:  # a piece is bounded by the bound of the piece it came from
            if sign > 0:
                piece.hi = cap
            elif sign < 0:
                piece.lo = -cap
            else:
                piece.lo, piece.hi = max(piece.lo, -cap), min(piece.hi, cap)
        return piece

    def _push(self, piece: _Piece) -> None:
        u = piece.bound
        if u <= self.lower:
            self.aside = max(self.aside, u)
        else:
            heapq.heappush(self.heap, (-u, next(self.counter), piece))

    # -- branch and bound ---------------------------------------------------------------------
    def start(self, hints: Sequence[tuple[float, Sequence[float]]] = ()) -> "_ComponentBound":
        """Evaluate the first pieces; ``hints`` are points ``(b, x)`` where ``|g|`` is large (from
        ``_search``), each confirmed in ball arithmetic (the largest confirmed value is kept)."""
        for b, x in hints:
            self._confirm(Fraction(b).limit_denominator(2**20) or Fraction(1, 2**20),
                          [Fraction(v).limit_denominator(2**20) for v in x])
        for root in self.roots:
            if not self.taylor_far:
                near = self._taylor(TAYLOR_UPTO, Fraction(1), root)[0]
                far = self._direct(TAYLOR_UPTO, Fraction(1), root)[0]
                self.taylor_far = _finite(near) and (not _finite(far) or near.rad() <= TAYLOR_FAR * far.rad())
        for root in self.roots:
            self._confirm(Fraction(1), [hi for _, hi in root])
            for b0, b1 in zip(self.cuts, self.cuts[1:]):
                self._push(self._evaluate(b0, b1, root, 0))
        return self

    def _collapse(self, p: _Piece) -> _Piece | None:
        """The face of a one-sided piece where its maximum sits, for the coordinates of constant
        monotonicity; ``None`` if there is none."""
        box, b0, b1 = list(p.box), p.b0, p.b1
        changed = False
        for i, k in enumerate(self.free):
            lo, hi = box[k]
            if lo == hi:
                continue
            glo, ghi = p.grads[i]
            # non-strict: g non-decreasing (gradient >= 0) already has its maximum on the upper face
            if glo >= 0 or ghi <= 0:
                increasing = glo >= 0
                box[k] = (hi, hi) if increasing == (p.sign > 0) else (lo, lo)
                changed = True
        glo, ghi = p.grads[-1]
        if b1 > b0 and (glo >= 0 or ghi <= 0):
            increasing = glo >= 0
            b0, b1 = (b1, b1) if increasing == (p.sign > 0) else (b0, b0)
            changed = True
        return _Piece(b0, b1, tuple(box), p.sign, p.lo, p.hi, p.grads, p.smear, p.forms) if changed else None

    def _split(self, p: _Piece) -> list[tuple] | None:
        """The two halves of ``p`` along the coordinate that costs its enclosure most."""
        options = [(p.smear[i], i) for i, k in enumerate(self.free) if p.box[k][1] - p.box[k][0] > self.tiny]
        if p.b1 - p.b0 > self.tiny:
            options.append((p.smear[-1], -1))
        if not options:
            return None
        if not all(math.isfinite(s) for s, _ in options) or max(s for s, _ in options) <= 0:
            # no usable estimate (a ball reached a singularity): the widest coordinate
            widths = [(p.box[self.free[i]][1] - p.box[self.free[i]][0] if i >= 0 else (p.b1 - p.b0) * self.rho, i)
                      for _, i in options]
            _, idx = max(widths)
        else:
            _, idx = max(options)
        if idx < 0:
            mid = (p.b0 + p.b1) / 2
            return [(p.b0, mid, p.box), (mid, p.b1, p.box)]
        k = self.free[idx]
        lo, hi = p.box[k]
        mid = (lo + hi) / 2
        return [(p.b0, p.b1, p.box[:k] + ((lo, mid),) + p.box[k + 1:]),
                (p.b0, p.b1, p.box[:k] + ((mid, hi),) + p.box[k + 1:])]

    def estimate(self) -> float:
        """The current bound (a float; :meth:`certified` gives it as an exact rational)."""
        top = -self.heap[0][0] if self.heap else 0.0
        return max([top, self.aside, self.lower, *(p.bound for p in self.frozen)])

    def refine(self, steps: int, rtol: float, target: float = 0.0, check: Callable[[], None] | None = None) -> int:
        """Spend up to ``steps`` evaluations; stop early once the bound is within ``1 + rtol``
        of the attained value or below ``target``.  Returns the evaluations spent."""
        spent = 0
        while self.heap and spent < steps:
            if check is not None:
                check()
            u = -self.heap[0][0]
            if u <= max(self.lower * (1 + rtol), target):
                break
            _, _, p = heapq.heappop(self.heap)
            if u <= self.lower:
                self.aside = max(self.aside, u)
                continue
            if p.sign == 0:
                if p.lo >= 0 or p.hi <= 0:
                    p.sign = 1 if p.lo >= 0 else -1
                    self._push(p)
                else:
                    # an odd g on a box symmetric in the free coordinates: sup -g = sup g there
                    for s in (1,) if self.odd else (1, -1):
                        self._push(_Piece(p.b0, p.b1, p.box, s, p.lo, p.hi, p.grads, p.smear, p.forms))
                continue
            face = self._collapse(p)
            if face is not None:
                self._push(self._evaluate(face.b0, face.b1, face.box, p.sign, cap=u, allowed=p.forms))
                spent += 1
                self.tick(1)
                continue
            halves = self._split(p)
            if halves is None:
                self.frozen.append(p)
                continue
            for b0, b1, box in halves:
                self._push(self._evaluate(b0, b1, box, p.sign, cap=u, allowed=p.forms))
                spent += 1
                self.tick(1)
        return spent

    def certified(self) -> Fraction:
        """The rigorous bound from the current pieces (an exact rational)."""
        bound = self.estimate()
        if not math.isfinite(bound):
            raise VerificationError(
                "could not bound the residual on the box: the bound is beyond floating point (a large factor inside "
                "a function, as in sin(1e50*x) or exp(1000*x), makes the Taylor coefficients overflow) or a ball "
                "reached a singularity; rescale the model (other units), choose a smaller rho (--rho) or raise "
                "subdivisions."
            )
        return Fraction(bound)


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
        with _series_length(L):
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


def _is_odd(expr: sp.Expr, variables: Sequence[sp.Symbol], prog: _Program | None = None) -> bool:
    """Whether ``expr(-x) = -expr(x)`` in ``variables`` (the others held), proved symbolically.

    A test at a few rational points in ball arithmetic first (``prog``, the program of ``expr``
    over its variables; a sum ``f(x) + f(-x)`` whose ball excludes zero disproves oddness);
    ``False`` whenever the symbolic check does not reduce to zero, which only costs speed.
    """
    if not variables:
        return False
    rng = np.random.default_rng(3)
    prog = prog or _Program(expr, sorted(expr.free_symbols, key=str))
    ops = _Ops(series=False)
    flip = [v in set(variables) for v in prog.variables]
    for _ in range(3):
        x = [Fraction(int(rng.integers(-97, 98)), 97) for _ in prog.variables]
        here = prog.run([_point(v) for v in x], ops)
        there = prog.run([_point(-v if f else v) for v, f in zip(x, flip)], ops)
        if not (here + there).contains(0):
            return False
    flipped = expr.xreplace({v: -v for v in variables})
    return sp.expand(flipped + expr) == 0


MAX_VERTICES = 16
"""At most this many vertex boxes per component (``2^m`` for ``m`` affine variables)."""


def _degree(expr: sp.Expr, variables: set, memo: dict | None = None) -> float:
    """An upper bound of the total degree of ``expr`` in ``variables`` read off its tree (``inf``
    where they sit inside a function or a negative power); exact for the sums of products the
    residuals are, and cheap where ``sympy.diff`` of a large residual takes seconds."""
    memo = {} if memo is None else memo
    if expr in memo:
        return memo[expr]
    if expr in variables:
        deg = 1.0
    elif not expr.args:
        deg = 0.0
    elif expr.is_Add:
        deg = max(_degree(a, variables, memo) for a in expr.args)
    elif expr.is_Mul:
        deg = sum(_degree(a, variables, memo) for a in expr.args)
    elif expr.is_Pow and expr.args[1].is_Integer and expr.args[1] > 0:
        deg = int(expr.args[1]) * _degree(expr.args[0], variables, memo)
    else:
        deg = 0.0 if all(_degree(a, variables, memo) == 0 for a in expr.args) else math.inf
    memo[expr] = deg
    return deg


def _vertex_roots(expr: sp.Expr, variables: Sequence[sp.Symbol], rho: Fraction, prefer: Sequence[int] = ()) -> list:
    """The root boxes of a component: the variables it is jointly affine in fixed at the vertices.

    ``|C(x') + sum_l v_l g_l(x')|`` is convex in ``v``, so its supremum over ``|v_l| <= rho`` sits
    at a vertex ``v_l = +-rho`` (the scaling ``v_l -> b^e_l v_l`` keeps the form affine).  For the
    driftless residual ``R = G v - h``, linear in the inputs, ``C = 0`` and a vertex and its
    negative give the same ``|R|``: ``2^(m-1)`` boxes.  The variables in ``prefer`` are tried first.
    """
    order = list(prefer) + [k for k in range(len(variables)) if k not in prefer]
    chosen: list[int] = []
    for k in order:
        # jointly affine in the chosen variables and this one (no square, no product of two of them)
        if _degree(expr, {variables[j] for j in (*chosen, k)}) > 1:
            continue
        if 2 ** len(chosen) >= MAX_VERTICES:
            break
        chosen.append(k)
    full = [(-rho, rho)] * len(variables)
    if not chosen:
        return [tuple(full)]
    linear = expr.xreplace({variables[k]: 0 for k in chosen}) == 0
    roots = []
    for signs in itertools.product((1, -1), repeat=len(chosen)):
        if linear and signs[0] < 0:
            continue
        box = list(full)
        for s, k in zip(signs, chosen):
            box[k] = (s * rho, s * rho)
        roots.append(tuple(box))
    return roots
