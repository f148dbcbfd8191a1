"""Certified constants of the residual bound (4): soundness, tightness, errors, JSON.

A certificate claims ``|R_i(Lambda_a z, Delta_a v)| <= M_i a^(r_i + tau + eta)`` on the
box ``|z_k|, |v_l| <= rho`` for all ``a in (0, 1]``.  The sampler below (NumPy through
``sympy.lambdify``, independent of the ball arithmetic that made the certificate)
looks for counterexamples at 10^5 random points of the box and a grid of ``a``; the
same sampler finds them once ``M`` is too small, so the check can fail.
"""

from __future__ import annotations

import json
import re
from dataclasses import replace
from types import SimpleNamespace

import pytest
import sympy as sp

from designer import SettingsError, analyze, library_models, load_model
from designer.certificate import (
    DEFAULT_ALPHAS,
    admissible_radius,
    analysis_certificate,
    certificate_to_dict,
    residual_certificate,
    sample_violations,
)
from designer.cli import main
from designer.errors import BudgetExceeded, VerificationError

MODELS = ("diffdrive", "car", "car-trailer-1", "boat")
N_POINTS = 10**5


@pytest.fixture(scope="module")
def certified():
    """``{name: (analysis, certificate)}`` for the default certificates (their times are
    measured in benchmarks/symbolic.py, not here)."""
    out = {}
    for name in MODELS:
        analysis = analyze(load_model(name))
        out[name] = (analysis, analysis_certificate(analysis))
    return out


def parameter(analysis, name: str) -> float:
    return float(dict((p.name, v) for p, v in analysis.model.parameters)[name])


def scaled(cert, factor: float):
    """The certificate with every constant multiplied by ``factor``."""
    return replace(
        cert, M=cert.M * factor, components=tuple(None if m is None else m * factor for m in cert.components)
    )


# ---------------------------------------------------------------- soundness by sampling
@pytest.mark.parametrize("name", MODELS)
def test_no_sampled_point_violates_the_certificate(certified, name):
    analysis, cert = certified[name]
    report = sample_violations(analysis.residual, cert, n_points=N_POINTS)
    assert report.n_points == N_POINTS and len(report.alphas) == len(DEFAULT_ALPHAS) >= 40
    assert min(report.alphas) <= 1e-3 and max(report.alphas) == 1.0
    assert report.ok, report.examples
    for m, seen, attained in zip(cert.components, report.max_ratio, cert.lower):
        assert (m is None) == (seen is None)
        if m is not None:
            # the sampler really reaches the size of the residual: it sees at least 90 % of
            # the value the certifier met, and never more than the certified constant
            assert 0.9 * attained <= seen <= m


@pytest.mark.parametrize("name", MODELS)
def test_a_too_small_constant_is_caught_by_the_same_sampler(certified, name):
    analysis, cert = certified[name]
    # 95 % of the attained value: every nonzero component is now too small somewhere
    small = replace(
        cert,
        components=tuple(None if m is None else 0.95 * low for m, low in zip(cert.components, cert.lower)),
    )
    report = sample_violations(analysis.residual, small, n_points=N_POINTS)
    assert not report.ok
    violated = {i for i, *_ in report.examples}
    assert violated, report
    i, a, point, ratio, bound = report.examples[0]
    assert ratio > bound and 0 < a <= 1
    assert set(point) == {v.name for v in (*analysis.residual.states, *analysis.residual.inputs)}
    # and a uniform shrink of M by a tenth as well
    assert not sample_violations(analysis.residual, scaled(cert, 0.9), n_points=10**4).ok


# ---------------------------------------------------------------- the paper's certificates
def test_car_reproduces_or_beats_the_paper(certified):
    analysis, cert = certified["car"]
    l = parameter(analysis, "l")
    # (11)-(13): eta = 2, rho = 1, M = max{1/2, 1/l}
    assert (cert.rho, cert.eta) == (1, 2)
    assert cert.M <= max(0.5, 1 / l)
    assert cert.components[3] is None  # R_4 = 0
    # R_3 = v1 (tan z4 - z4) / l: |R_3| / a^4 = |v1| (tan(a z4) - a z4) / (a^3 l) grows with a,
    # so its supremum is (tan 1 - 1) / l, attained at a = 1 on the corner of the box
    sup3 = (float(sp.tan(1)) - 1) / l
    assert sup3 <= cert.components[2] <= 1.02 * sup3
    assert cert.exponents == (3, 5, 4, None)


def test_car_with_the_papers_rho_and_eta_given(certified):
    analysis, default = certified["car"]
    cert = analysis_certificate(analysis, rho=1, eta=2)
    assert cert.M <= max(0.5, 1 / parameter(analysis, "l"))
    assert cert.components == default.components


