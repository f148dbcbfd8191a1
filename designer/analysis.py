"""The symbolic design pipeline, one stage after another.

``model -> lie_algebra -> privileged_coordinates -> homogeneous_approximation ->
homogeneity_parameters (-> second_order_extension) -> residual -> stage_cost``

:func:`analyze` runs them and returns an immutable :class:`Analysis` that the CLI,
the widgets, the notebooks, the controller and the proof sketch all read.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping


from .symbolic.approximation import HomogeneousApproximation, homogeneous_approximation
from .errors import MissingActuation, SettingsError
from .symbolic.homogeneity import HomogeneityParameters, homogeneity_parameters, second_order_extension
from .symbolic.lie_algebra import LieAlgebra, lie_algebra
from .model._model import Model, require_model
from .symbolic.privileged import PrivilegedCoordinates, privileged_coordinates
from .symbolic.residual import Residual, residual
from .symbolic.settings import AnalysisSettings
from .symbolic.stage_cost import StageCost, json_number

__all__ = ["AnalysisSettings", "Analysis", "analyze", "with_cost_settings"]


@dataclass(frozen=True)
class Extension:
    """The second-order extension (5) with Proposition 3.1's parameters and its cost."""

    model: Model
    homogeneity: HomogeneityParameters
    stage_cost: StageCost


@dataclass(frozen=True)
class Analysis:
    """Everything the design procedure computes for one model and setpoint."""

    model: Model
    settings: AnalysisSettings
    lie_algebra: LieAlgebra
    coordinates: PrivilegedCoordinates
    approximation: HomogeneousApproximation
    homogeneity: HomogeneityParameters
    residual: Residual
    stage_cost: StageCost
    extension: Extension | None = None
    extras: dict = field(default_factory=dict, compare=False)

    def __repr__(self) -> str:
        # one line at the end of a notebook cell (a trial's was 10 KB); report(), to_dict() say all
        return (f"<Analysis of {self.model.name}: growth vector {self.growth_vector}, weights {self.weights}, "
                f"r = {tuple(self.homogeneity.r)}, cost degree d = {self.stage_cost.d}>")

    # -- what a controller needs -------------------------------------------------
    @property
    def control_model(self) -> Model:
        """The system the MPC controls: the second-order extension (5)."""
        if self.extension is None:
            raise MissingActuation(self.model.name, self.model.m, "the controller (of the extension (5))")
        return self.extension.model

    @property
    def control_cost(self) -> StageCost:
        return self.control_model and self.extension.stage_cost

    @property
    def growth_vector(self) -> tuple[int, ...]:
        return self.lie_algebra.growth_vector

    @property
    def weights(self) -> tuple[int, ...]:
        return self.coordinates.weights

    def to_dict(self, certificate=None) -> dict:
        """The JSON document of ``designer analyze --json`` (schema in docs/json-schema.md)."""
        return analysis_to_dict(self, certificate)


def analysis_to_dict(a: Analysis, certificate=None) -> dict:
    """The JSON document of an analysis; with ``certificate`` (a
    :class:`designer.certificate.ResidualCertificate` of ``a.residual``) it gains
    ``residual.certificate``, the certified constants of the residual bound (4)."""
    m = a.model
    out = {
        **m.header(),
        "growth_vector": list(a.lie_algebra.growth_vector),
        "degree_of_nonholonomy": a.lie_algebra.degree_of_nonholonomy,
        "regular": a.lie_algebra.regular,
        "frame": list(a.lie_algebra.frame_labels),
        "weights": list(a.coordinates.weights),
        "privileged_symbols": [s.name for s in a.coordinates.symbols],
        "privileged_coordinates": [str(e) for e in a.coordinates.z_of_q],
        "inverse": {s.name: str(e) for s, e in zip(m.states, a.coordinates.q_of_z)},
        "orders": list(a.coordinates.orders),
        "approximation": [str(e) for e in a.approximation.h],
        "homogeneity": {
            "r": [json_number(x) for x in a.homogeneity.r],
            "s": [json_number(x) for x in a.homogeneity.s],
            "tau": json_number(a.homogeneity.tau),
        },
        "residual": {
            "eta": None if a.residual.eta is None else json_number(a.residual.eta),
            "orders": [None if o is None else json_number(o) for o in a.residual.orders],
            "components": [str(e) for e in a.residual.components],
        },
        "stage_cost": a.stage_cost.to_dict(),
    }
    if a.extension is not None:
        e = a.extension
        out["extension"] = {
            "states": [s.name for s in e.homogeneity.states],
            "inputs": [s.name for s in e.homogeneity.inputs],
            "approximation": [str(x) for x in e.homogeneity.h],
            "r": [json_number(x) for x in e.homogeneity.r],
            "s": [json_number(x) for x in e.homogeneity.s],
            "tau": json_number(e.homogeneity.tau),
            "stage_cost": e.stage_cost.to_dict(),
        }
    if certificate is not None:
        out["residual"]["certificate"] = certificate.to_dict()
    out.update(a.extras)
    return out



