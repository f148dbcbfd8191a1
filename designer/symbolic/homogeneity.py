"""Homogeneity parameters ``(r, s, tau)`` (Definition 2.1) and Proposition 3.1.

For the kinematics in privileged coordinates ``r = w`` and, by default, ``s = 1``,
``tau = 0``.  With a degree ``tau != 0`` (Remark 3.2) the same ``h`` is
``(w, 1 + tau, tau)``-homogeneous (``h`` is linear in ``v`` and each ``Xhat_i`` has
weighted degree ``-1``).

Proposition 3.1: the second-order extension (5), ``x = [z; v]``, ``xdot = [h; D u]``,
is ``(rbar, sbar, tau)``-homogeneous with ``rbar = [r; sbar - tau]`` and
``sbar = s + tau`` (for ``tau = 0``: ``rbar = [r; s]``, ``sbar = s``, as in the paper;
Remark 3.2's ``rbar_{n+j} = s_j - tau`` with ``s`` the extension's input weights).
Both identities are checked by substitution.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from ._budget import symbolic_stage
from .approximation import HomogeneousApproximation, is_homogeneous
from ..errors import MissingActuation, SettingsError, VerificationError
from ..model._model import Model

__all__ = ["HomogeneityParameters", "homogeneity_parameters", "second_order_extension"]


@dataclass(frozen=True)
class HomogeneityParameters:
    """A homogeneous system ``xdot = h(x, u)`` with its parameters ``(r, s, tau)``.

    Attributes
    ----------
    states, inputs: the variables of ``h``.
    h: the homogeneous right-hand side.
    r, s, tau: the homogeneity parameters of Definition 2.1, verified.
    """

    states: tuple[sp.Symbol, ...]
    inputs: tuple[sp.Symbol, ...]
    h: tuple[sp.Expr, ...]
    r: tuple[sp.Rational, ...]
    s: tuple[sp.Rational, ...]
    tau: sp.Rational

    def check(self) -> "HomogeneityParameters":
        if not is_homogeneous(self.h, self.states, self.inputs, self.r, self.s, self.tau):
            raise VerificationError(
                f"h is not ({list(self.r)}, {list(self.s)}, {self.tau})-homogeneous (identity (2) fails)."
            )
        return self


def _tau(tau: object) -> sp.Rational:
    t = sp.nsimplify(tau, rational=True)
    if not isinstance(t, sp.Rational):
        raise SettingsError(f"tau must be a rational number, got {tau!r}.")
    if not t > -1:
        raise SettingsError(
            f"tau = {t} is not allowed: Definition 2.1 needs -min r_i < tau, and the input weights "
            "1 + tau must be positive, so tau > -1."
        )
    return t


@symbolic_stage("homogeneity parameters")
def homogeneity_parameters(approx: HomogeneousApproximation, tau: object = 0) -> HomogeneityParameters:
    """``(r, s, tau)`` of the kinematic approximation: ``r = w``, ``s = 1 + tau``."""
    t = _tau(tau)
    m = len(approx.inputs)
    return HomogeneityParameters(
        states=approx.states,
        inputs=approx.inputs,
        h=approx.h,
        r=tuple(sp.Integer(w) for w in approx.coordinates.weights),
        s=tuple(1 + t for _ in range(m)),
        tau=t,
    ).check()


@symbolic_stage("homogeneity parameters")
def second_order_extension(kin: HomogeneityParameters, model: Model) -> HomogeneityParameters:
    """Proposition 3.1: parameters and approximation ``hbar = [h; D u]`` of (5)."""
    if model.actuation is None:
        raise MissingActuation(model.name, model.m)
    D = model.actuation.D
    u = model.actuation.inputs
    sbar = tuple(sj + kin.tau for sj in kin.s)
    rbar = tuple(kin.r) + tuple(sb - kin.tau for sb in sbar)
    hbar = tuple(kin.h) + tuple(sp.sympify(d) * ui for d, ui in zip(D, u))
    return HomogeneityParameters(
        states=tuple(kin.states) + tuple(kin.inputs),
        inputs=tuple(u),
        h=hbar,
        r=rbar,
        s=sbar,
        tau=kin.tau,
    ).check()
