"""The one design path: model and settings in, analysis, certificate and controller out.

``design(model, settings)`` runs the pipeline (theory note, Sections 2-9 and 11) and
returns an immutable :class:`Design`.  Every entry point calls it: each command of the
CLI, the widget, the notebooks and the paper's runs (:mod:`designer.paper`), so the same
model with the same :class:`~designer.settings.DesignSettings` gives the same analysis,
cost and controller everywhere.  The controller is built once per design and shared by
the generated module, the closed loop and the proof sketch.  :func:`write_design` puts a
design's products into a folder.

>>> from designer import load_model
>>> from designer._design import design
>>> d = design(load_model("diffdrive"), {"certify": False})
>>> d.analysis.extension.homogeneity.r, d.settings.controller.horizon
((1, 2, 1, 1, 1), 60)
"""

from __future__ import annotations

import json
import math
import shutil
from dataclasses import asdict, dataclass, replace
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Mapping

import sympy as sp

from .analysis import analyze
from .errors import DomainError, SettingsError
from .model import Model
from .model._model import require_model
from .settings import DesignSettings, design_settings

if TYPE_CHECKING:  # heavy imports (casadi, flint) only where used
    from .certificate import ResidualCertificate
    from .control.controller import MPCController
    from .control.simulation import SimulationResult

__all__ = ["Design", "DesignFiles", "PARKING_OFFSET", "Rerun", "default_start", "design", "run_until_parked", "write_design"]

PARKING_OFFSET = (-1.5, 0.75)
"""Default start of a closed loop, relative to the setpoint, on the declared position
``(x, y)``, in the frame of the parked heading (behind it and to its left): the parking
manoeuvre of the paper's Section 5, whose vehicles park facing east."""

FIRST_STATE_OFFSET = 0.5
"""Default start displacement of the first state for a model that declares no position."""


def default_start(model: Model) -> tuple[tuple[str, float], ...]:
    """The default start of the closed loop, absolute, ``((name, value), ...)``.

    The paper's parking offsets :data:`PARKING_OFFSET` from the setpoint on the position
    the model declares (``[pose]``), turned by the parked heading where one is declared: the
    same vehicle then starts the same manoeuvre whichever way it parks (read in the world's
    axes, a vehicle parked facing north started 1.5 m to its side, the hard direction, and a
    trial's towing robot stood still there); for a model without a position, the first state
    displaced by :data:`FIRST_STATE_OFFSET`.  States not listed start at the setpoint.

    >>> from designer.model import load_model
    >>> default_start(load_model("unicycle"))
    (('x', -1.5), ('y', 0.75))
    >>> default_start(load_model("unicycle").with_setpoint({"theta": "pi/2"}))  # 1.5 m behind, 0.75 m left
    (('x', -0.75), ('y', -1.5))
    """
    setpoint = {s.name: float(v) for s, v in zip(model.states, model.setpoint)}
    if model.pose is not None and model.pose.position is not None:
        heading = setpoint[model.pose.heading] if model.pose.heading else 0.0
        back, left = PARKING_OFFSET
        offset = (back * math.cos(heading) - left * math.sin(heading), back * math.sin(heading) + left * math.cos(heading))
        # the offset without the round-off of a quarter turn (cos(pi/2) is 6e-17)
        return tuple((name, setpoint[name] + round(off, 12) + 0.0) for name, off in zip(model.pose.position, offset))
    first = model.states[0].name
    return ((first, setpoint[first] + FIRST_STATE_OFFSET),)


