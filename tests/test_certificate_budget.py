"""How the certificate of (4) spends its budget, and the pieces that make it cheaper.

The refinement stops for a reason the result states (``ResidualCertificate.stopped``, naming
``subdivisions``): within ``1 + rtol`` of a value attained (no reason), within 1.25 times it after
``subdivisions`` pieces, by diminishing returns (the last round's rate, projected to the end of
the budget, leaves ``M`` above 1.5 times it), the whole budget, or its CPU time.  The rule is
checked on stand-in components whose bound falls like a power of the pieces spent, and on
residuals.  The partials come from forward differentiation of the ball-arithmetic program, the
affine inputs from the expression tree, the largest values from a vectorised pattern search:
each is checked against an independent computation (SymPy's derivatives, exact values).
"""

from __future__ import annotations

import json
import math
from fractions import Fraction
from types import SimpleNamespace

import flint
import numpy as np
import pytest
import sympy as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from designer import analyze, load_model
from designer.certificate import analysis_certificate, certificate_to_dict, residual_certificate
from designer.certificate._bounds import _ComponentBound, _degree, _is_odd, _vertex_roots
from designer.certificate._certify import GOOD_ENOUGH, PROJECTED_GOAL, _refine
from designer.certificate._interval import _ball, _Ops, _point, _Program
from designer.certificate._search import ascend


class PowerLaw:
    """A stand-in for one component's branch and bound: its bound after ``n`` pieces is ``c n^-p``."""

    def __init__(self, c: float, p: float, lower: float, start: int = 8):
        self.c, self.p, self.lower, self.n = c, p, lower, start
        self.heap = [None]  # never empty: there is always a piece to split

    def estimate(self) -> float:
        return max(self.c * self.n ** -self.p, self.lower)

    def refine(self, steps, rtol, target=0.0, check=None) -> int:
        self.n += steps
        return steps


class Bar:
    def set_postfix_str(self, text):
        pass

    def update(self, n):
        pass


def run(workers, subdivisions=1000, cpu=math.inf):
    return _refine(dict(enumerate(workers)), subdivisions, 0.01, Bar(), cpu)


def _with_others(main: PowerLaw, n: int = 7) -> list:
    # the other components: bounds below the main one's, already at their attained values
    return [main, *(PowerLaw(c=1.0, p=1.0, lower=1.0) for _ in range(n))]


def test_a_bound_that_cannot_reach_its_goal_stops_by_diminishing_returns():
    # 8 components, 1000 pieces each: after the first pass (125 each) the largest bound is 100 times
    # the attained value and falls like n^-0.2; the budget of 8000 pieces would leave it near 50
    main = PowerLaw(c=100 * 133**0.2, p=0.2, lower=1.0)
    spent, why = run(_with_others(main), subdivisions=1000)
    assert spent == 1000 + 256  # the guaranteed pieces, then one round
    assert why.startswith("stopped refining after 1256 pieces, by diminishing returns: the last 256 lowered M by ")
    assert "a larger subdivisions (now 1000; --subdivisions N) refines further" in why
    projected = float(why.split("would leave it at about ")[1].split(",")[0])
    assert projected > PROJECTED_GOAL * main.lower
    # what the whole budget would have left: far above the goal too
    assert main.c * (main.n + 8000 - spent) ** -main.p > PROJECTED_GOAL * main.lower


def test_a_bound_that_can_reach_its_goal_is_refined_on_and_stops_within_1_25():
    # the largest bound 30 times the attained value after the first pass, falling like 1/n: within
    # 1.25 times it after about 3200 of its own pieces, inside the budget
    main = PowerLaw(c=30 * 133, p=1.0, lower=1.0)
    spent, why = run(_with_others(main), subdivisions=1000)
    assert main.estimate() <= (1 + GOOD_ENOUGH) * main.lower
    assert "within 1.25 times the largest value attained" in why and "diminishing" not in why
    assert 3000 < spent < 8000


def test_the_whole_budget_and_the_cpu_time_are_stated():
    slow = PowerLaw(c=1e6, p=0.9, lower=1.0)
    spent, why = run([slow], subdivisions=100)
    assert spent >= 100 and "the whole budget (100 per component)" in why
    # a CPU deadline already past: refinement stops after the pass over every component
    w1, w2 = PowerLaw(c=50, p=0.5, lower=1.0), PowerLaw(c=80, p=0.5, lower=1.0)
    spent, why = run([w1, w2], subdivisions=1000, cpu=0.0)
    assert spent == 2 * 125  # the first pass (subdivisions // 8 each), nothing more
    assert "at the CPU time budget of 1000 x 20 ms = 20 s" in why and "subdivisions" in why


def test_a_converged_certificate_states_no_stop_and_the_json_has_the_key():
    a = analyze(load_model("diffdrive"))
    cert = analysis_certificate(a, progress=False)
    assert cert.stopped == ""
    d = certificate_to_dict(cert)
    assert d["stopped"] == "" and json.dumps(d)


