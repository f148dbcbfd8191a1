"""Issue 14, items 1 and 2: the symbolic stages at any setpoint, and no verdict beyond what was
computed.  The fast coefficient fields (``designer.symbolic._domains``) are compared with the slow
reference path (SymPy's ``EX``, every zero decided by value) at random setpoints, and what the
user reads at a generic angle is written in ``sin`` and ``cos`` of it, equal to the field's values."""

from __future__ import annotations

import json
import random
from pathlib import Path

import pytest
import sympy as sp

from designer import NotBracketGenerating, analyze, load_model
from designer.errors import BudgetExceeded
from designer.model import model_from_strings
from designer.symbolic import lie_algebra
from designer.symbolic._domains import exact_point, reference_domain
from designer.symbolic._jets import JetSpace
from designer.symbolic.approximation import is_homogeneous
from designer.symbolic.settings import AnalysisSettings

MODELS = Path(__file__).parent / "models"


def _lie_order(model, expr, limit):
    """ord_p(expr) by plain symbolic Lie derivatives of the model's fields (independent check)."""
    at = dict(zip(model.states, exact_point(model.setpoint))) | dict(model.parameter_values)
    level = [sp.sympify(expr)]
    for k in range(limit + 1):
        if any(sp.N(e.xreplace(at), 30) != 0 and abs(sp.N(e.xreplace(at), 30)) > 1e-25 for e in level):
            return k
        level = [sum(sp.diff(e, q) * X[i] for i, q in enumerate(model.states)) for e in level
                 for X in model.vector_fields]
        level = [sp.expand(e) for e in level if e != 0]
    return limit + 1


def _check(model, a):
    assert tuple(a.coordinates.orders) == tuple(a.weights)
    for z, w in zip(a.coordinates.z_of_q, a.weights):
        assert _lie_order(model, z, w) == w
    assert is_homogeneous(a.approximation.h, a.coordinates.symbols, model.inputs, a.homogeneity.r, a.homogeneity.s, 0)


def test_grushin_degree_9_is_bracket_generating():
    m = load_model(MODELS / "grushin-8.toml")
    a = analyze(m)
    assert a.growth_vector == (1, 1, 1, 1, 1, 1, 1, 1, 2)
    assert a.lie_algebra.degree_of_nonholonomy == 9 and not a.lie_algebra.regular
    assert a.weights == (1, 9)
    assert sp.expand(a.approximation.h[1] - m.inputs[1] * a.coordinates.symbols[0] ** 8) == 0
    _check(m, a)


def test_search_limit_is_named_not_a_verdict():
    m = load_model(MODELS / "grushin-8.toml")
    with pytest.raises(NotBracketGenerating, match=r"not bracket generating .* up to length 5: .*raise max_length"):
        analyze(m, AnalysisSettings(max_length=5))


def test_budget_end_says_up_to_length_and_names_the_option(monkeypatch):
    monkeypatch.setenv("DESIGNER_BUDGET", "0.05")
    m = model_from_strings("grushin-40", ["x", "y"], ["v1", "v2"], G=[[1, 0], [0, "x**40"]])
    # the stage's repeating timer can still fire while the account is raised: then the budget's
    # own one-line error, which names the stage and the option as well
    with pytest.raises((NotBracketGenerating, BudgetExceeded), match=r"(up to length \d+: |'Lie brackets' ran past).*--budget SECONDS"):
        lie_algebra(m)


def test_truly_not_bracket_generating_stops_early():
    m = model_from_strings("flat", ["x", "y", "z"], ["v1", "v2"], G=[[1, 0], [0, 1], [0, 0]])
    with pytest.raises(NotBracketGenerating, match=r"up to length 2: rank 2 of 3.*stop growing at rank 2 < 3"):
        lie_algebra(m)