@dataclass(frozen=True)
class Design:
    """A finished design: what :func:`design` computed, and how to use it.

    Attributes
    ----------
    model: the model as entered.
    settings: the :class:`~designer.settings.DesignSettings` used, with their origins.
    analysis: :class:`~designer.analysis.Analysis` (driftless) or
        :class:`~designer.drift.DriftAnalysis` (drift, Section 4).
    certificate: certified constants of the residual bound (4), or ``None`` when the
        settings ask for none.
    start: start state of the closed loop, absolute, ``((name, value), ...)``; the
        controlled system's other states start at the setpoint.
    notes: what the design decided on the user's behalf (e.g. unit actuator gains).
    horizon_evidence: the :class:`~designer.control.horizon.HorizonSearch` that chose or
        checked the horizon, or ``None``.
    """

    model: Model
    settings: DesignSettings
    analysis: Any
    certificate: "ResidualCertificate | None"
    start: tuple[tuple[str, float], ...]
    notes: tuple[str, ...] = ()
    horizon_evidence: Any = None

    # -- what the controller is built from ------------------------------------------
    @property
    def control_model(self) -> Model:
        """The system the MPC controls: the extension (5), or the drift model itself."""
        return self.analysis.control_model

    @property
    def cost(self) -> sp.Expr:
        """The stage cost (7) in the control model's own states and inputs."""
        return self.analysis.control_cost.in_states

    @property
    def duration(self) -> float:
        return self.settings.closed_loop.duration

    @cached_property
    def controller(self) -> "MPCController":
        """The MPC (6), built once per design (the generated module, the closed loop and
        the proof sketch all use this one)."""
        from .control.controller import build_controller

        return build_controller(self.control_model, self.cost, self.settings.controller)

    def simulate(
        self,
        start: Mapping[str, float] | None = None,
        duration: float | None = None,
        *,
        progress: bool = True,
        **options: object,
    ) -> "SimulationResult":
        """Closed loop of the controller from ``start`` (default :attr:`start`) for ``duration``
        seconds (default the settings').

        ``options`` go to :func:`designer.control.simulation.simulate` (``plant``,
        ``substeps``, ``stop_at_accuracy``, ``on_step`` ...).  The controller's warm start
        is reset first, so that two runs of one design are the same run.
        """
        from .control.simulation import simulate

        if duration is not None and (isinstance(duration, bool) or not isinstance(duration, (int, float))
                                     or not (duration > 0 and math.isfinite(duration))):
            raise SettingsError(f"the duration must be a positive number of seconds, got {duration!r}.")
        if start is not None:
            start = dict(_start_pairs(self.control_model, start))
        options.setdefault("tolerances", self.settings.closed_loop.state_tolerances or None)
        options.setdefault("plant_tolerance", self.settings.closed_loop.plant_tolerance)
        controller = self.controller
        controller.reset()
        return simulate(
            controller,
            dict(self.start if start is None else start),
            self.duration if duration is None else duration,
            progress=progress,
            **options,
        )

    def controller_source(self, *, demo_duration: float = 5.0) -> str:
        """The standalone controller module (needs only casadi and numpy)."""
        from .products.codegen import render_controller_module

        return render_controller_module(self.controller, demo_duration=demo_duration, **self.module_options())

    def module_options(self) -> dict:
        """What the generated controller module takes from the design beside its controller
        (:func:`~designer.products.codegen.write_controller_module`): the demo's start, its
        plant's tolerance and the design's own duration."""
        return {"start": dict(self.start), "plant_tolerance": self.settings.closed_loop.plant_tolerance,
                "design_duration": self.duration}

    def proof_tex(self, result: "SimulationResult | None" = None) -> str:
        """The LaTeX proof sketch of Proposition 3.1 and Theorem 3.5 for this design
        (with the closed loop ``result`` where one was run)."""
        from .products.proof import proof_sketch

        if self.certificate is None:
            raise SettingsError(
                "the proof sketch states the certified constants of (4), and this design has none; "
                "design with certify = true (drop --no-certificate)."
            )
        return proof_sketch(
            self.analysis, self.certificate, controller=self.controller, result=result, horizon=self.horizon_evidence,
            origins=self.bound_origins,
        )

    @property
    def bound_origins(self) -> dict[str, str]:
        """Where the input and state bounds of the settings came from (the proof sketch says it)."""
        return {name: self.settings.origin(name).origin for name in ("input_bounds", "state_bounds")}

    def to_dict(self) -> dict:
        """The analysis JSON (docs/json-schema.md) with the certificate, the settings and their origins."""
        doc = self.analysis.to_dict(self.certificate)
        doc["settings"] = self.settings.to_dict()
        doc["closed_loop"] = {"start": dict(self.start), "duration": self.duration}
        doc["notes"] = list(self.notes)
        if self.horizon_evidence is not None:
            doc["horizon_search"] = self.horizon_evidence.to_dict()
        return doc

    def __repr__(self) -> str:
        # one line at the end of a notebook cell (a trial's was 16 KB); report() says everything
        c = self.settings.controller
        return (f"<Design of {self.model.name}: dt = {c.dt:g} s, N = {c.horizon} (T = {c.dt * c.horizon:g} s), "
                f"{self.duration:g} s from {dict(self.start)}; report() for all of it>")

    def report(self) -> str:
        """The text report: the analysis, the certificate, the settings and where they came from."""
        from .products.report import format_design_report

        return format_design_report(self)