def test_a_spent_budget_is_stated_with_the_option_that_tightens_it():
    z, v = sp.symbols("z v")
    residual = SimpleNamespace(states=(z,), inputs=(v,), components=(v * (sp.exp(z) - 1 - z),), orders=(3,),
                               r=(1,), s=(1,), tau=0, eta=1)
    # rtol = 0: only an exact bound would count as converged
    cert = residual_certificate(residual, subdivisions=0, rtol=0, progress=False)
    assert cert.stopped.startswith("stopped refining after 0 pieces, the whole budget (0 per component)")
    assert "a larger subdivisions (now 0; --subdivisions N) refines further" in cert.stopped
    assert cert.M >= float(sp.E - 2)  # still rigorous: |R| / a^2 reaches e - 2 at a = z = v = 1
    tight = residual_certificate(residual, progress=False)
    assert tight.stopped == "" and float(sp.E - 2) <= tight.M <= cert.M


def test_the_attained_value_is_found_where_floats_cancel_at_small_alpha(sine_tail_residual):
    # |R| / a^10 tends to its supremum 1/9! as a -> 0, where the floats are noise: the search for
    # large values stays where they are trustworthy and its point is confirmed in ball arithmetic
    residual = sine_tail_residual
    cert = residual_certificate(residual, progress=False)
    true = 1 / 362880
    assert 0.99 * true <= cert.lower[0] <= true <= cert.M <= 1.01 * true


# ---------------------------------------------------------------- partials by forward differentiation
X, Y, Z = sp.symbols("X Y Z", real=True)
EXPRESSIONS = [
    X * Y * sp.sin(X + Z) - sp.cos(Y) ** 3 / 7 + sp.tan(X * Z),
    sp.exp(X) * sp.sqrt(2 + Y) + sp.log(3 + Z * X) - 1 / sp.sqrt(4 + X),
    sp.atan(X * Y) + sp.sinh(Z) * sp.cosh(X) + sp.tanh(Y * X) + sp.Abs(X + 3) + sp.atan2(Y, X + 2),
    (2 + X) ** (Y / 3) + X**2 * X + sp.pi * X * sp.E + X**-2 * Y,
]


@pytest.mark.parametrize("expr", EXPRESSIONS, ids=range(len(EXPRESSIONS)))
def test_forward_partials_enclose_sympys_derivatives(expr):
    variables = [X, Y, Z]
    prog = _Program(expr, variables)
    both = prog.with_partials([0, 1, 2])
    alone = [prog.with_partials([k], value=False) for k in range(3)]
    ops = _Ops(series=False)
    rng = np.random.default_rng(5)
    for _ in range(4):
        point = [Fraction(int(rng.integers(-40, 41)), 97) for _ in variables]
        values = [_point(p) for p in point]
        sub = {v: sp.Rational(p.numerator, p.denominator) for v, p in zip(variables, point)}
        exact = [expr, *(sp.diff(expr, v) for v in variables)]
        out = both.run(values, ops)
        for ball, e in zip(out, exact):
            assert ball.contains(flint.arb(str(sp.N(e.subs(sub), 30)))), (ball, e)
            assert ball.rad() < 1e-10
        for k in range(3):
            assert alone[k].run(values, ops).overlaps(out[1 + k])
    # over a box, the partials' balls enclose the derivative at every point of it
    box = [_ball(Fraction(-1, 10), Fraction(1, 10))] * 3
    d = both.run(box, ops)
    for _ in range(5):
        point = rng.uniform(-0.1, 0.1, 3)
        sub = dict(zip(variables, map(sp.Float, point)))
        for ball, v in zip(d[1:], variables):
            assert ball.contains(flint.arb(float(sp.diff(expr, v).subs(sub))))


_LEAVES = [X, Y, Z, sp.Rational(3, 7), sp.Integer(-2)]
_UNARY = [sp.sin, sp.cos, sp.exp, sp.atan, sp.sinh, sp.tanh, lambda e: sp.sqrt(3 + e**2), lambda e: sp.log(2 + e**2)]


@st.composite
def expressions(draw, depth=3):
    if depth == 0 or draw(st.integers(0, 3)) == 0:
        return draw(st.sampled_from(_LEAVES))
    kind = draw(st.integers(0, 3))
    if kind == 0:
        return draw(st.sampled_from(_UNARY))(draw(expressions(depth=depth - 1)))
    a, b = draw(expressions(depth=depth - 1)), draw(expressions(depth=depth - 1))
    return (a + b, a * b, a**draw(st.integers(2, 4)))[kind - 1]


@settings(max_examples=40, deadline=None)
@given(expressions())
def test_forward_partials_agree_with_sympy_on_random_expressions(expr):
    prog = _Program(expr, [X, Y, Z]).with_partials([0, 1, 2])
    point = [Fraction(2, 7), Fraction(-1, 3), Fraction(3, 5)]
    out = prog.run([_point(p) for p in point], _Ops(series=False))
    sub = {v: sp.Rational(p.numerator, p.denominator) for v, p in zip((X, Y, Z), point)}
    for ball, v in zip(out[1:], (X, Y, Z)):
        exact = sp.N(sp.diff(expr, v).subs(sub), 40)
        # the 40-digit value, as a ball of a few ulp: it must meet the program's enclosure
        assert ball.overlaps(flint.arb(str(exact))), (expr, v, ball, exact)