def analyze(model: Model, settings: AnalysisSettings | Mapping[str, object] | None = None, *,
            progress=None) -> Analysis:
    """Run the symbolic design for a driftless model (with optional actuation).

    Parameters
    ----------
    model: the model (paper (3), optionally with the actuation of (5)).
    settings: design choices (an :class:`AnalysisSettings` or a mapping of its fields, such
        as ``{"tau": 1}``); defaults follow the paper.
    progress: optional callable ``progress(stage_name)`` called before each stage.

    Examples
    --------
    >>> from designer import load_model, analyze
    >>> a = analyze(load_model("diffdrive"))
    >>> a.homogeneity.r
    (1, 2, 1)
    """
    model = require_model(model, "analyze()")
    if settings is None:
        settings = AnalysisSettings()
    elif isinstance(settings, Mapping):
        settings = AnalysisSettings.from_mapping(settings)
    elif not isinstance(settings, AnalysisSettings):
        raise SettingsError(f"analyze() takes an AnalysisSettings or a mapping such as {{'tau': 1}} as its "
                            f"settings, got {type(settings).__name__}.")
    if model.kind == "drift":
        from .drift import analyze_drift

        return analyze_drift(model, settings, progress=progress)
    step = progress or (lambda name: None)
    step("Lie brackets")
    la = lie_algebra(model, max_length=settings.max_length)
    step("privileged coordinates")
    pc = privileged_coordinates(la)
    step("homogeneous approximation")
    approx = homogeneous_approximation(pc)
    step("homogeneity parameters")
    hp = homogeneity_parameters(approx, settings.tau)
    step("residual")
    res = residual(pc, hp)
    step("stage cost")
    sub = pc.substitution
    cost = settings.stage_cost(hp.r, hp.s, pc.symbols, model.inputs, substitution=sub, kinematic=True)
    ext = None
    if model.actuation is not None:
        ehp = second_order_extension(hp, model)
        ecost = settings.stage_cost(ehp.r, ehp.s, ehp.states, ehp.inputs, substitution=sub)
        ext = Extension(model=model.second_order(), homogeneity=ehp, stage_cost=ecost)
    return Analysis(
        model=model,
        settings=settings,
        lie_algebra=la,
        coordinates=pc,
        approximation=approx,
        homogeneity=hp,
        residual=res,
        stage_cost=cost,
        extension=ext,
    )


def with_cost_settings(analysis, settings: AnalysisSettings):
    """``analysis`` with its stage costs (7) rebuilt for other cost choices (``d``,
    ``d_rule``, cost weights, sizes): the brackets, coordinates, approximation and
    residual do not depend on them, so they are kept (a drift analysis, cheap, is rerun)."""
    from dataclasses import replace

    if settings == analysis.settings:
        return analysis
    keep = ("tau", "max_length")
    if any(getattr(settings, k) != getattr(analysis.settings, k) for k in keep):
        return analyze(analysis.model, settings)
    if analysis.model.kind == "drift":
        return analyze(analysis.model, settings)
    pc, hp = analysis.coordinates, analysis.homogeneity
    cost = settings.stage_cost(hp.r, hp.s, pc.symbols, analysis.model.inputs, substitution=pc.substitution, kinematic=True)
    ext = analysis.extension
    if ext is not None:
        ehp = ext.homogeneity
        ecost = settings.stage_cost(ehp.r, ehp.s, ehp.states, ehp.inputs, substitution=pc.substitution)
        ext = replace(ext, stage_cost=ecost)
    return replace(analysis, settings=settings, stage_cost=cost, extension=ext)