def _start_pairs(model: Model, start: Mapping[str, float] | tuple, *, default: bool = False
                 ) -> tuple[tuple[str, float], ...]:
    """A start checked against the controlled system: known names, finite, inside the bounds
    (``default``: the start nobody stated, :func:`default_start`, which the message says)."""
    import math

    names = [s.name for s in model.states]
    items = start.items() if isinstance(start, Mapping) else _start_items(start, names)
    out = []
    for name, value in items:
        if name not in names:
            from .model._parsing import did_you_mean

            raise SettingsError(f"start: {name!r} is not a state{did_you_mean(name, names)}; the states are "
                                f"{', '.join(names)}.", field="start")
        try:
            value = float(value)
        except (TypeError, ValueError):
            raise SettingsError(f"start: {name} = {value!r} is not a number.", field="start", entry=name) from None
        if not math.isfinite(value):
            raise SettingsError(f"start: {name} = {value} is not a finite number.", field="start", entry=name)
        out.append((name, value))
    bounds = {s.name: i for s, i in model.state_bounds}
    params = model.parameter_values
    for name, value in out:
        if name in bounds:
            lo, hi = (float(sp.sympify(b).subs(params)) for b in (bounds[name].start, bounds[name].end))
            if not lo <= value <= hi:
                outside = f"lies outside the bounds [{lo:g}, {hi:g}] of the model"
                if default:  # nobody stated it: say where it came from, and where a start is stated
                    where = f"{model.source}: " if model.source else ""
                    offset = ("the paper's parking offset from the setpoint" if model.pose and model.pose.position
                              else f"the first state {FIRST_STATE_OFFSET:g} from the setpoint")
                    message = (f"{where}the default start {name} = {value:g} ({offset}) {outside}; state a start "
                               f"inside them: [closed_loop] start = {{ {name} = ... }} in the model file, or "
                               f"--start '{name}=...'.")
                else:
                    message = f"start: {name} = {value:g} {outside}; start inside them."
                raise DomainError(message, field="start", entry=name)
    return tuple(out)


#: An NLP (6) of more variables than this is said to take long before its first step shows.
LARGE_NLP = 100_000


def _large_nlp(control: Model, settings: DesignSettings) -> list[str]:
    """A note for a horizon whose NLP is far beyond any the designer proposes (a trial's
    ``--horizon 100000`` built and started its first solve without a word, the progress bar at 0
    for minutes); the largest library problem has a few thousand."""
    c = settings.controller
    size = c.horizon * (control.n + control.m) + control.n
    if size <= LARGE_NLP:
        return []
    return [f"a horizon of N = {c.horizon} intervals (T = N dt = {c.horizon * c.dt:g} s) makes an NLP of {size:,} "
            f"variables: building it and its first solve may take many minutes before the first step shows."]


def _start_items(start, names: list[str]) -> list:
    """``(name, value)`` pairs from a start given as pairs or as a whole state vector (in the
    order of the controlled system's states, as :func:`designer.simulate` takes it)."""
    try:
        items = list(start)
    except TypeError:
        raise SettingsError(f"start: give a mapping {{state: value}} or a vector of {len(names)} values "
                            f"({', '.join(names)}), got {type(start).__name__}.", field="start") from None
    if all(isinstance(item, (tuple, list)) and len(item) == 2 and isinstance(item[0], str) for item in items):
        return items
    if len(items) != len(names):
        raise SettingsError(f"start: a vector needs {len(names)} values, one per state ({', '.join(names)}), "
                            f"got {len(items)}; or give {{state: value}} for some of them.", field="start")
    return list(zip(names, items))


