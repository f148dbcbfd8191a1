"""A sampled check of the certificate of (4): a search for violations, not a proof.

:func:`sample_violations` evaluates the residual with NumPy at random points of the box and
a grid of ``alpha``; a constant that is too small is caught (the tests do exactly that).

Floats lose the residual at small ``alpha``: ``R_i(Lambda_a z, Delta_a v)`` is a sum of terms of
order ``a^(r_i)`` or lower that cancel down to ``a^(r_i + tau + eta)`` and beyond, so for a long
trailer chain at ``a = 10^-3`` the rounding error divided by ``a^K`` is in the hundreds.  A float
value is therefore only taken once mpmath, at :data:`CHECK_DIGITS` digits (independent of the
ball arithmetic of the certificate), agrees with it: at each ``alpha`` the largest values are
re-evaluated, and where they disagree the floats at that ``alpha`` are replaced by the re-evaluated
values; a point over the bound counts as a violation only once mpmath confirms it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import sympy as sp

from ..errors import SettingsError
from ._exact import _exact
from ._result import ResidualCertificate
from ._search import ascend, ratio_function


CHECK_DIGITS = 40
"""Decimal digits of the mpmath re-evaluation of the largest sampled values."""

CHECKED = 4
"""Values re-evaluated with mpmath per ``alpha`` and component (besides the violations)."""

MAX_CHECKS = 200
"""At most this many violations re-evaluated per component (beyond them, the float count stands)."""


def _exact_ratio(mfn, point, alpha: float, weights, K) -> float:
    """``|R(a^w x)| / a^K`` at ``CHECK_DIGITS`` digits, the float inputs taken as exact."""
    import mpmath

    with mpmath.workdps(CHECK_DIGITS):
        a = mpmath.mpf(float(alpha))
        args = [mpmath.mpf(float(x)) * a ** (mpmath.mpf(w.p) / w.q) for x, w in zip(point, weights)]
        val = abs(mpmath.mpmathify(mfn(*args)))
        return float(val / a ** (mpmath.mpf(K.p) / K.q))


def _agrees(x: float, y: float) -> bool:
    return abs(x - y) <= 1e-6 * max(abs(x), abs(y), 1e-300)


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
    tried at every ``alpha`` of the grid; then a coordinate search (in the box and in
    ``alpha``) starts from the eight largest; the components are evaluated with NumPy
    (``sympy.lambdify``).  The bound checked for component ``i`` is
    ``min(M, M_i)`` times ``(1 + rtol)`` (floating-point slack).

    Examples
    --------
    >>> from dataclasses import replace
    >>> from designer import analyze, load_model
    >>> from designer.certificate import analysis_certificate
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
    exact_w = [sp.Rational(sp.nsimplify(w)) for w in (*residual.r, *residual.s)]
    weights = [float(w) for w in exact_w]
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
        K = sp.Rational(K)
        bound = min(certificate.M, Mi) * (1 + rtol)
        expr = _exact(sp.sympify(comp).xreplace(subs))
        fn = sp.lambdify(variables, expr, modules="numpy")
        mfn = sp.lambdify(variables, expr, modules="mpmath")

        def exact(point, alpha):
            try:
                return _exact_ratio(mfn, point, alpha, exact_w, K)
            except (ZeroDivisionError, ValueError, OverflowError):  # at a pole
                return math.inf

        worst = 0.0
        checks = 0
        best, best_alpha = np.zeros(n_points), np.ones(n_points)
        for a in grid:
            scaled = [X[:, k] * a ** weights[k] for k in range(len(variables))]
            with np.errstate(all="ignore"):
                val = np.asarray(fn(*scaled), dtype=float)
            val = np.broadcast_to(val, (n_points,))
            ratio = np.abs(val) / a ** float(K)
            ratio = np.where(np.isfinite(ratio), ratio, np.inf)  # a pole inside the box violates (4)
            # the largest floats at this alpha, re-evaluated: if they disagree, rounding dominates here
            top = np.argsort(-np.where(np.isfinite(ratio), ratio, -1.0))[:CHECKED]
            confirmed = [exact(X[p], a) for p in top]
            if all(_agrees(c, float(ratio[p])) for c, p in zip(confirmed, top)):
                finite = np.where(np.isfinite(ratio), ratio, 0.0)
                over = np.flatnonzero(ratio > bound)
                worst = max(worst, float(np.max(ratio)))
            else:
                finite = np.zeros(n_points)
                finite[top] = confirmed
                over = np.flatnonzero(ratio > bound)
                over = over[np.argsort(-ratio[over])][: max(0, MAX_CHECKS - checks)]
                checks += over.size
                values = np.array([exact(X[p], a) for p in over])
                over = over[values > bound] if over.size else over
                finite[over] = values[values > bound] if over.size else finite[over]
            worst = max(worst, float(np.max(finite)))
            best_alpha = np.where(finite > best, a, best_alpha)
            best = np.maximum(best, finite)
            violations += over.size
            for p in over[: max(0, 10 - len(examples))]:
                examples.append((i, float(a), {v.name: float(X[p, k]) for k, v in enumerate(variables)},
                                 float(ratio[p]), bound))
        # then a local search from the largest values seen (maxima sit on faces, between grid values of alpha)
        g = ratio_function(fn, weights, float(K))
        starts = np.argsort(-best)[:8]
        with np.errstate(all="ignore"):
            Y, b, val = ascend(g, X[starts], best_alpha[starts], rho)
        for p in range(len(val)):
            if not np.isfinite(val[p]) or val[p] <= worst:
                continue
            value = exact(Y[p], b[p])  # the search may have climbed into rounding noise
            worst = max(worst, value)
            if value > bound:
                violations += 1
                if len(examples) < 10:
                    examples.append((i, float(b[p]), {v.name: float(Y[p, k]) for k, v in enumerate(variables)},
                                     value, bound))
        max_ratio.append(worst)
    return SampleReport(
        n_points=n_points,
        alphas=tuple(float(a) for a in grid),
        violations=int(violations),
        max_ratio=tuple(max_ratio),
        examples=tuple(examples),
    )
