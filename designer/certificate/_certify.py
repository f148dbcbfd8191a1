"""The certificate of the residual bound (4): :func:`residual_certificate`.

The exact input (``rho``, ``eta``, parameter values) is checked, ``rho`` is kept inside
the admissible radius (``_admissible``), every nonzero component gets a certified
bound (``_bounds``) and the constants are rounded up (``_format``).

The box is the max-norm box ``|z_k|, |v_l| <= rho``; it contains the Euclidean balls
``||z||, ||v|| <= rho`` of the paper's Proposition 3.1, so the certificate is (if
anything) stronger than (4) requires.
"""

from __future__ import annotations

import math
from typing import Mapping

import sympy as sp

from ..errors import SettingsError
from ._admissible import admissible_radius
from ._bounds import _check_lower_coefficients, _ComponentBound
from ._exact import _exact, _fraction_above, _positive
from ._format import SIGNIFICANT_DIGITS, _round_up
from ._result import ResidualCertificate


DEFAULT_CELLS = 16
"""Number of ``a``-cells ``[k/N, (k+1)/N]`` (and of ``s``-pieces of the remainder integral)."""

DEFAULT_SUBDIVISIONS = 1000
"""Default budget: box pieces evaluated per residual component (beyond the first pass)."""

DEFAULT_RTOL = 0.01
"""Refinement stops once the certified bound is within this factor of a point value."""

SAFE_FRACTION = sp.Rational(3, 4)
"""Default ``rho = min(1, SAFE_FRACTION * admissible bound)``."""


def _parameter_substitution(residual, parameter_values) -> dict:
    params = {} if parameter_values is None else dict(parameter_values)
    return {sp.Symbol(str(k)) if isinstance(k, str) else k: _exact(v) for k, v in params.items()}


