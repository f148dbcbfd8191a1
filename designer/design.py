"""The whole design in one call: analysis, certificate, controller, closed loop, proof.

``design(model)`` runs the pipeline (theory sections 2-9 and 11) and returns an
immutable :class:`Design` that the CLI (``designer design``), the widgets and the
notebooks share; :func:`write_design` puts its products into a folder.

Defaults for the paper's vehicles (``diffdrive``, ``car``, ``boat``) are the paper's
Section 5 settings (sampling time, horizon, bounds, cost weights); any other model gets
:class:`~designer.control.controller.ControllerSettings` defaults and the start pose of
:func:`default_start`.

>>> from designer import load_model
>>> from designer.design import design
>>> d = design(load_model("diffdrive"), certify=False)
>>> d.analysis.extension.stage_cost.exponent_map["y"], d.settings.horizon
(2, 60)
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Mapping

import sympy as sp

from .analysis import analyze
from .symbolic.settings import AnalysisSettings
from .errors import SettingsError
from .model._model import Model

if TYPE_CHECKING:  # heavy imports (casadi, flint) only where used
    from .certificate import ResidualCertificate
    from .control.controller import ControllerSettings, MPCController
    from .control.simulation import SimulationResult

__all__ = ["Design", "DesignFiles", "default_start", "design", "write_design"]

DEFAULT_DURATION = 20.0
"""Simulated seconds for models that are not one of the paper's scenarios."""


def _scenario(model: Model):
    """The paper's scenario for a library vehicle, else ``None``."""
    from .paper.scenarios import SCENARIOS

    source = model.source or ""
    if source.startswith("library:"):
        return SCENARIOS.get(source.split(":", 1)[1])
    return None


def default_start(model: Model) -> tuple[tuple[str, float], ...]:
    """A start pose for the closed loop, as ``((state name, value), ...)``.

    The paper's offsets ``x = -1.5, y = 0.75`` from the setpoint where the model has
    planar positions ``x, y`` (or ``x1, x2`` as in the boat); otherwise the first state
    displaced by 0.5.  Values are absolute: the setpoint plus the offsets.
    """
    from .paper.scenarios import default_start as paper_start

    setpoint = {s.name: float(v) for s, v in zip(model.states, model.setpoint)}
    offsets = paper_start(model) or {model.states[0].name: 0.5}
    return tuple((name, setpoint[name] + offset) for name, offset in offsets.items())


