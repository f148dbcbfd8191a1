"""Lie brackets, growth vector and degree of nonholonomy at the setpoint (theory §2).

Brackets are enumerated along a Lyndon (Hall) basis of the free Lie algebra: each
Lyndon word ``w`` with standard factorisation ``w = uv`` gives ``[X_u, X_v]``.
Antisymmetry and the Jacobi identity make every other bracket a combination of
these, so the spans ``L^s(p)`` are the same at a fraction of the cost.
"""

from __future__ import annotations

import random
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import sympy as sp
from sympy.polys.polyerrors import CoercionFailed


from ..errors import NotBracketGenerating
from ._budget import check_budget, symbolic_stage
from ._jets import JetSpace, VectorJet
from ..model._model import Model

__all__ = ["LieAlgebra", "lie_algebra", "lyndon_words", "growth_vector_of_fields"]

Word = tuple[int, ...]


def lyndon_words(m: int, length: int) -> list[Word]:
    """Lyndon words of exactly ``length`` over ``0..m-1`` (Duval's algorithm)."""
    words: list[Word] = []
    w = [-1]
    while w:
        check_budget()  # m^length / length words: many inputs and long brackets add up
        w[-1] += 1
        if len(w) == length:
            words.append(tuple(w))
        n = len(w)
        while len(w) < length:
            w.append(w[len(w) - n])
        while w and w[-1] == m - 1:
            w.pop()
    return words


def standard_factorization(word: Word) -> tuple[Word, Word]:
    """``word = u v`` with ``v`` the longest proper Lyndon suffix."""
    for k in range(1, len(word)):
        v = word[k:]
        if _is_lyndon(v):
            return word[:k], v
    raise ValueError(f"{word} has no standard factorization")


def _is_lyndon(w: Word) -> bool:
    return all(w < w[k:] + w[:k] for k in range(1, len(w))) if len(w) > 1 else True


def word_label(word: Word, names: Sequence[str]) -> str:
    """``(0, 0, 1)`` -> ``[X1,[X1,X2]]``."""
    if len(word) == 1:
        return names[word[0]]
    u, v = standard_factorization(word)
    return f"[{word_label(u, names)},{word_label(v, names)}]"


@dataclass(frozen=True)
class LieAlgebra:
    """Brackets and the flag ``L^1(p) ⊂ L^2(p) ⊂ ...`` at the setpoint.

    Attributes
    ----------
    model: the driftless model analysed.
    growth_vector: ``(n_1, ..., n_r)``, ``n_s = dim L^s(p)``.
    degree_of_nonholonomy: ``r``, the first ``s`` with ``n_s = n``.
    regular: whether the growth vector is the same at a generic nearby point.
    generic_growth_vector: the growth vector at that nearby point.
    frame_words: the Lyndon words of the adapted frame ``Y_1..Y_n`` (greedy by rank).
    frame_values: ``Y_j(p)`` (exact, with symbolic parameters).
    brackets_tried: how many brackets were evaluated.
    order: the Taylor order of the field jets used.
    """

    model: Model
    growth_vector: tuple[int, ...]
    degree_of_nonholonomy: int
    regular: bool
    generic_growth_vector: tuple[int, ...]
    frame_words: tuple[Word, ...]
    frame_values: tuple[tuple[sp.Expr, ...], ...]
    brackets_tried: int
    order: int
    space: JetSpace
    field_jets: tuple[VectorJet, ...]
    frame_jets: tuple[VectorJet, ...]

    @property
    def frame_labels(self) -> tuple[str, ...]:
        names = [f"X{i + 1}" for i in range(self.model.m)]
        return tuple(word_label(w, names) for w in self.frame_words)

    @property
    def weights(self) -> tuple[int, ...]:
        """``w_j = s`` for ``n_{s-1} < j <= n_s`` (theory §3)."""
        return tuple(len(w) for w in self.frame_words)


def _fields(model: Model) -> list[list[sp.Expr]]:
    return [list(X) for X in model.vector_fields]


def _flag(
    space: JetSpace,
    jets: Sequence[VectorJet],
    m: int,
    n: int,
    max_length: int,
    rank_of,
    progress=None,
):
    """Greedy flag: returns (growth, chosen words, chosen jets, tried, reached)."""
    cache: dict[Word, VectorJet] = {(i,): jets[i] for i in range(m)}
    chosen_words: list[Word] = []
    chosen_vals: list = []
    chosen_jets: list[VectorJet] = []
    growth: list[int] = []
    tried = 0
    for s in range(1, max_length + 1):
        for word in lyndon_words(m, s):
            check_budget()  # the number of Lyndon words grows like m^s / s
            if word not in cache:
                u, v = standard_factorization(word)
                cache[word] = space.bracket(cache[u], cache[v])
            tried += 1
            if len(chosen_words) == n:
                continue
            jet = cache[word]
            if jet.precision < 0:
                raise RuntimeError("jet order too small")
            val = jet.value()
            if rank_of(chosen_vals + [val]) > len(chosen_vals):
                chosen_vals.append(val)
                chosen_words.append(word)
                chosen_jets.append(jet)
        growth.append(len(chosen_words))
        if progress is not None:
            progress(s, len(chosen_words))
        if len(chosen_words) == n:
            return growth, chosen_words, chosen_vals, chosen_jets, tried, True
        # brackets of this length are no longer needed once longer ones exist
    return growth, chosen_words, chosen_vals, chosen_jets, tried, False