def _unwrapped_angles(model: Model, start: tuple[tuple[str, float], ...]) -> list[str]:
    """A note for each angle that starts more than half a turn from its setpoint: the controller
    works on the real line, so it turns back the whole way (a trial's theta = 6.2 turned 355
    degrees back to 0, and nothing said why)."""
    import math

    angles = {s.name for s in model.angle_states}
    setpoint = dict(zip((s.name for s in model.states), model.setpoint))
    notes = []
    for name, value in start:
        if name not in angles:
            continue
        goal = float(model.numeric(setpoint[name]))
        off = value - goal
        if abs(off) > math.pi:
            short = goal + math.remainder(off, 2 * math.pi)
            notes.append(f"{name} starts at {value:g}, {math.degrees(abs(off)):.0f} degrees from its setpoint {goal:g}: "
                         f"angles are not wrapped, so the vehicle turns back the whole way; start at {name} = "
                         f"{short:.4g} for the short way.")
    return notes


def design(
    model: Model,
    settings: DesignSettings | Mapping[str, Any] | None = None,
    *,
    progress: Callable[[str], None] | None = None,
) -> Design:
    """Run the design procedure for ``model`` (theory note Sections 2-9, paper Sections 3-4).

    Parameters
    ----------
    model:
        A driftless kinematic model (3), or a model with drift (Section 4).  A driftless
        model without ``[actuation]`` is controlled through the second-order extension (5)
        with unit gains ``vdot = u`` (said in :attr:`Design.notes`).
    settings:
        A :class:`~designer.settings.DesignSettings` (from
        :func:`~designer.settings.design_settings`), or a mapping of changes to the model's
        own settings (``{"horizon": 40, "start": {"x": -1}}``), or ``None`` for those as they
        are (the defaults, then what the model file states).  Settings nobody stated are
        proposed from the analysis (:func:`designer.proposal.propose_settings`) unless
        ``propose`` is false.
    progress:
        Optional ``progress(stage_name)`` callback, called before each stage (the
        certificate included).
    """
    model = require_model(model, "design()")
    if not isinstance(settings, DesignSettings):
        settings = design_settings(model, settings)
    try:
        return _design(model, settings, progress)
    except (SettingsError, DomainError) as exc:  # a setting at fault (a start outside the bounds, too)
        raise _in_file(exc, model, settings) from None


def _in_file(exc: SettingsError | DomainError, model: Model, settings: DesignSettings) -> SettingsError | DomainError:
    """``exc`` naming the model file first where the setting at fault came from it."""
    field = getattr(exc, "field", None)
    try:
        from_file = settings.origin(field).from_file if field else False
    except SettingsError:  # a field that is no setting
        from_file = False
    if not from_file or not model.source or str(exc).startswith(str(model.source)):
        return exc
    return type(exc)(f"{model.source}: {exc}", field=field, entry=getattr(exc, "entry", None))


def _design(model: Model, settings: DesignSettings, progress) -> "Design":
    notes: list[str] = []
    analysed = model
    if model.kind == "driftless" and model.actuation is None:
        analysed = model.with_unit_actuation()
        inputs = ", ".join(u.name for u in analysed.actuation.inputs)
        notes.append(
            f"no [actuation] in the model: the controller is built for the second-order extension (5) with unit "
            f"gains, d/dt ({', '.join(v.name for v in model.inputs)}) = ({inputs}); state the actuator dynamics in "
            "an [actuation] section (D, inputs) where they are known."
        )
    analysis = analyze(analysed, settings.analysis, progress=progress)
    if settings.proposal.propose:
        from .analysis import with_cost_settings
        from .control._transcription import has_compiler
        from .proposal import propose_settings, speed_bounds_replaced

        settings = propose_settings(analysis, settings, compiler=has_compiler())
        analysis = with_cost_settings(analysis, settings.analysis)
        replaced = speed_bounds_replaced(analysis, settings)
        notes += [replaced] if replaced else []
    certificate = None
    if settings.certificate.certify:
        from .certificate import analysis_certificate

        if progress:
            progress("certificate")
        certificate = analysis_certificate(analysis, progress=getattr(progress, "enabled", progress is not None),
                                           **settings.certificate.options())
    control = analysis.control_model
    start = settings.closed_loop.start
    start = _start_pairs(control, default_start(control) if start is None else start, default=start is None)
    notes += _unwrapped_angles(control, start)
    notes += _large_nlp(control, settings)
    _check_named_settings(control, settings)
    return Design(model=model, settings=settings, analysis=analysis, certificate=certificate, start=start, notes=tuple(notes))