def test_cli_budget_exit_2(capsys, tmp_path, monkeypatch):
    from designer.cli import main

    monkeypatch.setenv("DESIGNER_BUDGET", "300")  # --budget sets it; monkeypatch restores it afterwards
    f = tmp_path / "g.toml"
    f.write_text('name = "g"\nstates = ["x", "y"]\ninputs = ["a", "b"]\n[kinematics]\nG = [[1, 0], [0, "x**60"]]\n')
    assert main(["analyze", str(f), "--budget", "0.05", "--no-progress", "--no-certificate"]) == 2
    err = capsys.readouterr().err
    assert ("up to length" in err or "'Lie brackets' ran past" in err) and "--budget" in err and "Traceback" not in err
    assert err.count("\n") == 1


def test_generic_float_setpoint_of_the_car():
    m = load_model("car").with_setpoint({"theta": 0.3, "phi": 0.2})
    a = analyze(m)
    assert a.growth_vector == (2, 3, 4) and a.weights == (1, 1, 2, 3)
    _check(m, a)


def _compare(model, fast_field=True):
    fast = analyze(model)
    with reference_domain():
        slow = analyze(model)
    assert slow.lie_algebra.space.domain == sp.EX
    if fast_field:
        assert fast.lie_algebra.space.domain != sp.EX
    assert fast.growth_vector == slow.growth_vector
    assert fast.weights == slow.weights
    assert fast.coordinates.orders == slow.coordinates.orders == fast.weights
    _check(model, fast)
    _check(model, slow)
    rng = random.Random(5)
    at = {q: sp.Rational(rng.randint(-50, 50), 100) for q in model.states} | dict(model.parameter_values)
    for zf, zs in zip(fast.coordinates.z_of_q, slow.coordinates.z_of_q):
        assert abs(sp.N((zf - zs).xreplace(at), 30)) < 1e-20
    at_z = {z: sp.Rational(rng.randint(-50, 50), 100) for z in fast.coordinates.symbols}
    at_z |= {v: sp.Rational(rng.randint(-50, 50), 100) for v in model.inputs} | dict(model.parameter_values)
    for hf, hs in zip(fast.approximation.h, slow.approximation.h):
        assert abs(sp.N((hf - hs).xreplace(at_z), 30)) < 1e-20
    return fast


@pytest.mark.parametrize("seed", [1, 2])
def test_fast_field_agrees_with_the_reference_at_random_angles(seed):
    rng = random.Random(seed)
    m = load_model(MODELS / "unicycle-trailer-generic.toml")
    m = m.with_setpoint({"theta0": round(rng.uniform(-1.5, 1.5), 3), "theta1": round(rng.uniform(-0.5, 0.5), 2)})
    _compare(m)


@pytest.mark.parametrize("seed", [3, 4])
def test_fast_field_agrees_with_the_reference_at_random_rationals(seed):
    rng = random.Random(seed)
    m = load_model("chained-5")
    m = m.with_setpoint({s.name: sp.Rational(rng.randint(-9, 9), rng.randint(1, 7)) for s in m.states})
    _compare(m)


def test_rational_multiples_of_pi_and_sqrt3():
    m = load_model(MODELS / "unicycle-trailer-generic.toml").with_setpoint({"theta0": sp.pi / 6, "theta1": 0})
    fast = _compare(m)  # pi of the point is dropped from the field: QQ<sqrt(3)>(d), exact zero tests
    assert fast.lie_algebra.space.domain == sp.QQ.algebraic_field(sp.sqrt(3)).frac_field(sp.Symbol("d"))
    assert fast.lie_algebra.space.field.faithful


@pytest.mark.parametrize("seed, second", [(6, "pi"), (7, "float"), (8, "pi")])
def test_fast_field_agrees_with_the_reference_at_random_multiples_of_pi(seed, second):
    """With the symbolic parameter d: theta0 = k pi / q (q = 3, 4, 6, 12), theta1 another such angle
    or a generic float."""
    rng = random.Random(seed)

    def angle():
        return sp.Rational(rng.choice([-5, -3, -2, -1, 1, 2, 3, 5]), rng.choice([3, 4, 6, 12])) * sp.pi

    def pick():
        return angle() if second == "pi" else sp.Float(round(rng.uniform(-0.5, 0.5), 2))

    theta0, theta1 = angle(), pick()
    while abs(sp.N(theta0 - theta1)) >= 1.5:  # |theta0 - theta1| < pi/2: a regular point
        theta0, theta1 = angle(), pick()
    m = load_model(MODELS / "unicycle-trailer-generic.toml").with_setpoint({"theta0": theta0, "theta1": theta1})
    _compare(m)


