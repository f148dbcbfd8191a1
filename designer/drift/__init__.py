"""Homogeneity parameters for systems with drift ``xdot = f(x, u)`` (theory §9, paper Section 4).

There are no privileged coordinates here: the model's own coordinates, shifted to the
setpoint, are kept, and the homogeneity parameters ``(r, s, tau)`` of Definition 2.1 are
*searched for*.  Every monomial ``x^a u^b`` of ``f_i`` needs ``a.r + b.s >= r_i + tau``,
``h_i`` keeps those of degree exactly ``r_i + tau``, and ``h_i != 0`` turns this into the
min-plus fixed-point equations ``r_i + tau = min over the monomials of f_i of (a.r + b.s)``.
Accessible candidates are ranked by the degree ``d`` of the stage cost (7); the residual
``R = f - h`` gets its exponent ``eta`` of (4).  In every result the state symbols stand
for the deviations ``x - p`` from the setpoint.

The modules, from the bottom up (each imports only those before it): ``_equilibrium``
(``f(p, 0) = 0``), ``_numbers`` (exact weights), ``_taylor`` (Taylor monomials, on the
jets of :mod:`designer.symbolic._jets`), ``_fixed_point`` (the weights ``r`` for given
``s, tau``), ``_accessibility`` (the rank of the Lie algebra of ``h``), ``_candidates``
(``(r, s, tau)`` with ``h``), ``_proposal`` (the search), ``_residual`` (``R``, ``eta``),
``_analysis`` (the whole design).

Examples
--------
>>> from designer.model import load_model
>>> a = analyze_drift(load_model("boat"))
>>> a.homogeneity.r, a.homogeneity.s, a.homogeneity.tau
((1, 2, 1, 1, 2, 1), (1, 1), 0)
"""

from ..errors import NoHomogeneityFound
from ._accessibility import accessibility_rank
from ._analysis import DRIFT_STAGES, DriftAnalysis, analyze_drift
from ._candidates import ActiveConstraint, Candidate, HomogeneityProposal
from ._equilibrium import check_equilibrium
from ._fixed_point import fixed_point_weights
from ._proposal import propose_homogeneity
from ._residual import drift_residual
from ._taylor import taylor_monomials

__all__ = [
    "DRIFT_STAGES",
    "ActiveConstraint",
    "Candidate",
    "DriftAnalysis",
    "HomogeneityProposal",
    "NoHomogeneityFound",
    "accessibility_rank",
    "analyze_drift",
    "check_equilibrium",
    "drift_residual",
    "fixed_point_weights",
    "propose_homogeneity",
    "taylor_monomials",
]
