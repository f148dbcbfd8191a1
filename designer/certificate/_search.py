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

A_TRUSTED = 1 / 16
"""The smallest ``a`` of the certificate's search.  Below it the floats lose the residual: its
terms of order ``a^r`` cancel down to ``a^K``, and for the car with 5 trailers at ``a = 10^-3`` the
rounding error divided by ``a^K`` is about 800 where the values are below 10, so a search down to
``A_MIN`` climbs into noise (which ball arithmetic then refuses to confirm)."""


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
           sweeps: int = 3, a_min: float = A_MIN) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A coordinate (pattern) search for maxima of ``g`` from the rows of ``X`` (and ``a``), all at once.

    Each coordinate (and ``a``) moves by ``+-step`` where that raises ``g``, the point stays in
    the box ``[-rho, rho]^d x [a_min, 1]``; the step halves from ``rho / 4`` to ``smallest``.
    Every sweep evaluates the ``2 (d + 1)`` moves of every point in one call of ``g`` and then
    tries all improving moves together (one more call), keeping the better of that and the best
    single move: for a residual of thousands of operations a call costs a millisecond whatever
    the number of points, and one call per move took a second per component.  At most
    ``sweeps * (d + 1)`` sweeps per step.  Returns the points, their ``a`` and the values.
    """
    X, a = np.array(X, dtype=float), np.array(a, dtype=float)
    val = g(X, a)
    n, d = X.shape
    step = rho / 4
    moves = np.concatenate([np.eye(d + 1), -np.eye(d + 1)])  # (2(d+1), d+1): +-e_k
    while step >= smallest * rho:
        for _ in range(sweeps * (d + 1)):
            Z = np.concatenate([X, a[:, None]], axis=1)  # (n, d+1)
            cand = Z[:, None, :] + step * moves[None, :, :] * np.append(np.ones(d), 1 / rho)
            cand[..., :d] = np.clip(cand[..., :d], -rho, rho)
            cand[..., d] = np.clip(cand[..., d], a_min, 1.0)
            flat = cand.reshape(-1, d + 1)
            new = g(flat[:, :d], flat[:, d]).reshape(n, 2 * (d + 1))
            new = np.where(np.isfinite(new), new, -np.inf)
            gain = new - val[:, None]
            best = np.argmax(new, axis=1)
            improves = new[np.arange(n), best] > val
            if not improves.any():
                break
            # all improving moves at once: per coordinate the better direction, where it helps
            up, down = gain[:, :d + 1], gain[:, d + 1:]
            delta = np.where((up > 0) & (up >= down), 1.0, np.where(down > 0, -1.0, 0.0))
            joint = Z + step * delta * np.append(np.ones(d), 1 / rho)
            joint[:, :d] = np.clip(joint[:, :d], -rho, rho)
            joint[:, d] = np.clip(joint[:, d], a_min, 1.0)
            jval = g(joint[:, :d], joint[:, d])
            jval = np.where(np.isfinite(jval), jval, -np.inf)
            single = cand[np.arange(n), best]
            sval = new[np.arange(n), best]
            take_joint = jval > np.maximum(sval, val)
            take_single = ~take_joint & improves
            Z = np.where(take_joint[:, None], joint, np.where(take_single[:, None], single, Z))
            val = np.where(take_joint, jval, np.where(take_single, sval, val))
            X, a = Z[:, :d].copy(), Z[:, d].copy()
        step /= 2
    return X, a, val


def search_candidates(g: Callable, d: int, rho: float, *, n_points: int = 4000, starts: int = 12,
                      seed: int = 0, a_min: float = A_MIN) -> list[tuple[float, np.ndarray, float]]:
    """Large values of ``g``: random points, then :func:`ascend` from the ``starts`` best.

    Returns ``(value, x, a)`` per start, the largest first (a float value may be rounding noise;
    the certificate confirms each candidate in ball arithmetic).
    """
    rng = np.random.default_rng(seed)
    X = rng.uniform(-rho, rho, size=(n_points, d))
    half = n_points // 2
    X[:half] = np.where(rng.random((half, d)) < 0.7, np.sign(X[:half]) * rho, X[:half])
    a = rng.uniform(a_min, 1.0, size=n_points)
    a[: n_points // 3] = 1.0
    val = g(X, a)
    val = np.where(np.isfinite(val), val, -1.0)
    top = np.argsort(-val)[:starts]
    X, a, val = ascend(g, X[top], a[top], rho, a_min=a_min)
    val = np.where(np.isfinite(val), val, -1.0)
    order = np.argsort(-val)
    return [(float(max(val[k], 0.0)), X[k], float(a[k])) for k in order]


def search_maximum(g: Callable, d: int, rho: float, *, n_points: int = 4000, starts: int = 12,
                   seed: int = 0, a_min: float = A_MIN) -> tuple[float, np.ndarray, float]:
    """The largest value of ``g`` found (:func:`search_candidates`): ``(value, x, a)``."""
    return search_candidates(g, d, rho, n_points=n_points, starts=starts, seed=seed, a_min=a_min)[0]