def test_an_angle_whose_derivatives_sympy_writes_otherwise():
    """pi/7: SymPy writes cos(pi/7 + 2 pi) as cos(15 pi/7) and sin(pi/7 + pi/2) as sin(5 pi/14); the
    Taylor coefficients stay in sin(pi/7), cos(pi/7) (this setpoint failed with "cannot decide")."""
    m = load_model(MODELS / "unicycle-trailer-generic.toml").with_setpoint({"theta0": sp.pi / 7, "theta1": 0})
    _compare(m)


def _internal(a):
    """The values of the coefficient field, written with the numbers its generators stand for
    (``tan(1/8)`` for the angle 1/4): what the stages computed, before it is made readable."""
    pc, space = a.coordinates, a.lie_algebra.space
    point = space.point
    shift = dict(zip(space.xi, [q - p for q, p in zip(a.model.states, point)]))
    z_of_q = [None] * a.model.n
    for jc, jet in enumerate(pc.z_jets):
        z_of_q[pc.construction_order[jc]] = space.real(jet.poly.as_expr().xreplace(shift))
    frame = [[space.real(space.to_expr(c)) for c in X.value()] for X in a.lie_algebra.frame_jets]
    q_of_z = [space.real(p + e) for p, e in zip(point, pc.xi_of_z)]
    return z_of_q, frame, q_of_z


def test_generic_angles_read_in_sin_and_cos():
    from designer.certificate import analysis_certificate
    from designer.products.proof import proof_sketch
    from designer.products.report import format_report

    m = load_model("car").with_setpoint({"theta": 0.25})
    a = analyze(m)
    z_of_q, frame, q_of_z = _internal(a)
    assert any(e.has(sp.tan(sp.Rational(1, 8))) for e in z_of_q)  # the field's own form
    rng = random.Random(9)
    at = {q: sp.Rational(rng.randint(-50, 50), 100) for q in m.states} | dict(m.parameter_values)
    at |= {z: sp.Rational(rng.randint(-50, 50), 100) for z in a.coordinates.symbols}
    printed = [*a.coordinates.z_of_q, *[c for X in a.lie_algebra.frame_values for c in X], *a.coordinates.q_of_z]
    for shown, inner in zip(printed, [*z_of_q, *[c for X in frame for c in X], *q_of_z], strict=True):
        assert abs(sp.N((shown - inner).xreplace(at), 40)) < 1e-30, (shown, inner)
    assert a.coordinates.z_of_q[3] == m.states[1] - m.states[0] * sp.sin(sp.Rational(1, 4)) / sp.cos(sp.Rational(1, 4))
    assert a.lie_algebra.frame_values[0][:2] == (sp.cos(sp.Rational(1, 4)), sp.sin(sp.Rational(1, 4)))
    assert a.approximation.h[0] == m.inputs[0] * sp.cos(sp.Rational(1, 4))

    doc = a.to_dict(analysis_certificate(a, subdivisions=0))
    text = json.dumps(doc)
    report = format_report(doc)
    latex = proof_sketch(a, analysis_certificate(a, subdivisions=0))
    assert "sin(1/4)" in text and "cos(1/4)" in text and "cos(1/4)" in report
    assert r"\cos{\left(\frac{1}{4} \right)}" in latex
    for out in (text, report):
        assert "tan(1/8)" not in out and "1/8" not in out
    assert r"\frac{1}{8}" not in latex


def test_jets_read_floats_as_their_decimals():
    x = sp.Symbol("x")
    space, (jet,) = JetSpace.for_fields([[sp.cos(x)]], [x], [0.3], 2)
    value = space.real(space.to_expr(jet.components[0].value()))
    assert abs(sp.N(value - sp.cos(sp.Rational(3, 10)), 40)) < 1e-35
    assert space.field.faithful
