"""One settings object for the whole design, and where each of its values came from.

:class:`DesignSettings` gathers what a design needs besides the model: the symbolic
choices (:class:`~designer.symbolic.settings.AnalysisSettings`: ``tau``, ``d``, the cost
weights ``c_i`` of (7)), the discretisation and solver of (6)
(:class:`~designer.control.settings.ControllerSettings`), the closed-loop run
(:class:`ClosedLoopSettings`), the certificate of (4) (:class:`CertificateSettings`) and
whether the designer proposes what nobody stated (:class:`ProposalSettings`).

:func:`design_settings` builds it in layers, each recorded in :attr:`DesignSettings.origins`:

1. the defaults (origin ``default``);
2. what the model file states in its ``[cost]``, ``[controller]`` and ``[closed_loop]``
   sections (origin ``model file``, or the section's own ``origin``, e.g. ``paper`` for the
   library's copies of the paper's vehicles), and with ``paper=True`` its ``[paper]``
   section: the paper's own experiment where it differs from the design (``designer paper``);
3. the caller's changes (origin ``command line``, ``form`` or ``argument``).

Every key has one meaning and one name (``docs/choosing-settings.md``):

>>> from designer.model import load_model
>>> s = design_settings(load_model("car"), {"duration": 10}, origin="command line")
>>> s.controller.horizon, s.origin("cost_weights").origin, s.origin("duration").origin
(400, 'paper', 'command line')

A layer that changes the solver without stating its own ``solver_options`` drops those of
the layers below: they were written for the other solver (the car's Ipopt "acceptable"
levels in its ``[paper]`` section), and the new one would refuse them.  The drop is recorded
as the origin of ``solver_options``:

>>> car = load_model("car")
>>> design_settings(car, paper=True).controller.solver_options[-1]
('acceptable_tol', 1e-06)
>>> s = design_settings(car, {"solver": "fatrop"}, origin="command line", paper=True)
>>> s.controller.solver_options, s.origin("solver_options").why.split(") ")[1]
((), "are ipopt's; not passed to fatrop")
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any, Mapping

from .control.settings import PLANT_TOLERANCE, ControllerSettings
from .errors import ParseError, SettingsError
from .model import Model, parse_number
from .symbolic.settings import AnalysisSettings

__all__ = [
    "CertificateSettings",
    "ClosedLoopSettings",
    "DesignSettings",
    "Origin",
    "ProposalSettings",
    "SETTING_GROUPS",
    "design_settings",
]

DEFAULT_DURATION = 20.0
"""Simulated seconds of a closed loop that neither the model file nor the caller sets."""
MAX_PLANT_TOLERANCE = 1e-6
"""The coarsest plant tolerance accepted (:class:`ClosedLoopSettings`)."""


@dataclass(frozen=True)
class ClosedLoopSettings:
    """The closed-loop run of a design.

    Attributes
    ----------
    start: start state as ``((name, value), ...)`` in absolute values of the controlled
        system's states; states not listed start at the setpoint.  ``None``: the default
        start (:func:`designer.default_start`).
    duration: simulated seconds.
    state_tolerances: ``((name, tolerance), ...)`` replacing the default tolerance of a
        state when the run is judged parked (1 mm for lengths, 1 degree for angles, 1 degree
        per second for their rates).
    plant_tolerance: absolute tolerance of the simulated plant (CVODES, relative tolerance
        1e-13): near the setpoint of a deep system the deepest coordinates fall far below
        the default 1e-13, and the plant's integration error then moves the value more than
        the controller does.
    """

    start: tuple[tuple[str, float], ...] | None = None
    duration: float = DEFAULT_DURATION
    state_tolerances: tuple[tuple[str, float], ...] = ()
    plant_tolerance: float = PLANT_TOLERANCE

    def __post_init__(self) -> None:
        if self.start is not None:
            object.__setattr__(self, "start", _pairs(self.start, "start", positive=False))
        duration = _float(self.duration, "duration")
        if not (duration > 0 and math.isfinite(duration)):
            raise SettingsError(f"the duration must be a positive number of seconds, got {self.duration!r}.")
        object.__setattr__(self, "duration", duration)
        object.__setattr__(self, "state_tolerances", _pairs(self.state_tolerances, "state tolerance", positive=True))
        tol = _float(self.plant_tolerance, "plant_tolerance")
        if not 0 < tol <= MAX_PLANT_TOLERANCE:
            why = (": a plant integrated more coarsely no longer follows the model the controller predicts with, "
                   "and its run says little about the controller") if tol > MAX_PLANT_TOLERANCE else ""
            raise SettingsError(f"plant_tolerance must be a number above 0 and at most {MAX_PLANT_TOLERANCE:g} "
                                f"(e.g. 1e-18), got {self.plant_tolerance!r}{why}.")
        object.__setattr__(self, "plant_tolerance", tol)


@dataclass(frozen=True)
class CertificateSettings:
    """The certified constants of the residual bound (4).

    Attributes
    ----------
    certify: compute them (the proof sketch needs them).
    rho: radius of the box ``|z|, |v| <= rho``; ``None`` lets the certificate choose.
    eta: exponent of (4); ``None`` takes the residual's, the largest possible.
    subdivisions: box pieces per residual component; ``None`` for the certificate's default.
    """

    certify: bool = True
    rho: object = None
    eta: object = None
    subdivisions: int | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.certify, bool):
            raise SettingsError(f"certify must be true or false, got {self.certify!r}.")
        if self.subdivisions is not None and (
            isinstance(self.subdivisions, bool) or not isinstance(self.subdivisions, int) or self.subdivisions < 1
        ):
            raise SettingsError(f"subdivisions must be a positive integer, got {self.subdivisions!r}.")

    def options(self) -> dict:
        """Keyword arguments of :func:`designer.certificate.analysis_certificate`."""
        out = {"rho": self.rho, "eta": self.eta}
        if self.subdivisions is not None:
            out["subdivisions"] = self.subdivisions
        return out


@dataclass(frozen=True)
class ProposalSettings:
    """Whether the designer proposes the settings nobody stated.

    Attributes
    ----------
    propose: fill in every setting left at its default from the analysis
        (:func:`designer.proposal.propose_settings`); ``False`` keeps the plain defaults.
    """

    propose: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.propose, bool):
            raise SettingsError(f"propose must be true or false, got {self.propose!r}.")


@dataclass(frozen=True)
class Origin:
    """Where one setting's value came from.

    Attributes
    ----------
    name: the setting (a field of one of the groups in :data:`SETTING_GROUPS`).
    origin: ``default``, ``model file``, ``paper``, ``proposed``, ``command line``, ``form``
        or ``argument``.
    why: one line: the file and section, the reason of a proposal, ...
    """

    name: str
    origin: str
    why: str = ""

    @property
    def from_file(self) -> bool:
        """Whether a model file stated the value (origin ``model file``, or a section's own
        ``origin`` such as ``paper``)."""
        return self.origin not in _NOT_FROM_FILE


#: The origins of values that no model file stated.
_NOT_FROM_FILE = ("default", "proposed", "command line", "form", "argument", "command")


#: Every setting by group; a name belongs to exactly one group.
SETTING_GROUPS: Mapping[str, tuple[str, ...]] = {
    "analysis": tuple(f.name for f in fields(AnalysisSettings)),
    "controller": tuple(f.name for f in fields(ControllerSettings)),
    "closed_loop": tuple(f.name for f in fields(ClosedLoopSettings)),
    "certificate": tuple(f.name for f in fields(CertificateSettings)),
    "proposal": tuple(f.name for f in fields(ProposalSettings)),
}
_GROUP_OF = {name: group for group, names in SETTING_GROUPS.items() for name in names}

#: The model file's settings sections and the groups whose keys each may state.
_FILE_SECTIONS: Mapping[str, tuple[str, ...]] = {
    "cost": ("analysis",),
    "controller": ("controller",),
    "closed_loop": ("closed_loop", "certificate", "proposal"),
    # the paper's own run (designer paper), where it differs from the design's settings
    "paper": ("controller", "closed_loop"),
}
#: Keys of a settings section that describe the section itself.
_SECTION_META = ("origin", "why")


@dataclass(frozen=True)
class DesignSettings:
    """Everything a design needs besides the model, with the origin of every value.

    Build it with :func:`design_settings`; change it with :meth:`with_changes` (which
    validates again and records the new origin).
    """

    analysis: AnalysisSettings = field(default_factory=AnalysisSettings)
    controller: ControllerSettings = field(default_factory=ControllerSettings)
    closed_loop: ClosedLoopSettings = field(default_factory=ClosedLoopSettings)
    certificate: CertificateSettings = field(default_factory=CertificateSettings)
    proposal: ProposalSettings = field(default_factory=ProposalSettings)
    origins: tuple[Origin, ...] = ()

    def origin(self, name: str) -> Origin:
        """Where setting ``name`` came from (``default`` when nobody stated it)."""
        _group(name)
        for o in reversed(self.origins):
            if o.name == name:
                return o
        return Origin(name, "default", "")

    def with_changes(self, changes: Mapping[str, Any], *, origin: str = "argument", why: str = "") -> "DesignSettings":
        """A copy with ``{setting: value}`` changed, validated, and recorded as ``origin``."""
        if not isinstance(changes, Mapping):
            raise SettingsError(f"the settings must be a mapping of setting names to values, e.g. {{'horizon': 40}}; "
                                f"got {type(changes).__name__} {changes!r}.")
        groups: dict[str, dict[str, Any]] = {}
        for name, value in changes.items():
            groups.setdefault(_group(name), {})[name] = _coerce(name, value)
        out = self
        for group, values in groups.items():
            try:
                out = replace(out, **{group: replace(getattr(out, group), **values)})
            except TypeError as exc:  # a value of the wrong kind, e.g. a list for dt
                raise SettingsError(f"invalid settings {sorted(values)}: {exc}.") from None
        new = tuple(Origin(name, origin, why) for name in changes)
        dropped = self._solver_options_dropped(out, changes)
        if dropped is not None:
            out = replace(out, controller=replace(out.controller, solver_options=()))
            new += (Origin("solver_options", origin, dropped),)
        named = {o.name for o in new}
        return replace(out, origins=tuple(o for o in out.origins if o.name not in named) + new)

    def _solver_options_dropped(self, new: "DesignSettings", changes: Mapping[str, Any]) -> str | None:
        """Why the solver options are dropped by ``changes``, or ``None`` when they are kept.

        Solver options are the options of one solver (Ipopt's ``acceptable_tol`` means nothing
        to fatrop, which refuses it): a change of the solver that states no options of its own
        does not pass on the ones stated for the previous solver.
        """
        old_solver, new_solver = self.controller.solver, new.controller.solver
        if "solver" not in changes or "solver_options" in changes or new_solver == old_solver:
            return None
        options = dict(self.controller.solver_options)
        if not options:
            return None
        source = self.origin("solver_options").origin
        return (f"the solver options {', '.join(sorted(options))} ({source}) are {old_solver}'s; "
                f"not passed to {new_solver}")

    def stated(self) -> dict[str, Origin]:
        """The settings that someone stated (not left at their default), by name."""
        return {o.name: o for o in self.origins}

    def without_proposals(self) -> "DesignSettings":
        """A copy with every proposed value back at its default: a design's settings changed
        with :meth:`with_changes` and designed again are proposed again around the change (a
        ``dt`` changed alone keeps the proposed horizon time, not the proposed ``N``)."""
        proposed = [o.name for o in self.origins if o.origin == "proposed"]
        out = self
        for name in proposed:
            group = getattr(out, _group(name))
            default = next(f for f in fields(group) if f.name == name)
            value = default.default_factory() if callable(default.default_factory) else default.default
            out = replace(out, **{_group(name): replace(group, **{name: value})})
        return replace(out, origins=tuple(o for o in self.origins if o.origin != "proposed"))

    def to_dict(self) -> dict:
        """JSON-able: the four groups and the origins (``analysis.json``, ``settings``)."""
        import json

        def plain(obj) -> dict:
            return json.loads(json.dumps(asdict(obj), default=str))

        return {
            "analysis": plain(self.analysis),
            "controller": plain(self.controller),
            "closed_loop": plain(self.closed_loop),
            "certificate": plain(self.certificate),
            "proposal": plain(self.proposal),
            "origins": {o.name: {"origin": o.origin, "why": o.why} for o in self.origins},
        }


def design_settings(
    model: Model,
    changes: Mapping[str, Any] | None = None,
    *,
    origin: str = "argument",
    why: str = "",
    paper: bool = False,
) -> DesignSettings:
    """The settings of a design of ``model``: defaults, then the model file's, then ``changes``.

    Parameters
    ----------
    model: the model; its ``settings`` (the file's ``[cost]``, ``[controller]`` and
        ``[closed_loop]`` sections) are applied over the defaults.
    changes: ``{setting: value}`` applied last, e.g. ``{"horizon": 40, "start": {"x": -1}}``;
        the names are the fields of the groups in :data:`SETTING_GROUPS`.
    origin, why: recorded for each of ``changes`` (``command line``, ``form``, ...).
    paper: apply the file's ``[paper]`` section too, after the others: the settings of the
        paper's own experiment where they differ from the design's (``designer paper``).

    Raises
    ------
    SettingsError
        For an unknown setting (with the closest name), a value of the wrong kind, or a
        setting in the wrong section of the model file.
    """
    settings = DesignSettings()
    label = model.source or model.name
    # [paper] last; without ``paper`` it is checked but not applied
    sections = sorted(model.settings, key=lambda item: item[0] == "paper")
    for section, pairs in sections:
        table = dict(pairs)
        file_origin = str(table.get("origin", "model file"))
        file_why = str(table.get("why", "")) or f"[{section}] of {label}"
        values = {k: v for k, v in table.items() if k not in _SECTION_META}
        for name in values:
            group = _group(name, where=f"[{section}] of {label}", section=section)
            if group not in _FILE_SECTIONS[section]:
                home = next(s for s, g in _FILE_SECTIONS.items() if group in g and s != "paper")
                raise SettingsError(f"{label}: {name!r} belongs in [{home}], not in [{section}].")
        try:
            applied = settings.with_changes(values, origin=file_origin, why=file_why)
        except (SettingsError, ParseError) as exc:  # a value of the wrong kind, or not a number
            raise SettingsError(f"{label}, [{section}]: {exc}", field=exc.field, entry=exc.entry) from None
        if section != "paper" or paper:
            settings = applied
    if changes:
        settings = settings.with_changes(changes, origin=origin, why=why)
    return settings


# -- helpers --------------------------------------------------------------------------------
def _group(name: str, where: str = "", section: str | None = None) -> str:
    if not isinstance(name, str):
        raise SettingsError(f"a setting's name is a string such as 'horizon', got {name!r}.")
    if name in _GROUP_OF:
        return _GROUP_OF[name]
    from .model._parsing import did_you_mean

    place = f" in {where}" if where else ""
    # the command line's --bounds are input bounds, a model file's [bounds] state bounds
    hint = (" (input bounds are 'input_bounds', the command line's --bounds; state bounds 'state_bounds', "
            "--state-bounds, added to a model file's [bounds])") if name == "bounds" else did_you_mean(name, _GROUP_OF)
    if name == "setpoint":  # the model's, not a setting: a trial looked for it among some 50 names
        hint = (" (the setpoint is the model's: load_model(...).with_setpoint({'x': 1}), --setpoint on the command "
                "line, [setpoint] in a model file)")
    if hint:  # the likely name says it; the whole list (some 50 names) would bury it
        raise SettingsError(f"unknown setting {name!r}{place}{hint}; "
                            "docs/model-format.md (Design settings) lists every setting.")
    # a model file's section may state the names of its own groups only: those are the ones to list
    groups = _FILE_SECTIONS.get(section, tuple(SETTING_GROUPS)) if section else tuple(SETTING_GROUPS)
    raise SettingsError(
        f"unknown setting {name!r}{place}; the settings{f' of [{section}]' if section else ''} are "
        + "; ".join(f"{g}: {', '.join(SETTING_GROUPS[g])}" for g in groups)
        + "."
    )


def _float(value: object, what: str) -> float:
    if isinstance(value, bool):
        raise SettingsError(f"{what} must be a number, got {value!r}.")
    if isinstance(value, (int, float)):
        return float(value)
    if not isinstance(value, str):  # a SymPy number, from the parser or the library
        try:
            return float(value)
        except (TypeError, ValueError):
            raise SettingsError(f"{what} must be a number, got {value!r}.") from None
    if value.strip().lower() == "nan":  # else the parser calls it an unknown name, true but no help
        raise SettingsError(f"{what} must be a number, got {value!r} (not a number).")
    return float(parse_number(value, where=what))


def _pairs(value: object, what: str, *, positive: bool) -> tuple[tuple[str, float], ...]:
    """``{name: number}`` or pairs -> sorted-by-appearance ``((name, float), ...)``, no name twice."""
    items = value.items() if isinstance(value, Mapping) else value
    try:
        items = [(k, v) for k, v in items]
    except (TypeError, ValueError):
        raise SettingsError(f"{what}: expected {{name: value}} pairs, got {value!r}.") from None
    out, seen = [], set()
    for name, v in items:
        name = getattr(name, "name", name)
        if not isinstance(name, str):
            raise SettingsError(f"{what}: names must be strings, got {name!r}.")
        if name in seen:
            raise SettingsError(f"{what}: {name!r} is given twice.")
        seen.add(name)
        x = _float(v, f"{what} {name}")
        if not math.isfinite(x):
            raise SettingsError(f"{what} {name}: must be finite, got {x}.")
        if positive and not x > 0:
            raise SettingsError(f"{what} {name}: must be positive, got {x}.")
        out.append((name, x))
    return tuple(out)


# Values that reach a validator which would read strings as SymPy: parsed here through the
# whitelist parser instead, so that a model file's strings are never handed to sympify.
_NUMERIC = {"dt", "tolerance", "objective_scale", "warm_mu_init", "time_limit", "restart_decrease"}


def _coerce(name: str, value: Any) -> Any:
    if name in _NUMERIC and isinstance(value, str) and value != "value":
        return float(parse_number(value, where=name))
    if name in ("input_bounds", "state_bounds") and isinstance(value, Mapping):
        return {k: _bound(v, f"{name} {k}") for k, v in value.items()}
    if name in ("cost_weights", "sizes", "kinematic_cost_weights", "kinematic_sizes") and value is not None:
        if isinstance(value, (str, bytes)) or not hasattr(value, "__iter__"):
            raise SettingsError(f"{name} must be a list of positive numbers, one per cost variable, got {value!r}.")
        return tuple(parse_number(v, where=name) if isinstance(v, str) else v for v in value)
    if name in ("tau", "d", "rho", "eta") and isinstance(value, str):
        return parse_number(value, where=name)
    if name == "solver_options" and isinstance(value, Mapping):
        return dict(value)
    return value


def _bound(value: Any, what: str) -> Any:
    if isinstance(value, str):
        return parse_number(value, where=what)
    if isinstance(value, (list, tuple)):
        return tuple(parse_number(v, where=what) if isinstance(v, str) else v for v in value)
    return value
