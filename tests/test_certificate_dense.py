"""Soundness of the tighter certificates of (4), checked by dense sampling.

The enclosures of :mod:`designer.certificate._bounds` (Taylor form at ``alpha = 0``, the direct
form with Hansen's successive mean values, monotonicity) bring the trailers' constants close to
the sampled supremum, so a certificate that is wrong by a little would now be caught: at 10^5
points per component and every ``alpha`` of the grid, nothing may exceed the certified ``M_i``,
and the same sampler must catch a constant just below the supremum it found.  The sampler's
floats are re-checked with mpmath where rounding dominates (small ``alpha``, long chains).
"""

from __future__ import annotations

from dataclasses import replace

import pytest

from designer import analyze, load_model
from designer.certificate import analysis_certificate, residual_certificate, sample_violations

DENSE = ("car-trailer-2", "car-trailer-3", "hovercraft", "car")


@pytest.fixture(scope="module")
def dense():
    out = {}
    for name in DENSE:
        a = analyze(load_model(name))
        cert = analysis_certificate(a, progress=False)
        out[name] = (a, cert, sample_violations(a.residual, cert, n_points=10**5, seed=11))
    return out


@pytest.mark.parametrize("name", DENSE)
def test_no_sampled_value_exceeds_any_certified_constant(dense, name):
    a, cert, report = dense[name]
    assert report.ok, report.examples
    for Mi, seen in zip(cert.components, report.max_ratio):
        assert (Mi is None) == (seen is None)
        if Mi is not None:
            assert seen <= Mi
    # tight: within 1.5 of what was sampled (issue 14); what the certifier attained at a point (in
    # ball arithmetic) is a value too, so it lies below M as well
    sup = max(m for m in report.max_ratio if m is not None)
    assert sup <= cert.M <= 1.5 * sup
    assert max(x for x in cert.lower if x is not None) <= cert.M


@pytest.mark.parametrize("name", ("car-trailer-2", "car-trailer-3"))
def test_the_dense_sampler_catches_a_constant_just_below_the_supremum(dense, name):
    a, cert, report = dense[name]
    sup = max(m for m in report.max_ratio if m is not None)
    low = 0.97 * sup
    small = replace(cert, M=low, components=tuple(m and min(m, low) for m in cert.components))
    assert not sample_violations(a.residual, small, n_points=10**4, seed=11).ok


def test_rounding_noise_at_small_alpha_is_not_a_violation(sine_tail_residual):
    # R = v (sin z - z + z^3/6 - z^5/120 + z^7/5040) = v z^9/9! - ...: |R| / a^10 tends to its
    # supremum |v z^9|/9! <= 1/9! as a -> 0, but in floats at a = 10^-3 the terms cancel to noise of 1e-19, i.e. 1e11 after
    # the division by a^10; the mpmath re-check must discard it
    residual = sine_tail_residual
    cert = residual_certificate(residual, progress=False)
    true = 1 / 362880
    assert true <= cert.M <= 1.01 * true
    report = sample_violations(residual, cert, n_points=2000)
    assert report.ok, report.examples
    assert 0.99 * true <= report.max_ratio[0] <= cert.M
    # and a constant below the true supremum is still caught
    assert not sample_violations(residual, replace(cert, M=0.9 * true, components=(0.9 * true,)),
                                 n_points=2000).ok
