"""The whole symbolic design of a system with drift (theory §9, paper Section 4).

:func:`analyze_drift` runs the stages :data:`DRIFT_STAGES` in turn: the equilibrium check,
the search of the homogeneity parameters (Definition 2.1), the residual with ``eta`` of
(4), and the stage cost (7).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import sympy as sp

from ..model._model import Model
from ..symbolic.homogeneity import HomogeneityParameters
from ..symbolic.residual import Residual
from ..symbolic.settings import AnalysisSettings
from ..symbolic._budget import time_budget
from ..symbolic.stage_cost import StageCost, json_number
from ._candidates import Candidate, HomogeneityProposal
from ._equilibrium import _require_drift, check_equilibrium
from ._proposal import propose_homogeneity
from ._residual import drift_residual

__all__ = ["DRIFT_STAGES", "DriftAnalysis", "analyze_drift"]

#: Stage names :func:`analyze_drift` reports to its ``progress`` callback.
DRIFT_STAGES = ("Taylor monomials", "homogeneity parameters", "residual", "stage cost")


@dataclass(frozen=True)
class DriftAnalysis:
    """The symbolic design for a model with drift (theory §9).

    Attributes
    ----------
    model, settings: what was analysed and how.
    proposal: the parameter search, with the chosen candidate and the runners-up.
    homogeneity: ``h`` with ``(r, s, tau)``, verified; states are the model's states
        (deviations from the setpoint).
    residual: ``R = f - h`` with its orders and ``eta`` of (4).
    stage_cost: the cost (7) for ``(r, s)``.
    """

    model: Model
    settings: AnalysisSettings
    proposal: HomogeneityProposal
    homogeneity: HomogeneityParameters
    residual: Residual
    stage_cost: StageCost

    def __repr__(self) -> str:
        h = self.homogeneity
        return (f"<DriftAnalysis of {self.model.name}: r = {tuple(h.r)}, s = {tuple(h.s)}, tau = {h.tau}, "
                f"cost degree d = {self.stage_cost.d}>")

    @property
    def control_model(self) -> Model:
        """The system the MPC controls: the model itself."""
        return self.model

    @property
    def control_cost(self) -> StageCost:
        return self.stage_cost

    @property
    def candidates(self) -> tuple[Candidate, ...]:
        return self.proposal.candidates

    def _repr_latex_(self) -> str:
        rows = " \\\\ ".join(
            f"\\dot {sp.latex(x)} &= {sp.latex(e)}" for x, e in zip(self.homogeneity.states, self.homogeneity.h)
        )
        return f"$\\begin{{aligned}}{rows}\\end{{aligned}}$"

    def to_dict(self, certificate=None) -> dict:
        """The JSON document of ``designer analyze --json`` for a model with drift; with
        ``certificate`` (:class:`designer.certificate.ResidualCertificate`) it gains
        ``residual.certificate``, the certified constants of the residual bound (4)."""
        m = self.model
        hp = self.homogeneity
        res = self.residual
        out = {
            **m.header(),
            "approximation": [str(e) for e in hp.h],
            "homogeneity": {"r": [json_number(v) for v in hp.r], "s": [json_number(v) for v in hp.s], "tau": json_number(hp.tau)},
            "residual": {
                "eta": None if res.eta is None else json_number(res.eta),
                "orders": [None if o is None else json_number(o) for o in res.orders],
                "components": [str(e) for e in res.components],
            },
            "stage_cost": self.stage_cost.to_dict(),
            "candidates": [c.to_dict() for c in self.proposal.candidates],
        }
        if certificate is not None:
            out["residual"]["certificate"] = certificate.to_dict()
        return out



def analyze_drift(model: Model, settings=None, progress: Callable[[str], None] | None = None) -> DriftAnalysis:
    """Run the design for ``xdot = f(x, u)``: parameters, approximation, residual, cost.

    Parameters
    ----------
    model: a model with drift, ``f(p, 0) = 0``.
    settings: :class:`designer.analysis.AnalysisSettings` (``tau``, ``d``, ``d_rule``,
        ``weights``, ``sizes``, ``max_length`` are used).
    progress: optional callable ``progress(stage_name)`` called before each stage.

    Raises
    ------
    BudgetExceeded: when a stage runs past its time budget (``DESIGNER_BUDGET``, ``--budget``),
        naming the stage.

    Examples
    --------
    >>> from designer.model._loading import load_model
    >>> a = analyze_drift(load_model("boat"))
    >>> a.stage_cost.expression
    u1**4 + u2**4 + x1**4 + x2**2 + x3**4 + x4**4 + x5**2 + x6**4
    >>> a.residual.eta
    2
    """
    settings = settings if settings is not None else AnalysisSettings()
    step = progress or (lambda name: None)
    _require_drift(model)
    # each stage within its own time budget (designer.symbolic._budget), named as the progress
    # shows it; the stage functions' own names appear as its steps
    step(DRIFT_STAGES[0])
    with time_budget(DRIFT_STAGES[0]):
        check_equilibrium(model)
    step(DRIFT_STAGES[1])
    with time_budget(DRIFT_STAGES[1]):
        proposal = propose_homogeneity(
            model, tau=settings.tau, d_rule=settings.d_rule, max_length=settings.max_length
        )
        c = proposal.chosen
        hp = HomogeneityParameters(
            states=tuple(model.states), inputs=tuple(model.inputs), h=c.h, r=c.r, s=c.s, tau=c.tau
        ).check()
    step(DRIFT_STAGES[2])
    with time_budget(DRIFT_STAGES[2]):
        res = drift_residual(model, hp)
    step(DRIFT_STAGES[3])
    with time_budget(DRIFT_STAGES[3]):
        shift = {x: x - p for x, p in zip(model.states, model.setpoint) if p != 0}
        cost = settings.stage_cost(hp.r, hp.s, model.states, model.inputs, substitution=shift or None)
    return DriftAnalysis(
        model=model, settings=settings, proposal=proposal, homogeneity=hp, residual=res, stage_cost=cost
    )