def _frame_jets(space: JetSpace, jets: Sequence[VectorJet], words: Sequence[Word]) -> list[VectorJet]:
    """Jets of the brackets ``words``, through their standard factorizations only."""
    cache: dict[Word, VectorJet] = {(i,): X for i, X in enumerate(jets)}

    def jet(word: Word) -> VectorJet:
        if word not in cache:
            u, v = standard_factorization(word)
            cache[word] = space.bracket(jet(u), jet(v))
        return cache[word]

    return [jet(w) for w in words]


def _exact_rank(space: JetSpace, values, parameter_values) -> int:
    if not values:
        return 0
    rows = [[space.to_expr(c).subs(parameter_values) for c in v] for v in values]
    return sp.Matrix(rows).rank(simplify=True)


def _float_rank(values) -> int:
    if not values:
        return 0
    A = np.array([[float(c) for c in v] for v in values], dtype=float)
    sv = np.linalg.svd(A, compute_uv=False)
    return int(np.sum(sv > 1e-8 * max(1.0, sv[0])))


@symbolic_stage("Lie brackets")
def lie_algebra(model: Model, *, max_length: int | None = None, seed: int = 0) -> LieAlgebra:
    """Brackets, growth vector and degree of nonholonomy at the setpoint.

    Parameters
    ----------
    model: a driftless model ``qdot = G(q) v`` (paper (3)).
    max_length: longest bracket to try before declaring the model not bracket
        generating (default ``max(8, 2 n)``).
    seed: seed of the random nearby point used to decide regularity.

    Raises
    ------
    NotBracketGenerating: when the brackets up to ``max_length`` do not span ``R^n``.
    """
    n, m = model.n, model.m
    if max_length is None:
        max_length = max(8, 2 * n)
    fields = _fields(model)
    params = model.parameter_values
    # The flag is decided with the parameters' values (exact rationals: cheap QQ jets);
    # only the brackets of the chosen frame are then formed with symbolic parameters.
    num_fields = [[sp.sympify(c).subs(params) for c in X] for X in fields]
    order = n  # enough for brackets up to length n + 1; raised on demand
    while True:
        vspace, vjets = JetSpace.for_fields(num_fields, model.states, model.setpoint, order)
        length_limit = min(max_length, order + 1)
        growth, words, vals, fjets, tried, ok = _flag(
            vspace, vjets, m, n, length_limit, lambda vs: _exact_rank(vspace, vs, {})
        )
        if ok or length_limit >= max_length:
            break
        order = min(2 * order, max_length - 1)
    if params:
        space, jets = JetSpace.for_fields(fields, model.states, model.setpoint, order, xi=vspace.xi)
        fjets = _frame_jets(space, jets, words)
        vals = [X.value() for X in fjets]
    else:
        space, jets = vspace, vjets
    if not ok:
        raise NotBracketGenerating(
            f"model {model.name!r} is not bracket generating at p = {model.setpoint_dict_str()}: "
            f"rank {growth[-1]} of {n} after brackets of length {max_length}; tried {tried} brackets "
            f"of a Lyndon basis (growth so far {tuple(growth)}). The Lie algebra rank condition fails, "
            "so no homogeneous approximation of this kind exists; check the model, or raise max_length."
        )
    r = len(growth)
    # Regularity: the growth vector at a random nearby point (lower semicontinuity of ranks).
    rng = random.Random(seed)
    near = [sp.Float(sp.N(p.subs(params))) + sp.Float(rng.uniform(-0.05, 0.05)) for p in model.setpoint]
    num_fields = [[sp.sympify(c).subs(params) for c in X] for X in fields]
    try:
        nspace, njets = JetSpace.for_fields(num_fields, model.states, near, max(r - 1, 0), numeric=True)
        ngrowth, *_ = _flag(nspace, njets, m, n, r, _float_rank)
        generic = tuple(ngrowth)
    except (ValueError, TypeError, ZeroDivisionError, CoercionFailed):  # pragma: no cover - singular nearby point
        generic = tuple(growth)
    frame_values = tuple(tuple(space.to_expr(c) for c in v) for v in vals)
    return LieAlgebra(
        model=model,
        growth_vector=tuple(growth),
        degree_of_nonholonomy=r,
        regular=generic == tuple(growth),
        generic_growth_vector=generic,
        frame_words=tuple(words),
        frame_values=frame_values,
        brackets_tried=tried,
        order=order,
        space=space,
        field_jets=tuple(jets),
        frame_jets=tuple(fjets),
    )


def growth_vector_of_fields(fields, states, point, max_length: int = 12) -> tuple[int, ...]:
    """Growth vector of arbitrary fields at ``point`` (exact ranks); used for checks."""
    n = len(states)
    space, jets = JetSpace.for_fields(fields, states, point, max_length - 1)
    growth, *_rest, ok = _flag(space, jets, len(fields), n, max_length, lambda vs: _exact_rank(space, vs, {}))
    return tuple(growth)