def test_boat_matches_the_paper(certified):
    analysis, cert = certified["boat"]
    m = parameter(analysis, "m")
    assert (cert.rho, cert.eta) == (1, 2)
    # Section 4: M = 1/(2m) is exactly sup |R_4| / a^3 (approached as a -> 0), so a
    # certified constant cannot be below it; it is reproduced to within 2 %
    assert 1 / (2 * m) <= cert.components[3] <= 1.02 / (2 * m)
    assert 1 / (6 * m) <= cert.components[4] <= 1.02 / (6 * m)
    assert cert.M == cert.components[3]


def test_diffdrive_constants_are_not_below_the_true_suprema(certified):
    _, cert = certified["diffdrive"]
    # |R_1| / a^3 = |v1| (1 - cos(a z3)) / a^2 -> 1/2 and |R_2| / a^3 -> 1/6 as a -> 0
    assert 0.5 <= cert.components[0] <= 0.52
    assert 1 / 6 <= cert.components[1] <= 0.18
    assert cert.M == max(m for m in cert.components if m is not None)


def test_trailer_certificate(certified):
    analysis, cert = certified["car-trailer-1"]
    assert cert.eta == analysis.residual.eta == 1
    assert cert.rho == 1 and cert.admissible.bound == sp.pi / 2
    assert cert.M == max(m for m in cert.components if m is not None)
    assert all((m is None) == (o is None) for m, o in zip(cert.components, analysis.residual.orders))


def test_a_smaller_box_or_eta_keeps_the_certificate_valid(certified):
    analysis, cert = certified["car"]
    half = analysis_certificate(analysis, rho=sp.Rational(1, 2))
    assert half.rho == sp.Rational(1, 2)
    assert half.M < cert.M
    assert sample_violations(analysis.residual, half, n_points=2 * 10**4).ok
    eta1 = analysis_certificate(analysis, eta=1)
    assert eta1.exponents == (2, 4, 3, None)
    assert sample_violations(analysis.residual, eta1, n_points=2 * 10**4).ok


def test_a_box_up_to_the_admissible_radius(certified):
    analysis, cert = certified["car"]
    wide = analysis_certificate(analysis, rho="3/2")
    # tan(a z4) near its pole at pi/2: the constant grows a lot, but stays finite and valid
    assert wide.M > 10 * cert.M
    assert sample_violations(analysis.residual, wide, n_points=2 * 10**4).ok


def test_a_generic_residual_with_exp():
    z, v = sp.symbols("z v")
    residual = SimpleNamespace(
        states=(z,), inputs=(v,), components=(v * (sp.exp(z) - 1 - z),), orders=(3,), r=(1,), s=(1,), tau=0, eta=1
    )
    cert = residual_certificate(residual)
    # |R| / a^2 = |v| (e^(a z) - 1 - a z) / a grows with a: supremum e - 2 at a = 1, z = v = 1
    assert float(sp.E - 2) <= cert.M <= 1.03 * float(sp.E - 2)
    assert cert.admissible.is_finite is False and cert.rho == 1
    assert sample_violations(residual, cert, n_points=2 * 10**4).ok


def test_a_wrong_order_is_detected():
    z, v = sp.symbols("z v")
    # R(a z, a v) = a^2 v z, but the residual claims order 3
    residual = SimpleNamespace(states=(z,), inputs=(v,), components=(v * z,), orders=(3,), r=(1,), s=(1,), tau=0, eta=2)
    with pytest.raises(VerificationError, match=r"nonzero Taylor coefficient of a\^2 \(below a\^3\)"):
        residual_certificate(residual)


def test_a_zero_residual_has_M_zero():
    cert = analysis_certificate(analyze(load_model("brockett")))
    assert cert.M == 0.0 and set(cert.components) == {None}


# ---------------------------------------------------------------- admissible radius
z, w, v = sp.symbols("z w v")


@pytest.mark.parametrize(
    "expr, bound, exact, kind",
    [
        (v * (sp.tan(z) - z), sp.pi / 2, True, "tan"),
        (v * sp.tan(2 * z + w), sp.pi / 6, True, "tan"),
        (v * z / (1 + z), sp.Integer(1), True, "nonzero"),
        (v * z / (3 - z - w), sp.Rational(3, 2), True, "nonzero"),
        (v * sp.sqrt(4 + z), sp.Integer(4), True, "positive"),
        (v * sp.log(2 + z + w), sp.Integer(1), True, "positive"),
    ],
)
def test_admissible_radius_of_affine_arguments(expr, bound, exact, kind):
    adm = admissible_radius([expr], [z, w, v])
    assert sp.simplify(adm.bound - bound) == 0
    assert adm.exact is exact and adm.kind == kind
    assert adm.allows(bound * sp.Rational(99, 100)) and not adm.allows(bound)
    assert "rho <" in adm.reason