def residual_certificate(
    residual,
    *,
    rho: object | None = None,
    eta: object | None = None,
    parameter_values: Mapping[sp.Symbol, object] | None = None,
    subdivisions: int = DEFAULT_SUBDIVISIONS,
    cells: int = DEFAULT_CELLS,
    rtol: float = DEFAULT_RTOL,
) -> ResidualCertificate:
    """Certified ``rho, M, eta`` for the residual bound (4).

    Parameters
    ----------
    residual:
        A :class:`designer.symbolic.residual.Residual` (or any object with ``states``, ``inputs``,
        ``components``, ``orders``, ``eta``, ``r``, ``s``, ``tau``; the drift analysis'
        residual qualifies).
    rho:
        Radius of the box ``|z_k|, |v_l| <= rho``.  Default ``min(1, 3/4 of the
        admissible radius)``.  A ``rho`` beyond the admissible radius (a pole of
        ``tan``, a division by zero, ... on the box) raises :class:`SettingsError`.
    eta:
        The exponent of (4), ``0 < eta <= residual.eta`` (default ``residual.eta``).
    parameter_values:
        Numeric values of the model's parameters (``analysis.model.parameter_values``);
        needed when the components contain parameters.
    subdivisions:
        Budget of box pieces evaluated per component while refining (>= 0).
    cells:
        Number of ``a``-cells of ``[0, 1]`` (and pieces of the remainder integral), >= 1.
    rtol:
        Refinement of a component stops once its bound is within ``1 + rtol`` of a
        value actually attained.

    Returns
    -------
    ResidualCertificate

    Raises
    ------
    SettingsError
        For an invalid ``rho``, ``eta`` or budget, or missing parameter values.
    VerificationError
        If a lower Taylor coefficient is not zero or the box cannot be bounded.
    """
    if not (isinstance(subdivisions, int) and subdivisions >= 0):
        raise SettingsError(f"subdivisions must be a non-negative integer, got {subdivisions!r}.")
    if not (isinstance(cells, int) and 1 <= cells <= 256):
        raise SettingsError(f"cells must be an integer between 1 and 256, got {cells!r}.")
    if not (rtol >= 0):
        raise SettingsError(f"rtol must be non-negative, got {rtol!r}.")
    states = tuple(residual.states)
    inputs = tuple(residual.inputs)
    variables = states + inputs
    weights = [sp.nsimplify(w) for w in residual.r] + [sp.nsimplify(w) for w in residual.s]
    tau = sp.nsimplify(residual.tau)
    subs = _parameter_substitution(residual, parameter_values)
    comps = [_exact(sp.sympify(c).xreplace(subs)) for c in residual.components]
    for c in comps:
        extra = c.free_symbols - set(variables)
        if extra:
            raise SettingsError(
                f"the residual uses {sorted(map(str, extra))} without numeric values; pass "
                "parameter_values=analysis.model.parameter_values."
            )
    margins = [None if o is None else sp.nsimplify(o) - sp.nsimplify(r) - tau for o, r in zip(residual.orders, residual.r)]
    known = [m for m in margins if m is not None]
    margin = min(known) if known else None
    if eta is None:
        eta_q = sp.nsimplify(residual.eta) if residual.eta is not None else sp.Integer(1)
    else:
        eta_q = _positive(eta, "eta", rational=True)
        if margin is not None and eta_q > margin:
            raise SettingsError(
                f"eta = {eta_q} is too large: the largest exponent (4) allows is min_i(order_i - r_i - tau) = "
                f"{margin}, since some R_i(Lambda_a z, Delta_a v) has a nonzero term a^(r_i + tau + {margin}) "
                f"and (4) with a larger eta fails for small a; choose 0 < eta <= {margin}."
            )
    adm = admissible_radius(comps, variables)
    if rho is None:
        if adm.is_finite:
            if adm.bound <= 0:
                raise SettingsError(f"no box around the setpoint keeps the residual analytic: {adm.reason}.")
            cap = sp.Rational(math.floor(float(SAFE_FRACTION * adm.bound) * 1000), 1000)
            rho_q = min(sp.Integer(1), cap) if cap > 0 else SAFE_FRACTION * sp.nsimplify(adm.bound)
        else:
            rho_q = sp.Integer(1)
    else:
        rho_q = _positive(rho, "rho", rational=False)
        if not adm.allows(rho_q):
            raise SettingsError(
                f"rho = {rho_q} is beyond the admissible radius: {adm.reason} (~{float(adm.bound):.6g}); "
                f"the residual is not analytic on the box |z|, |v| <= {rho_q}. Choose a smaller rho."
            )
    # the box actually covered: rho itself, or a rational just above an irrational rho
    rho_f = _fraction_above(rho_q)

    # the scaling a = b^q makes every exponent an integer
    dens = [sp.nsimplify(x).q for x in [*weights, tau, eta_q]]
    q = 1
    for d in dens:
        q = q * int(d) // math.gcd(q, int(d))
    M_list: list[float | None] = [None] * len(comps)
    K_list: list[sp.Rational | None] = [None] * len(comps)
    low_list: list[float | None] = [None] * len(comps)
    workers: dict[int, _ComponentBound] = {}
    for i, (c, order) in enumerate(zip(comps, residual.orders)):
        if order is None or sp.expand(c) == 0:
            continue
        K = sp.nsimplify(residual.r[i]) + tau + eta_q
        vs = [v for v in variables if v in c.free_symbols]
        ex = [int(q * weights[variables.index(v)]) for v in vs]
        Kb = int(q * K)
        _check_lower_coefficients(c, vs, ex, Kb)
        K_list[i] = K
        workers[i] = _ComponentBound(c, vs, ex, Kb, rho_f, cells).start()
    # a short pass over every component, then the budget where it lowers M = max_i M_i:
    # a component far below the largest attained value is not refined further
    first = min(subdivisions, max(8, subdivisions // 8))
    for w in workers.values():
        w.refine(first, rtol)
    target = max((w.lower for w in workers.values()), default=0.0)
    for w in workers.values():
        w.refine(subdivisions - first, rtol, target=target)
    evaluations = 0
    for i, w in workers.items():
        M_list[i] = _round_up(w.certified())
        low_list[i] = w.lower
        evaluations += w.evaluations
    nonzero = [m for m in M_list if m is not None]
    M = max(nonzero) if nonzero else 0.0
    method = (
        f"Taylor's theorem in alpha (integral remainder) with python-flint arb ball arithmetic over "
        f"alpha in [0, 1] ({cells} cells) and the box |z_k|, |v_l| <= {rho_q}, bisected adaptively "
        f"(at most {subdivisions} pieces per component); rounded up to {SIGNIFICANT_DIGITS} digits"
    )
    return ResidualCertificate(
        rho=rho_q,
        eta=eta_q,
        M=M,
        components=tuple(M_list),
        exponents=tuple(K_list),
        lower=tuple(low_list),
        method=method,
        box=tuple((v.name, -rho_q, rho_q) for v in variables),
        admissible=adm,
        parameter_values=tuple(subs.items()),
        evaluations=evaluations,
        residual=residual,
    )


def analysis_certificate(analysis, **options) -> ResidualCertificate:
    """:func:`residual_certificate` of ``analysis.residual`` with the model's parameter values.

    Works for the driftless :class:`designer.analysis.Analysis` and for the drift
    analysis alike; ``options`` are passed on (``rho``, ``eta``, ``subdivisions``, ...).
    """
    model = getattr(analysis, "model", None)
    values = options.pop("parameter_values", None)
    if values is None and model is not None:
        values = model.parameter_values
    return residual_certificate(analysis.residual, parameter_values=values, **options)