def _check_named_settings(control: Model, settings: DesignSettings) -> None:
    """Bounds and tolerances that name no variable of the controlled system are a mistake of
    the user's, said before any product is written."""
    from .model._parsing import did_you_mean

    c = settings.controller
    states = [s.name for s in control.states]
    for what, names, bounds in (
        ("input_bounds", [u.name for u in control.inputs], c.input_bounds),
        ("state_bounds", states, c.state_bounds),
        ("state_tolerances", states, settings.closed_loop.state_tolerances or ()),
    ):
        unknown = sorted(set(dict(bounds)) - set(names))
        if unknown:
            raise SettingsError(
                f"{what}: {', '.join(unknown)} is not {'an input' if what == 'input_bounds' else 'a state'} of the "
                f"controlled system{did_you_mean(unknown[0], names)}; those are {', '.join(names)}.",
                field=what,
                entry=unknown[0],
            )


@dataclass(frozen=True)
class DesignFiles:
    """What :func:`write_design` wrote.

    Attributes
    ----------
    folder: the output folder.
    files: ``{role: path}``; roles ``report``, ``analysis``, ``controller``, ``result``,
        ``csv``, ``value_plot``, ``path_plot``, ``states_plot``, ``horizon_plot``, ``tex``,
        ``pdf``, ``latex_log`` (those produced).
    notes: what was skipped and why (no LaTeX, ...).
    result: the closed loop, or ``None`` when none was run.
    design: the design written: the one given, or the one its closed loop was run again with
        (a longer horizon after a stall, a longer run; :func:`run_until_parked`).
    reruns: the closed loops run before ``result``.
    """

    folder: Path
    files: Mapping[str, Path]
    notes: tuple[str, ...] = ()
    result: "SimulationResult | None" = None
    design: "Design | None" = None
    reruns: tuple[Rerun, ...] = ()

    def __repr__(self) -> str:
        ran = "no closed loop" if self.result is None else str(self.result)
        return f"<DesignFiles in {self.folder}: {', '.join(self.files)}; {ran}>"

    @property
    def summary(self) -> Mapping[str, object] | None:
        """The closed-loop summary (:meth:`SimulationResult.summary`) or ``None``."""
        return None if self.result is None else self.result.summary()


#: The names :func:`write_design` writes (``fnmatch`` patterns): in a folder designer wrote
#: before, another file of one of these names is in the way (:mod:`designer.products._files`).
DESIGN_FILES = (
    "controller.py", "report.txt", "analysis.json", "result.npz", "result.csv", "value.png", "path.png",
    "states.png", "horizon.png", "proof-*.tex", "proof-*.pdf", "proof-*.log",
)


#: A closed loop that stalls (its value stood still short of the setpoint) under a proposed
#: horizon is run again with twice the horizon, the same ``dt``, at most this many times: a
#: stall is the horizon's local optimum, and the report's first advice was that longer horizon
#: (a trial's towing robot hitched 0.4 m behind its axle stalled 0.46 m short under 6 s and
#: parked under 12 s; the AGV of benchmarks/models under 24 s).
STALL_RETRIES = 2
#: No retry makes a horizon of more intervals than this (a solve costs about linearly in ``N``).
RETRY_MAX_INTERVALS = 120
#: A closed loop that did not park under a proposed duration while its value fell at every step
#: and still fell at its end is run again for twice the duration, at most this many times (a
#: trial's rear-steered forklift ended 1.2 mm/s off after its 60 s and parked at 69.2 s of 120 s).
LONGER_RUNS = 1


