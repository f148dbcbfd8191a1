"""Certified constants ``rho, M, eta`` of the residual bound (4).

Condition (4) asks, for every component of the residual ``R = G v - h``,

    ``|R_i(Lambda_a z, Delta_a v)| <= M a^(r_i + tau + eta)``
    for ``|z_k|, |v_l| <= rho`` and ``a in (0, 1]``.

:mod:`designer.symbolic.residual` finds the exponent (the lowest power of ``a``); this
package finds a constant ``M`` that is *proved*, not sampled (theory note, Section 6):
:func:`residual_certificate` returns a :class:`ResidualCertificate`, and
:func:`sample_violations` checks one by sampling.

The modules, from the bottom up (each imports only those before it): ``_format``
(printed constants), ``_exact`` (exact numbers), ``_interval`` (ball arithmetic),
``_admissible`` (the admissible radius), ``_result`` (the certificate and its JSON
object), ``_search`` (a floating-point search for the largest values), ``_bounds`` (the
bound of one component, by branch and bound), ``_certify`` (the certificate, with its
progress bar and time budget), ``_sampling`` (the sampled check).

Examples
--------
>>> from designer import analyze, load_model
>>> a = analyze(load_model("car"))
>>> cert = residual_certificate(a.residual, parameter_values=a.model.parameter_values)
>>> (cert.rho, cert.eta, cert.M <= 1)
(1, 2, True)
"""

from ._admissible import AdmissibleRadius, admissible_radius
from ._certify import (
    DEFAULT_CELLS,
    DEFAULT_RTOL,
    DEFAULT_SUBDIVISIONS,
    SAFE_FRACTION,
    analysis_certificate,
    residual_certificate,
)
from ._format import SIGNIFICANT_DIGITS, format_constant, format_lower
from ._result import ResidualCertificate, certificate_to_dict
from ._sampling import DEFAULT_ALPHAS, SampleReport, sample_violations

__all__ = [
    "DEFAULT_ALPHAS",
    "DEFAULT_CELLS",
    "DEFAULT_RTOL",
    "DEFAULT_SUBDIVISIONS",
    "SAFE_FRACTION",
    "SIGNIFICANT_DIGITS",
    "AdmissibleRadius",
    "ResidualCertificate",
    "SampleReport",
    "admissible_radius",
    "analysis_certificate",
    "certificate_to_dict",
    "format_constant",
    "format_lower",
    "residual_certificate",
    "sample_violations",
]
