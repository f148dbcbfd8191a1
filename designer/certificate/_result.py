"""The certificate of (4) as a result: :class:`ResidualCertificate` and its JSON object.

:func:`certificate_to_dict` is the ``residual.certificate`` object of ``designer analyze
--json``; it lives next to the class because :meth:`ResidualCertificate.to_dict` is it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import sympy as sp

from ._admissible import AdmissibleRadius
from ._format import format_constant


@dataclass(frozen=True)
class ResidualCertificate:
    """Certified constants of condition (4): ``|R_i(Lambda_a z, Delta_a v)| <= M a^K_i``.

    Attributes
    ----------
    rho: radius of the box ``|z_k|, |v_l| <= rho`` (an exact positive number).
    eta: the exponent ``eta > 0`` of (4) (exact rational).
    M: the certified constant, ``max_i M_i`` (a float rounded up).
    components: per component the certified ``M_i`` (``None`` where ``R_i = 0``).
    exponents: per component ``K_i = r_i + tau + eta`` (``None`` where ``R_i = 0``).
    lower: per component the largest value of ``|R_i| / a^K_i`` met while refining
        (a lower bound on the best possible ``M_i``: it says how tight ``M_i`` is).
    method: how the constants were obtained, in words.
    box: ``(name, -rho, rho)`` per variable of the residual (states, then inputs).
    admissible: the domain limit on ``rho``.
    parameter_values: the numeric parameter values used, as ``(symbol, value)`` pairs.
    evaluations: ball-arithmetic evaluations spent.
    residual: the residual certified (not compared, not printed).
    seconds: wall time of the certificate (not compared).
    stopped: why refinement stopped before ``M`` came within ``1 + rtol`` of the largest value
        attained (``"stopped refining after N pieces: ..."``, naming ``subdivisions``, the budget
        that refines further), or ``""`` when it did; the bound is rigorous either way.
    """

    rho: sp.Expr
    eta: sp.Rational
    M: float
    components: tuple[float | None, ...]
    exponents: tuple[sp.Rational | None, ...]
    lower: tuple[float | None, ...]
    method: str
    box: tuple[tuple[str, sp.Rational, sp.Rational], ...]
    admissible: AdmissibleRadius
    parameter_values: tuple[tuple[sp.Symbol, sp.Expr], ...] = ()
    evaluations: int = 0
    residual: Any = field(default=None, compare=False, repr=False)
    seconds: float = field(default=0.0, compare=False, repr=False)
    stopped: str = ""

    def bound(self, i: int) -> float | None:
        """The constant that bounds component ``i`` (0-based): ``M_i``."""
        return self.components[i]

    def to_dict(self) -> dict:
        """The JSON object ``residual.certificate`` (see :func:`certificate_to_dict`)."""
        return certificate_to_dict(self)

    def _repr_latex_(self) -> str:
        return (
            f"$\\varrho = {sp.latex(self.rho)},\\ \\eta = {sp.latex(self.eta)},\\ "
            f"M = {format_constant(self.M)}$"
        )


def _json_number(x) -> int | float:
    x = sp.sympify(x)
    if x.is_Integer:
        return int(x)
    return float(x)


def certificate_to_dict(cert: ResidualCertificate) -> dict:
    """The JSON object ``residual.certificate`` of ``designer analyze --json``.

    Keys: ``rho`` (a number; ``rho_exact`` the exact value as text), ``eta``, ``M``
    (the global constant of (4), ``max_i M_i``), ``method`` (in words), ``components``
    (``M_i`` per residual component, ``null`` where ``R_i = 0``), ``exponents``
    (``K_i = r_i + tau + eta``, ``null`` where ``R_i = 0``), ``attained`` (the largest
    ``|R_i| / alpha^K_i`` met, a lower bound on the best possible ``M_i``) and
    ``admissible_radius`` (``null`` when no singularity limits ``rho``) with its
    ``admissible_reason``, ``seconds`` (the certificate's wall time) and ``stopped`` (why the
    refinement stopped while ``M`` was still above ``1 + rtol`` times the largest value attained,
    naming the budget ``subdivisions`` that would tighten it; ``""`` when it did not).

    Examples
    --------
    >>> from designer import analyze, load_model
    >>> from designer.certificate import analysis_certificate
    >>> a = analyze(load_model("diffdrive"))
    >>> d = certificate_to_dict(analysis_certificate(a))
    >>> (d["rho"], d["eta"], d["components"][2])
    (1, 2, None)
    """
    adm = cert.admissible
    return {
        "rho": _json_number(cert.rho),
        "rho_exact": str(cert.rho),
        "eta": _json_number(cert.eta),
        "M": cert.M,
        "method": cert.method,
        "components": list(cert.components),
        "exponents": [None if k is None else _json_number(k) for k in cert.exponents],
        "attained": list(cert.lower),
        "admissible_radius": float(adm.bound) if adm.is_finite else None,
        "admissible_reason": adm.reason,
        "seconds": round(cert.seconds, 3),
        "stopped": cert.stopped,
    }
