"""A floating-point search for large values of ``|R_i(Lambda_a z, Delta_a v)| / a^K`` (not a proof).

Random points of the box (half of them pushed to its faces, where the maxima of the
residuals of (4) usually sit) and values of ``a``, then a coordinate search from the best
ones.  Both users need a value close to the supremum: the certificate (``_certify``) prunes
the pieces of its subdivision that cannot exceed it and stops once its bound is within a
tolerance of it, and the sampled check (``_sampling``) reports it beside the certified
constant.  The numbers are floats; the certificate confirms the point it keeps with ball
arithmetic.
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

A_MIN = 1e-3
"""The smallest ``a`` the search tries (``|R| / a^K`` tends to a finite limit as ``a -> 0``)."""


def ratio_function(fn: Callable, weights: Sequence[float], K: float) -> Callable:
    """``g(X, a) = |fn(a^w_1 X_1, ..., a^w_d X_d)| / a^K`` for rows ``X`` and values ``a`` (NumPy)."""
    w = np.asarray(weights, dtype=float)

    def g(X: np.ndarray, a: np.ndarray) -> np.ndarray:
        scaled = X * a[:, None] ** w[None, :]
        with np.errstate(all="ignore"):  # overflows become inf, handled below
            val = np.asarray(fn(*scaled.T), dtype=float)
            val = np.broadcast_to(val, a.shape)
            r = np.abs(val) / a**K
        return np.where(np.isfinite(r), r, np.inf)

    return g


def ascend(g: Callable, X: np.ndarray, a: np.ndarray, rho: float, *, smallest: float = 1e-4,
           sweeps: int = 3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A coordinate (pattern) search for maxima of ``g`` from the rows of ``X`` (and ``a``), all at once.

    Each coordinate (and ``a``) moves by ``+-step`` where that raises ``g``, the point stays in
    the box ``[-rho, rho]^d x [A_MIN, 1]``; the step halves from ``rho / 4`` to ``smallest``.
    Returns the points, their ``a`` and the values.
    """
    X, a = np.array(X, dtype=float), np.array(a, dtype=float)
    val = g(X, a)
    d = X.shape[1]
    step = rho / 4
    while step >= smallest * rho:
        for _ in range(sweeps):
            moved = False
            for k in range(d + 1):
                for s in (step, -step):
                    Y, b = X.copy(), a.copy()
                    if k < d:
                        Y[:, k] = np.clip(Y[:, k] + s, -rho, rho)
                    else:
                        b = np.clip(b + s / rho, A_MIN, 1.0)
                    new = g(Y, b)
                    better = np.isfinite(new) & (new > val)
                    if better.any():
                        moved = True
                        X[better], a[better], val[better] = Y[better], b[better], new[better]
            if not moved:
                break
        step /= 2
    return X, a, val


def search_maximum(g: Callable, d: int, rho: float, *, n_points: int = 4000, starts: int = 12,
                   seed: int = 0) -> tuple[float, np.ndarray, float]:
    """The largest value of ``g`` found: random points, then :func:`ascend` from the best.

    Returns ``(value, x, a)``.
    """
    rng = np.random.default_rng(seed)
    X = rng.uniform(-rho, rho, size=(n_points, d))
    half = n_points // 2
    X[:half] = np.where(rng.random((half, d)) < 0.7, np.sign(X[:half]) * rho, X[:half])
    a = rng.uniform(A_MIN, 1.0, size=n_points)
    a[: n_points // 3] = 1.0
    val = g(X, a)
    val = np.where(np.isfinite(val), val, -1.0)
    top = np.argsort(-val)[:starts]
    X, a, val = ascend(g, X[top], a[top], rho)
    val = np.where(np.isfinite(val), val, -1.0)
    best = int(np.argmax(val))
    return float(max(val[best], 0.0)), X[best], float(a[best])