@dataclass(frozen=True)
class Rerun:
    """A closed loop that was run again (:func:`run_until_parked`): it stalled, and ran again with
    twice the horizon, or its value was still falling at its end, and it ran again for twice the
    duration.

    Attributes
    ----------
    stalled: which of the two.
    horizon, dt, duration: that run's settings.
    since: for a stall, the time from which the value stood still.
    value_ratio: ``V`` at the end over ``V(0)``.
    """

    stalled: bool
    horizon: int
    dt: float
    duration: float
    since: float | None
    value_ratio: float

    def describe(self) -> str:
        if self.stalled:
            return (f"N = {self.horizon} (T = {self.horizon * self.dt:g} s) stalled from t = {self.since:.2f} s at "
                    f"{self.value_ratio:.1e} V(0)")
        return f"the {self.duration:g} s run ended with its value still falling, at {self.value_ratio:.1e} V(0)"

    def announce(self, change: Mapping[str, float]) -> str:
        """The run after this one, by the ``change`` of :func:`run_until_parked`'s ``on_rerun``:
        ``"with N = 60, T = 12 s"`` or ``"for 120 s"``."""
        if "horizon" in change:
            return f"with N = {change['horizon']:g}, T = {change['horizon'] * self.dt:g} s"
        return f"for {change['duration']:g} s"


def _stalled(result: "SimulationResult") -> bool:
    """A run that did not park, was not interrupted, whose plant held, and whose value stood still."""
    return not (result.settled or result.interrupted or result.metadata.get("plant_failure")) \
        and result.summary().get("value_stalled_since") is not None


def _why_not_longer_horizon(d: Design, reruns: tuple[Rerun, ...] | list[Rerun], retries: int) -> str | None:
    """Why a stalled run of ``d`` may not run again with twice the horizon, or ``None`` where it
    may: only a proposed horizon nobody searched, while ``retries`` last, up to
    :data:`RETRY_MAX_INTERVALS` intervals."""
    c = d.settings.controller
    origin = d.settings.origin("horizon").origin
    if d.horizon_evidence is not None:
        return "its horizon is the horizon search's, and a rerun does not change it"
    if origin != "proposed":
        return (f"its horizon N = {c.horizon} is the {origin}'s, and a rerun changes only a proposed one "
                f"(--horizon {2 * c.horizon} for twice its horizon time)")
    stalls = sum(r.stalled for r in reruns)
    if retries <= 0:
        return "reruns are off (--retries 0)"
    if stalls >= retries:
        return f"it stalled again after {stalls} rerun{'s' if stalls != 1 else ''} with longer horizons (--retries {retries})"
    if 2 * c.horizon > RETRY_MAX_INTERVALS:
        return (f"twice its N = {c.horizon} is more than the {RETRY_MAX_INTERVALS} intervals a rerun may take; for "
                f"twice the horizon time with as many intervals, --horizon {c.horizon} --dt {2 * c.dt:g}")
    return None


def not_run_again(d: Design, result: "SimulationResult", reruns: tuple[Rerun, ...], retries: int) -> str | None:
    """Why a closed loop that stalled was not run again with a longer horizon, or ``None`` (it
    parked, was interrupted, or did not stall): a trial's stall at N = 120 ended with no word."""
    return _why_not_longer_horizon(d, reruns, retries) if _stalled(result) else None


def rerun_notes(d: Design, result: "SimulationResult", reruns: tuple[Rerun, ...], retries: int) -> list[str]:
    """What :func:`run_until_parked` did, as notes for the user: the runs before the last, a Ctrl-C
    before an announced run began, and why a stall was not run again."""
    notes = []
    last = f"N = {d.settings.controller.horizon}, {d.duration:g} s"
    if reruns:
        notes.append(f"the closed loop was run again ({'; '.join(r.describe() for r in reruns)}); every product is "
                     f"of the last run, {last}.")
    if result.metadata.get("rerun_not_started"):
        notes.append(f"interrupted before the run with {result.metadata['rerun_not_started']} began: every product "
                     f"is of the run before it ({last}), complete.")
    why_not = not_run_again(d, result, reruns, retries)
    if why_not is not None:
        notes.append(f"the closed loop stalled and was not run again: {why_not}.")
    return notes


def _next_run(d: Design, result: "SimulationResult", reruns: list[Rerun], retries: int,
              longer_runs: int) -> dict | None:
    """The setting to change for the next run after ``result`` (``{"horizon": 2 N}`` or
    ``{"duration": 2 D}``), or ``None``: a stall's proposed horizon (:func:`_why_not_longer_horizon`),
    a converging run's proposed duration."""
    if _stalled(result):
        return None if _why_not_longer_horizon(d, reruns, retries) else {"horizon": 2 * d.settings.controller.horizon}
    longer_left = longer_runs - sum(not r.stalled for r in reruns)
    if (not (result.settled or result.interrupted or result.metadata.get("plant_failure")) and result.value_falls
            and longer_left > 0 and d.settings.origin("duration").origin == "proposed"):
        return {"duration": 2 * d.duration}
    return None