def test_a_constant_partial_is_zero():
    prog = _Program(X * 3 + sp.sin(Y), [X, Y, Z])
    out = prog.with_partials([0, 2]).run([_point(Fraction(1, 3))] * 3, _Ops(series=False))
    assert out[1] == 3 and out[2] == 0


# ---------------------------------------------------------------- affine inputs, oddness
def test_the_tree_degree_bounds_the_degree():
    v, w, x = sp.symbols("v w x")
    assert _degree(v * sp.sin(x) + w * x**2, {v, w}) == 1
    assert _degree(v * w * sp.sin(x), {v, w}) == 2
    assert _degree(sp.sin(v) * x, {v}) == math.inf
    assert _degree(v**3 * x, {v}) == 3 and _degree(sp.cos(x), {v}) == 0


def test_the_vertices_of_the_car_residual_are_those_of_its_inputs():
    a = analyze(load_model("car"))
    comp = sp.sympify(a.residual.components[2]).xreplace(dict(a.model.parameter_values))  # v1 (tan z4 - z4) / l
    variables = [v for v in (*a.residual.states, *a.residual.inputs) if v in comp.free_symbols]
    inputs = [k for k, v in enumerate(variables) if v in a.residual.inputs]
    roots = _vertex_roots(comp, variables, Fraction(1), inputs)
    # linear in v1 alone: one vertex (v1 = 1; v1 = -1 gives the same |R|), the state free
    assert len(roots) == 1
    k = inputs[0]
    assert roots[0][k] == (1, 1) and all(roots[0][j] == (-1, 1) for j in range(len(variables)) if j != k)


def test_oddness_is_decided_in_ball_arithmetic_then_symbolically():
    v, x, y = sp.symbols("v x y")
    assert _is_odd(v * sp.sin(x) * y, [x, v]) is False  # even in (x, v) jointly
    assert _is_odd(v * sp.cos(x), [x, v]) is True
    assert _is_odd(x + 1, [x]) is False


# ---------------------------------------------------------------- the forms of the branch and bound
def test_every_form_of_a_piece_encloses_the_values_on_it():
    # a trailer component (K = 7 in 5 free coordinates): the Taylor form at b = 0 of every order,
    # the direct form with Hansen's, intersected, against exact values at random points of the piece
    a = analyze(load_model("car-trailer-3"))
    res = a.residual
    subs = dict(a.model.parameter_values)
    i = max(range(len(res.components)), key=lambda j: len(str(res.components[j])))
    comp = sp.nsimplify(sp.sympify(res.components[i]).xreplace(subs))
    variables = [v for v in (*res.states, *res.inputs) if v in comp.free_symbols]
    weights = {v: sp.nsimplify(w) for v, w in zip((*res.states, *res.inputs), (*res.r, *res.s))}
    ex = [int(weights[v]) for v in variables]
    K = int(sp.nsimplify(res.r[i]) + res.tau + res.eta)
    roots = _vertex_roots(comp, variables, Fraction(1), [k for k, v in enumerate(variables) if v in res.inputs])
    cb = _ComponentBound(comp, variables, ex, K, Fraction(1), roots)
    box = tuple((Fraction(0), Fraction(1, 2)) if lo != hi else (lo, hi) for lo, hi in roots[0])
    fn = sp.lambdify(variables, comp, modules="mpmath")
    rng = np.random.default_rng(2)
    import mpmath

    for b0, b1 in ((Fraction(0), Fraction(1, 8)), (Fraction(1, 8), Fraction(1, 4)), (Fraction(3, 8), Fraction(1, 2)),
                   (Fraction(3, 4), Fraction(1))):
        piece = cb._evaluate(b0, b1, box, 0)
        for _ in range(20):
            b = mpmath.mpf(float(b0 + (b1 - b0) * Fraction(int(rng.integers(1, 100)), 100)))
            x = [mpmath.mpf(float(lo + (hi - lo) * Fraction(int(rng.integers(0, 101)), 100))) for lo, hi in box]
            with mpmath.workdps(40):
                value = fn(*(xi * b**e for xi, e in zip(x, ex))) / b**K
            assert piece.lo <= float(value) <= piece.hi, (b0, b1, piece.lo, float(value), piece.hi)


# ---------------------------------------------------------------- the vectorised pattern search
def test_the_pattern_search_climbs_to_the_maximum_of_a_smooth_function():
    centre = np.array([0.3, -0.6, 0.9])

    def g(X, a):
        return 5 - np.sum((X - centre) ** 2, axis=1) - (a - 0.5) ** 2

    rng = np.random.default_rng(0)
    X, a, val = ascend(g, rng.uniform(-1, 1, (6, 3)), rng.uniform(0.1, 1, 6), 1.0, a_min=0.1)
    assert np.allclose(X, centre, atol=1e-3) and np.allclose(a, 0.5, atol=1e-3)
    assert np.all(val <= 5) and np.all(val >= 5 - 1e-5)