def test_admissible_radius_of_a_nonlinear_argument_is_a_rigorous_lower_bound():
    adm = admissible_radius([v * sp.tan(z**2)], [z, v])  # exact supremum sqrt(pi/2)
    true = float(sp.sqrt(sp.pi / 2))
    assert adm.exact is False
    assert 0.99 * true <= float(adm.bound) <= true
    assert adm.allows(adm.bound) and not adm.allows(sp.Float(true) * 1.001)


def test_admissible_radius_takes_the_nearest_singularity_and_none():
    adm = admissible_radius([v * sp.tan(z), v / (1 - 2 * z)], [z, v])
    assert adm.bound == sp.Rational(1, 2) and adm.kind == "nonzero"
    assert admissible_radius([v * sp.sin(z)], [z, v]).is_finite is False
    assert admissible_radius([v / z], [z, v]).bound == 0


def test_the_default_rho_stays_inside_a_small_admissible_radius():
    residual = SimpleNamespace(
        states=(z,), inputs=(v,), components=(v * (sp.tan(3 * z) - 3 * z),), orders=(4,), r=(1,), s=(1,), tau=0, eta=2
    )
    cert = residual_certificate(residual)
    # pi/6 ~ 0.5236: the default is 3/4 of it (rounded down to 1/1000), not 1
    assert cert.rho == sp.Rational(392, 1000)
    assert sample_violations(residual, cert, n_points=2 * 10**4).ok


# ---------------------------------------------------------------- invalid settings
@pytest.mark.parametrize(
    "options, match",
    [
        ({"rho": 2}, r"rho = 2 is beyond the admissible radius: tan\(z4\).*Choose a smaller rho"),
        ({"rho": sp.pi / 2}, r"beyond the admissible radius"),
        ({"rho": -1}, r"rho must be a positive number \(e\.g\. 1 or pi/4\), got -1"),
        ({"rho": "one"}, r"rho must be a positive number"),
        ({"eta": 3}, r"eta = 3 is too large: the largest exponent \(4\) allows is .* = 2.*choose 0 < eta <= 2"),
        ({"eta": 0}, r"eta must be a positive number \(a rational such as 2 or 3/2\), got 0"),
        ({"eta": sp.pi}, r"eta must be a positive rational number"),
        ({"subdivisions": -1}, r"subdivisions must be a non-negative integer"),
        ({"cells": 0}, r"cells must be an integer between 1 and 256"),
    ],
)
def test_bad_settings_are_refused(certified, options, match):
    analysis, _ = certified["car"]
    with pytest.raises(SettingsError, match=match):
        analysis_certificate(analysis, **options)


def test_missing_parameter_values_are_named(certified):
    analysis, _ = certified["car"]
    with pytest.raises(SettingsError, match=r"the residual uses \['l'\] without numeric values"):
        residual_certificate(analysis.residual)


# ---------------------------------------------------------------- the analysis JSON
def test_certificate_to_dict(certified):
    analysis, cert = certified["car"]
    d = certificate_to_dict(cert)
    assert {"rho", "eta", "M", "method", "components"} <= set(d)
    assert d["components"] == list(cert.components) and d["exponents"] == [3, 5, 4, None]
    assert d["admissible_radius"] == pytest.approx(float(sp.pi / 2))
    json.dumps(d)