def run_until_parked(
    d: Design,
    *,
    progress: bool = True,
    retries: int = STALL_RETRIES,
    longer_runs: int = LONGER_RUNS,
    on_rerun: Callable[[Rerun, dict], None] | None = None,
    **options: object,
) -> tuple[Design, "SimulationResult", tuple[Rerun, ...]]:
    """The closed loop of ``d`` (:meth:`Design.simulate`, ``options`` passed on), run again where
    it did not park and a proposed setting is why: while it stalls, with twice the horizon and the
    same ``dt`` (at most ``retries`` times, up to :data:`RETRY_MAX_INTERVALS` intervals); where its
    value was still falling at the end, for twice the duration (at most ``longer_runs`` times).

    Returns the design of the last run (the origins of its changed settings say why), that run,
    and the runs before it.  ``on_rerun(rerun, change)`` is called before each new run.
    """
    reruns: list[Rerun] = []
    proposed = {name: d.settings.origin(name).why for name in ("horizon", "duration")}
    result = d.simulate(progress=progress, **options)
    while True:
        change = _next_run(d, result, reruns, retries, longer_runs)
        if change is None:
            return d, result, tuple(reruns)
        (name, value), = change.items()
        stalled = name == "horizon"
        c, V = d.settings.controller, result.V
        reruns.append(Rerun(stalled, c.horizon, c.dt, d.duration, result.summary().get("value_stalled_since"),
                            float(V[-1] / V[0]) if V.size and V[0] > 0 else float("nan")))
        if on_rerun is not None:
            on_rerun(reruns[-1], change)
        why = (f"{proposed[name]}; doubled after each closed loop that "
               + ("stalled" if stalled else "was still converging") + ": "
               + "; ".join(r.describe() for r in reruns if r.stalled == stalled))
        settings = d.settings.with_changes(change, origin="proposed", why=why)
        if stalled and d.settings.origin("dt").origin == "proposed":  # its reason named the old T
            settings = settings.with_changes({"dt": c.dt}, origin="proposed", why=(
                f"the proposal's sampling time, kept when the horizon was doubled: T = N dt = {value * c.dt:g} s"))
        again = replace(d, settings=settings)
        try:
            result, d = again.simulate(progress=progress, **options), again
        except KeyboardInterrupt:  # while the new controller was built: the last run is kept, and says so
            kept = replace(result, interrupted=True, metadata={**result.metadata, "rerun_not_started": f"{name} = {value:g}"})
            return d, kept, tuple(reruns[:-1])


