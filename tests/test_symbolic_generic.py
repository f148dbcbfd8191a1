"""Issue 14, item 3 at reduced size: "generic" systems with 3 inputs (``generic_entries`` of
benchmarks/symbolic.py, whose (12, 3) member is benchmarks/models/generic-12x3.toml).

Their brackets grow as in the free Lie algebra on 3 generators (3 of length 1, 3 of length 2,
8 of length 3) until they span.  Every number here is checked independently of the jets of
``designer.symbolic``: the growth vector by plain symbolic brackets and an exact rank, the
orders of the privileged coordinates by plain Lie derivatives.  Both need the fields only up to
degree ``r - 1`` at the origin (a bracket of length ``k``, and a derivative along ``k`` fields,
at ``p`` depend on the fields' derivatives up to order ``k - 1``), so the fields are cut to their
Taylor polynomials of that degree first.
"""

from __future__ import annotations

import importlib.util
import itertools
from pathlib import Path

import pytest
import sympy as sp

from designer import analyze, load_model

ROOT = Path(__file__).resolve().parent.parent


def _benchmarks():
    spec = importlib.util.spec_from_file_location("benchmarks_symbolic", ROOT / "benchmarks" / "symbolic.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


BENCH = _benchmarks()


def _taylor_fields(model, degree: int) -> list[sp.Matrix]:
    """The model's fields cut to total degree ``degree`` at the origin: ``sin`` and ``cos`` (of
    sums of states, vanishing there) replaced by their Taylor polynomials, the rest dropped."""

    def cut(e: sp.Expr) -> sp.Expr:
        e = e.replace(sp.sin, lambda u: sum((-1) ** k * u ** (2 * k + 1) / sp.factorial(2 * k + 1)
                                            for k in range(degree // 2 + 1)))
        e = e.replace(sp.cos, lambda u: sum((-1) ** k * u ** (2 * k) / sp.factorial(2 * k) for k in range(degree // 2 + 1)))
        poly = sp.Poly(sp.expand(e), *model.states)
        return sum((c * sp.Mul(*[x**k for x, k in zip(model.states, mono)]) for mono, c in poly.terms()
                    if sum(mono) <= degree), sp.S.Zero)

    assert all(f.args[0].xreplace({x: 0 for x in model.states}) == 0
               for X in model.vector_fields for c in X for f in c.atoms(sp.sin, sp.cos))
    return [sp.Matrix([cut(c) for c in X]) for X in model.vector_fields]


def _cut(p: sp.Poly, degree: int) -> sp.Poly:
    return sp.Poly.from_dict({m: c for m, c in p.as_dict().items() if sum(m) <= degree}, *p.gens, domain=p.domain) \
        if degree >= 0 else sp.Poly(0, *p.gens, domain=p.domain)


def _polys(fields, states) -> list[list[sp.Poly]]:
    return [[sp.Poly(c, *states, domain=sp.QQ) for c in X] for X in fields]


def _derivative(X: list[sp.Poly], f: sp.Poly, degree: int) -> sp.Poly:
    """X f = sum_k X_k df/dx_k, cut to ``degree`` (what later derivatives can still bring to 0)."""
    out = sp.Poly(0, *f.gens, domain=f.domain)
    for k, x in enumerate(f.gens):
        d = f.diff(x)
        if not d.is_zero and not X[k].is_zero:
            out += _cut(X[k] * d, degree)
    return out


def _plain_growth(fields, states, depth: int) -> tuple[int, ...]:
    """dim span of all brackets of length <= s at the origin, s = 1..depth (left-normed brackets
    [X_i, [X_j, ... X_k]] span L^s), by an exact rank.  A bracket of length s is kept to degree
    depth - s: the longer brackets differentiate it that often more."""
    X = _polys(fields, states)
    level = [[_cut(c, depth - 1) for c in F] for F in X]
    values, growth = [], []
    for s in range(1, depth + 1):
        if s > 1:
            keep = depth - s
            level = [[_derivative(A, B[k], keep) - _derivative(B, A[k], keep) for k in range(len(states))]
                     for A in X for B in level]
        values += [[c.coeff_monomial(1) for c in V] for V in level]
        growth.append(sp.Matrix(values).rank())
    return tuple(growth)


def _plain_order(fields, states, z, limit: int) -> int:
    """ord_0(z): the least k with X_i1 ... X_ik z (0) != 0, by plain differentiation."""
    X = _polys(fields, states)
    level = [_cut(sp.Poly(z, *states, domain=sp.QQ), limit)]
    for k in range(limit + 1):
        if any(p.coeff_monomial(1) != 0 for p in level):
            return k
        level = [_derivative(F, p, limit - k - 1) for p in level for F in X]
        level = [p for p in level if not p.is_zero]
    return limit + 1


def _model(n: int, m: int):
    from designer.model import model_from_toml

    return model_from_toml(BENCH.generic_toml(n, m))


def test_the_benchmark_file_is_what_the_generator_writes():
    path = ROOT / "benchmarks" / "models" / "generic-12x3.toml"
    assert path.read_text() == BENCH.generic_toml(12, 3)
    model = load_model(str(path))
    assert (model.n, model.m) == (12, 3) and model.vector_fields == _model(12, 3).vector_fields
    entries = [str(c) for X in model.vector_fields for c in X]
    assert any("sin" in e for e in entries) and any("cos" in e for e in entries) and any("*x" in e for e in entries)


@pytest.mark.parametrize("n, growth, weights", [
    (6, (3, 6), (1, 1, 1, 2, 2, 2)),
    (8, (3, 6, 8), (1, 1, 1, 2, 2, 2, 3, 3)),
])
def test_generic_three_input_system(n, growth, weights):
    model = _model(n, 3)
    r = len(growth)
    fields = _taylor_fields(model, r - 1)
    assert _plain_growth(fields, model.states, r) == growth  # the free Lie algebra's dimensions, cut at n

    a = analyze(model)
    assert a.growth_vector == growth and a.lie_algebra.regular
    assert a.weights == weights == tuple(sorted(weights))
    # the orders of the privileged coordinates, recomputed by plain Lie derivatives
    assert tuple(_plain_order(fields, model.states, z, max(weights)) for z in a.coordinates.z_of_q) == weights
    # the approximation is polynomial: its brackets at 0 are exact and grow as the system's
    h_fields = [sp.Matrix(F) for F in a.approximation.fields]
    assert _plain_growth(h_fields, a.coordinates.symbols, r) == growth


def test_the_growth_vector_is_generic():
    """(3, 6, 12) for 12 states is what the free Lie algebra allows: 3 + 3 + 8 = 14 >= 12."""
    free = [sum(1 for _ in _lyndon(3, k)) for k in (1, 2, 3)]
    assert free == [3, 3, 8]
    assert tuple(min(12, sum(free[:k])) for k in (1, 2, 3)) == (3, 6, 12)


def _lyndon(m: int, k: int):
    for w in itertools.product(range(m), repeat=k):
        if all(w < w[i:] + w[:i] for i in range(1, k)):
            yield w


@pytest.mark.slow
def test_the_benchmark_system_spans_with_brackets_of_length_3():
    model = load_model(str(ROOT / "benchmarks" / "models" / "generic-12x3.toml"))
    fields = _taylor_fields(model, 2)
    assert _plain_growth(fields, model.states, 3) == (3, 6, 12)
    a = analyze(model)
    assert a.growth_vector == (3, 6, 12) and a.weights == (1, 1, 1) + (2,) * 3 + (3,) * 6
    assert tuple(_plain_order(fields, model.states, z, 3) for z in a.coordinates.z_of_q) == a.weights
