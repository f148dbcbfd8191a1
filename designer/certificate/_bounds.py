"""A certified bound of one residual component of (4) (theory note, Section 6).

Fix a component, write ``f(a) = R_i(Lambda_a z, Delta_a v)`` and ``K = r_i + tau + eta``.
All Taylor coefficients of ``f`` below ``a^K`` vanish identically (``eta`` does not
exceed the margin ``order_i - r_i - tau``), so Taylor's theorem with the integral
remainder gives the exact identity

    ``f(a) / a^K = int_0^1 K (1 - s)^(K-1) phi(s a) ds``,   ``phi = f^(K) / K!``.

The weight ``K (1 - s)^(K-1)`` puts most of the mass near ``s = 0``, so splitting
``[0, 1]`` into cells and bounding ``|phi|`` on each cell (``a``-cell times box) gives a
bound of ``sup |f(a)| / a^K`` close to the true one (the plain Lagrange bound
``sup_{[0,1]} |phi|`` would be far off where ``phi`` grows, e.g. near a pole of
``tan``).  ``phi`` is enclosed with ball arithmetic (python-flint's ``arb_series``:
Taylor arithmetic in ``a`` with interval coefficients, ``_interval``) over the
whitelisted functions; the box is bisected adaptively (on the widest variable that enters
nonlinearly) until the bound is within a tolerance of point values or a bounded number
of pieces is used.  Every rounding is outward, so the constants are rigorous.
"""

from __future__ import annotations

import heapq
import itertools
import math
from fractions import Fraction
from typing import Any, Sequence

import numpy as np
import sympy as sp

from ..errors import VerificationError
from ._interval import _ball, _finite, _flint, _low, _Ops, _point, _Program, _up


def _nonlinear_variables(expr: sp.Expr, variables: Sequence[sp.Symbol]) -> list[int]:
    """Indices of the variables that enter ``expr`` nonlinearly (worth bisecting)."""
    return [i for i, v in enumerate(variables) if v in sp.diff(expr, v).free_symbols]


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