def write_design(
    d: Design,
    out_dir: "str | Path | OutputFolder",
    *,
    simulate: bool = True,
    pdf: bool | None = None,
    progress: bool = True,
    force: bool = False,
    retries: int = STALL_RETRIES,
    longer_runs: int = LONGER_RUNS,
    on_rerun: Callable[[Rerun, dict], None] | None = None,
    result: "SimulationResult | None" = None,
) -> DesignFiles:
    """Write a design's products to ``out_dir``.

    ``report.txt`` and ``analysis.json`` (the analysis with certificate and settings), the
    generated ``controller.py``, the closed-loop run (``result.npz``/``.csv``,
    ``value.png``, ``path.png``, ``states.png``) and the proof sketch
    ``proof-<model>.tex`` with its PDF.

    ``out_dir`` must be new, empty, or a folder designer wrote before (its
    ``.designer-manifest.json`` lists the files); a folder holding other files is refused
    with an :class:`~designer.errors.OutputError` naming them, unless ``force``.  Every file
    is written under a temporary name and renamed, so a stopped run leaves whole files only.
    A closed loop stopped with Ctrl-C is saved as far as it ran (with its plots, the report
    and the JSON), without the proof sketch; ``result.interrupted`` says so.

    Parameters
    ----------
    out_dir: the folder, or a checked :class:`designer.products._files.OutputFolder`.
    simulate: run the closed loop (the settings' duration from ``d.start``).
    pdf: compile the proof sketch; ``None`` (default) compiles where ``pdflatex`` is
        installed and otherwise notes how to install it.
    progress: tqdm bar for the closed loop.
    force: write into a folder holding other files (files of the same names are replaced).
    retries, longer_runs, on_rerun: a closed loop that stalls under a proposed horizon is run
        again with twice the horizon, one still converging at the end of a proposed duration
        for twice the duration (:func:`run_until_parked`); every product is then the last
        run's design's.
    result: a closed loop of ``d`` already run (``d.simulate()``, or the last run of
        :func:`run_until_parked` with its design as ``d``): written as it is, none run again.
    """
    from .products._files import OutputFolder
    from .products.codegen import write_controller_module
    from .products.proof import INSTALL_HINT, write_proof

    if isinstance(out_dir, OutputFolder):
        folder = out_dir
    else:  # checked before any work
        folder = OutputFolder(out_dir, force=force, writes=DESIGN_FILES, option="out_dir")
    out = folder.path
    files: dict[str, Path] = {}
    notes: list[str] = list(d.notes)
    reruns: tuple[Rerun, ...] = ()

    if result is not None:  # run by the caller: a car's closed loop takes minutes
        simulate = True
    elif simulate:
        d, result, reruns = run_until_parked(d, progress=progress, retries=retries, longer_runs=longer_runs,
                                             on_rerun=on_rerun)
        notes += rerun_notes(d, result, reruns, retries)
    controller = d.controller
    files["controller"] = folder.write(
        ["controller.py"], lambda stage: write_controller_module(controller, stage / "controller.py", **d.module_options())
    )[0]
    if simulate:
        files["result"], csv = folder.save_result(result, "result.npz")
        if csv is not None:
            files["csv"] = csv
        if result.u.shape[0]:  # a run stopped before its first step has nothing to draw
            files["value_plot"] = folder.save_figure(result.plot_value(), "value.png")
            files["path_plot"] = folder.save_figure(result.plot_path(), "path.png")
            files["states_plot"] = folder.save_figure(result.plot(), "states.png")
        if result.interrupted:
            notes.append(
                f"interrupted after {result.u.shape[0]} steps: the closed loop is saved as far as it ran, and no proof "
                "sketch was written; run again for the whole design."
            )

    report = d.report()
    if result is not None:
        from .products.report import format_closed_loop

        report += "\n\n" + format_closed_loop(result)
    files["report"] = folder.write_text("report.txt", report + "\n")
    doc = d.to_dict()
    if result is not None:
        doc["closed_loop"]["result"] = result.summary()
        doc["closed_loop"]["reruns"] = [asdict(r) for r in reruns]
    if d.horizon_evidence is not None and d.horizon_evidence.trials:
        files["horizon_plot"] = folder.save_figure(d.horizon_evidence.plot(), "horizon.png")
    files["analysis"] = folder.write_text("analysis.json", json.dumps(doc, indent=2, default=str) + "\n")

    if result is not None and result.interrupted:
        pass  # stop quickly: the proof sketch (and its PDF) would state a closed loop cut short
    elif d.certificate is None:
        notes.append("no certificate was asked for, so no proof sketch was written.")
    else:
        if pdf is None:
            pdf = shutil.which("pdflatex") is not None
            if not pdf:
                notes.append(
                    "pdflatex not found: the proof sketch is written as LaTeX only; for the PDF install TeX Live, "
                    f"e.g. `{INSTALL_HINT}`, and run `designer proof MODEL --pdf`."
                )
        proof = write_proof(
            d.analysis, folder, pdf=pdf, certificate=d.certificate, controller=controller, result=result,
            horizon=d.horizon_evidence, reruns=reruns,
            origins=d.bound_origins,
        )
        files["tex"] = proof.tex
        if proof.pdf is not None:
            files["pdf"] = proof.pdf
        if proof.log is not None and proof.log.is_file():  # pdflatex's log, kept beside the PDF
            files["latex_log"] = proof.log
    removed = folder.remove_stale_matching(DESIGN_FILES)
    if removed:
        notes.append(f"removed what an earlier run wrote here and this one did not: {', '.join(removed)}.")
    return DesignFiles(folder=out, files=files, notes=tuple(notes), result=result, design=d, reruns=reruns)