@dataclass(frozen=True)
class Design:
    """A finished design: what :func:`design` computed, and how to use it.

    Attributes
    ----------
    model: the model as entered.
    analysis: :class:`~designer.analysis.Analysis` (driftless) or
        :class:`~designer.drift.DriftAnalysis` (drift, Section 4).
    certificate: certified constants of the residual bound (4), or ``None`` if not asked for.
    settings: the controller settings for the optimal control problem (6).
    start: start state of the closed-loop run, ``((name, value), ...)``.
    duration: simulated seconds of the closed-loop run.
    controllable: ``False`` for driftless kinematics without ``[actuation]`` (the
        controller is built for the second-order extension (5)); ``reason`` says why.
    """

    model: Model
    analysis: object
    certificate: "ResidualCertificate | None"
    settings: "ControllerSettings"
    start: tuple[tuple[str, float], ...]
    duration: float
    controllable: bool = True
    reason: str = ""
    accuracy: tuple[tuple[str, float], ...] | None = field(default=None, compare=False)

    # -- what the controller is built from ------------------------------------------
    @property
    def control_model(self) -> Model:
        """The system the MPC controls: the extension (5), or the drift model itself."""
        return self.analysis.control_model

    @property
    def cost(self) -> sp.Expr:
        """The stage cost (7) in the control model's own states and inputs."""
        return self.analysis.control_cost.in_states

    def _require_controller(self) -> None:
        if not self.controllable:
            raise SettingsError(self.reason)

    def controller(self) -> "MPCController":
        """The MPC (6) as a :class:`~designer.control.controller.MPCController`."""
        from .control.controller import build_controller

        self._require_controller()
        return build_controller(self.control_model, self.cost, self.settings)

    def simulate(
        self,
        start: Mapping[str, float] | None = None,
        duration: float | None = None,
        *,
        progress: bool = True,
        **options: object,
    ) -> "SimulationResult":
        """Closed loop from ``start`` (default :attr:`start`) for ``duration`` seconds.

        ``options`` go to :func:`designer.control.simulation.simulate` (``plant``, ``substeps``,
        ``stop_at_accuracy`` ...).
        """
        from .control.simulation import simulate

        if duration is not None and not duration > 0:
            raise SettingsError(f"the duration must be positive, got {duration}.")
        if self.accuracy is not None:
            options.setdefault("accuracy", self.accuracy)
        return simulate(
            self.controller(),
            dict(self.start if start is None else start),
            self.duration if duration is None else duration,
            progress=progress,
            **options,
        )

    def controller_source(self) -> str:
        """The standalone controller module (needs only casadi and numpy)."""
        from .products.codegen import render_controller_module

        self._require_controller()
        return render_controller_module(self.control_model, self.cost, self.settings)

    def proof_tex(self) -> str:
        """The LaTeX proof sketch of Proposition 3.1 and Theorem 3.5 for this design."""
        from .products.proof import proof_sketch

        return proof_sketch(self.analysis, self.certificate, self.settings if self.controllable else None)

    def to_dict(self) -> dict:
        """The analysis JSON (docs/json-schema.md) with the certificate and controller settings."""
        doc = self.analysis.to_dict()
        if self.certificate is not None:
            from .certificate import certificate_to_dict

            doc.setdefault("residual", {})["certificate"] = certificate_to_dict(self.certificate)
        if self.controllable:
            from dataclasses import asdict

            doc["controller"] = json.loads(json.dumps(asdict(self.settings), default=str))
            doc["closed_loop"] = {"start": dict(self.start), "duration": self.duration}
        return doc

    def report(self) -> str:
        """The text report of ``designer analyze`` plus the certificate and controller lines."""
        from .products.report import format_report

        lines = [format_report(self.analysis.to_dict())]
        if self.certificate is not None:
            from .certificate import format_constant

            c = self.certificate
            lines.append(f"\nResidual bound (4): |R_i| <= M alpha^(r_i + tau + eta) on |z|, |v| <= rho")
            lines.append(f"  rho = {c.rho}, eta = {c.eta}, M = {format_constant(c.M)}")
        if self.controllable:
            s = self.settings
            bounds = ", ".join(f"{k} in [{lo:g}, {hi:g}]" for k, (lo, hi) in s.input_bounds_dict.items()) or "none"
            lines.append("\nController (6)")
            lines.append(f"  dt = {s.dt} s, N = {s.horizon}, solver {s.solver}, integrator {s.integrator}")
            lines.append(f"  input bounds: {bounds}")
        else:
            lines.append(f"\nNo controller: {self.reason}")
        return "\n".join(lines)


def design(
    model: Model,
    analysis_settings: AnalysisSettings | None = None,
    controller_settings: "ControllerSettings | None" = None,
    *,
    certify: bool = True,
    rho: object = None,
    eta: object = None,
    start: Mapping[str, float] | None = None,
    duration: float | None = None,
    progress: Callable[[str], None] | None = None,
) -> Design:
    """Run the design procedure for ``model`` (theory sections 2-9, paper Sections 3-4).

    Parameters
    ----------
    model:
        A driftless kinematic model (3), with ``[actuation]`` for a controller of the
        second-order extension (5), or a model with drift (Section 4).
    analysis_settings:
        Choices of the symbolic design; default the paper's (and for the paper's
        vehicles its cost weights).
    controller_settings:
        Discretisation and solver of (6); default the paper's for its vehicles,
        :class:`~designer.control.controller.ControllerSettings` defaults otherwise.
    certify:
        Certify the constants of the residual bound (4) (``rho``, ``eta`` as for
        :func:`designer.certificate.residual_certificate`; ``None`` lets it choose).
    start, duration:
        Closed-loop start state by name (absolute values; others at the setpoint)
        and simulated seconds; defaults :func:`default_start` (the paper's start for
        its vehicles) and the paper's duration.
    progress:
        Optional ``progress(stage_name)`` callback, as for :func:`designer.analyze`.
    """
    from .control.controller import ControllerSettings

    if not isinstance(model, Model):
        raise SettingsError(f"design() needs a designer Model (see designer.load_model), got {type(model).__name__}.")
    scenario = _scenario(model)
    if analysis_settings is None:
        analysis_settings = AnalysisSettings(cost_weights=scenario.weights if scenario else None)
    analysis = analyze(model, analysis_settings, progress=progress)
    certificate = None
    if certify:
        from .certificate import analysis_certificate

        if progress:
            progress("certificate")
        certificate = analysis_certificate(analysis, rho=rho, eta=eta)
    if controller_settings is None:
        controller_settings = scenario.settings if scenario else ControllerSettings()
    controllable, reason = True, ""
    if model.kind == "driftless" and model.actuation is None:
        controllable = False
        reason = (
            f"model {model.name!r} has no [actuation] section; the controller is built for the "
            'second-order extension (5). Add e.g. [actuation] D = ["1", "1"], inputs = ["u1", "u2"].'
        )
    if start is None:
        start_pairs = scenario.start if scenario else default_start(model)
    else:
        names = {s.name for s in model.states} | {s.name for s in (analysis.control_model.states if controllable else ())}
        unknown = sorted(set(start) - names)
        if unknown:
            raise SettingsError(f"start: unknown state(s) {', '.join(unknown)}; the states are {', '.join(sorted(names))}.")
        start_pairs = tuple((k, float(v)) for k, v in start.items())
    if duration is None:
        duration = scenario.duration if scenario else DEFAULT_DURATION
    if not duration > 0:
        raise SettingsError(f"the duration must be positive, got {duration}.")
    return Design(
        model=model,
        analysis=analysis,
        certificate=certificate,
        settings=controller_settings,
        start=tuple(start_pairs),
        duration=float(duration),
        controllable=controllable,
        reason=reason,
        accuracy=getattr(scenario, "accuracy", None),
    )


