"""Issue 14, items 1 and 2: the symbolic stages at any setpoint, and no verdict beyond what was
computed.  The fast coefficient fields (``designer.symbolic._domains``) are compared with the slow
reference path (SymPy's ``EX``, every zero decided by value) at random setpoints."""

from __future__ import annotations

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
    _compare(m, fast_field=False)  # pi/6 still takes the reference path (see the report of issue 14)


def test_jets_read_floats_as_their_decimals():
    x = sp.Symbol("x")
    space, (jet,) = JetSpace.for_fields([[sp.cos(x)]], [x], [0.3], 2)
    value = space.real(space.to_expr(jet.components[0].value()))
    assert abs(sp.N(value - sp.cos(sp.Rational(3, 10)), 40)) < 1e-35
    assert space.field.faithful