def test_analyze_json_has_the_certificate(capsys):
    assert main(["analyze", "car", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    cert = doc["residual"]["certificate"]
    assert {"rho", "eta", "M", "method", "components"} <= set(cert)
    assert (cert["rho"], cert["eta"]) == (1, 2)
    l = float(doc["parameters"]["l"])
    assert cert["M"] <= max(0.5, 1 / l)
    assert len(cert["components"]) == len(doc["states"]) and cert["components"][3] is None
    assert cert["M"] == max(m for m in cert["components"] if m is not None)
    assert "interval" in cert["method"] or "ball arithmetic" in cert["method"]


def test_analyze_json_of_a_drift_model_has_the_certificate(capsys):
    assert main(["analyze", "boat", "--json", "--rho", "1/2", "--eta", "1"]) == 0
    cert = json.loads(capsys.readouterr().out)["residual"]["certificate"]
    assert (cert["rho"], cert["rho_exact"], cert["eta"]) == (0.5, "1/2", 1)
    assert cert["components"][:3] == [None, None, None]


def test_analyze_options(capsys):
    assert main(["analyze", "car", "--json", "--no-certificate"]) == 0
    assert "certificate" not in json.loads(capsys.readouterr().out)["residual"]
    assert main(["analyze", "car", "--no-progress"]) == 0
    report = capsys.readouterr().out
    line = next(ln for ln in report.splitlines() if "certified (interval arithmetic)" in ln)
    assert line.strip().startswith("certified (interval arithmetic): rho = 1, eta = 2, M = ")
    assert 0.5574 <= float(line.split("M = ")[1].split(",")[0]) <= 1
    assert re.search(r"M_i = \(.*, 0\), [0-9.]+ s$", line.strip())  # M_i per component (R_4 = 0), then its time
    assert main(["analyze", "car", "--rho", "2"]) == 2
    assert "rho = 2 is beyond the admissible radius" in capsys.readouterr().err
    assert main(["analyze", "car", "--no-certificate", "--eta", "1"]) == 2
    assert "drop them or drop --no-certificate" in capsys.readouterr().err


# ---------------------------------------------------------------- every library model, tightness
def _sampled_supremum(analysis, cert) -> float:
    report = sample_violations(analysis.residual, cert, n_points=2 * 10**4)
    assert report.ok, report.examples  # soundness: nothing sampled exceeds the certified M_i
    return max((m for m in report.max_ratio if m is not None), default=0.0)


LIBRARY = sorted(library_models())


@pytest.mark.parametrize("name", LIBRARY)
def test_every_library_certificate_is_sound_and_within_1_5_of_the_sampled_supremum(name):
    analysis = analyze(load_model(name))
    cert = analysis_certificate(analysis)
    sup = _sampled_supremum(analysis, cert)
    assert sup <= cert.M
    if cert.M > 0:
        assert cert.M <= 1.5 * sup
        # and the certifier's own attained value is a value, not a bound: at most the supremum
        assert max(m for m in cert.lower if m is not None) <= cert.M
    assert cert.seconds > 0 and cert.to_dict()["seconds"] >= 0


def test_long_taylor_series_are_not_truncated():
    # K = 12: the Taylor forms need more than flint's default 10 series terms; a truncated
    # coefficient would read as 0 and give a bound below the true supremum
    z, v = sp.symbols("z v")
    tail = sp.exp(z) - sum(z**j / sp.factorial(j) for j in range(11))
    residual = SimpleNamespace(states=(z,), inputs=(v,), components=(v * tail,), orders=(12,), r=(1,), s=(1,),
                               tau=0, eta=11)
    cert = residual_certificate(residual)
    # |R| / a^12 = |v| (e^(a z) - T_10(a z)) / a^11 grows with a: supremum e - T_10(1) at a = z = v = 1
    true = float(sp.E - sum(sp.Rational(1, sp.factorial(j)) for j in range(11)))
    assert true <= cert.M <= 1.05 * true
    # (floats cancel catastrophically in the tail at small alpha: the sampler looks at alpha >= 1/2)
    assert sample_violations(residual, cert, n_points=2 * 10**4, alphas=[0.5, 0.75, 0.9, 1.0]).ok


def test_the_certificate_respects_the_time_budget(certified, monkeypatch):
    analysis, _ = certified["car-trailer-1"]
    monkeypatch.setenv("DESIGNER_BUDGET", "0.001")
    with pytest.raises(BudgetExceeded, match=r"^the certificate stage ran past its time budget of 0\.001 s; .*--budget "
                                             r"SECONDS.*DESIGNER_BUDGET=600.*--no-certificate") as info:
        analysis_certificate(analysis)
    assert "symbolic" not in str(info.value) and info.value.stage == "certificate"


def test_the_certificate_shows_progress(certified, capsys):
    analysis, _ = certified["car"]
    analysis_certificate(analysis, progress=True)
    assert "certificate" in capsys.readouterr().err


def test_a_tau_with_a_huge_denominator_is_a_settings_error_not_an_overflow():
    from designer import analyze, load_model
    from designer.certificate import analysis_certificate
    from designer.errors import SettingsError

    from designer.symbolic.settings import AnalysisSettings

    a = analyze(load_model("car"), AnalysisSettings(tau=sp.Rational(1, 10**30)))
    with pytest.raises(SettingsError, match=r"denominator of 10{30} .*small denominators") as info:
        analysis_certificate(a, progress=False)
    assert info.value.field == "tau"


def test_a_tiny_cost_weight_stays_exact():
    import sympy as sp

    from designer.symbolic.stage_cost import stage_cost

    x, y = sp.symbols("x y")
    cost = stage_cost([1, 1], [], [x, y], [], cost_weights=[1e-100, 1])
    assert cost.cost_weights[0] == sp.Rational(1, 10**100)