@dataclass(frozen=True)
class DesignFiles:
    """What :func:`write_design` wrote.

    Attributes
    ----------
    folder: the output folder.
    files: ``{role: path}``; roles ``report``, ``analysis``, ``controller``, ``result``,
        ``csv``, ``value_plot``, ``path_plot``, ``states_plot``, ``tex``, ``pdf``
        (those produced).
    notes: what was skipped and why (no actuation, no LaTeX, ...).
    summary: the closed-loop summary (:meth:`SimulationResult.summary`) or ``None``.
    """

    folder: Path
    files: Mapping[str, Path]
    notes: tuple[str, ...] = ()
    summary: Mapping[str, object] | None = None


def write_design(
    d: Design,
    out_dir: str | Path,
    *,
    simulate: bool = True,
    pdf: bool | None = None,
    progress: bool = True,
) -> DesignFiles:
    """Write a design's products to ``out_dir``.

    ``report.txt`` and ``analysis.json`` (the analysis with certificate), the
    generated ``controller.py``, the closed-loop run (``result.npz``/``.csv``,
    ``value.png``, ``path.png``, ``states.png``) and the proof sketch
    ``proof-<model>.tex`` with its PDF.

    Parameters
    ----------
    simulate: run the closed loop (``d.duration`` seconds from ``d.start``).
    pdf: compile the proof sketch; ``None`` (default) compiles where ``pdflatex`` is
        installed and otherwise notes how to install it.
    progress: tqdm bar for the closed loop.
    """
    from .products.proof import INSTALL_HINT, write_proof

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files: dict[str, Path] = {}
    notes: list[str] = []
    summary = None

    files["report"] = out / "report.txt"
    files["report"].write_text(d.report() + "\n", encoding="utf-8")
    files["analysis"] = out / "analysis.json"
    files["analysis"].write_text(json.dumps(d.to_dict(), indent=2) + "\n", encoding="utf-8")

    if d.controllable:
        from .products.codegen import write_controller_module
        from .products.plots import save_figure

        files["controller"] = write_controller_module(d.control_model, d.cost, d.settings, out / "controller.py")
        if simulate:
            result = d.simulate(progress=progress)
            files["result"] = result.save(out / "result.npz")
            csv = out / "result.csv"
            if csv.exists():
                files["csv"] = csv
            files["value_plot"] = save_figure(result.plot_value(), out / "value.png")
            files["path_plot"] = save_figure(result.plot_path(), out / "path.png")
            files["states_plot"] = save_figure(result.plot(), out / "states.png")
            summary = result.summary()
    else:
        notes.append(d.reason)

    if pdf is None:
        pdf = shutil.which("pdflatex") is not None
        if not pdf:
            notes.append(
                "pdflatex not found: the proof sketch is written as LaTeX only; for the PDF install TeX Live, "
                f"e.g. `{INSTALL_HINT}`, and run `designer proof MODEL --pdf`."
            )
    proof = write_proof(
        d.analysis, out, pdf=pdf, certificate=d.certificate, controller_settings=d.settings if d.controllable else None
    )
    files["tex"] = proof.tex
    if proof.pdf is not None:
        files["pdf"] = proof.pdf
    return DesignFiles(folder=out, files=files, notes=tuple(notes), summary=summary)
