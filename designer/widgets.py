"""An interactive model designer for Jupyter (ipywidgets).

:class:`ModelDesigner` is a form for a new vehicle: name, states, inputs,
parameters, the kinematics ``G(q)`` (or the dynamics ``f(x, u)`` of a system with
drift), setpoint, state bounds, actuator dynamics and the controller's settings.
A drop-down fills the form from a library model.  Three buttons run the design:

* **Analyze**: :func:`designer.design` and the results as LaTeX (growth
  vector, weights, privileged coordinates, homogeneous approximation, ``(r, s, tau)``,
  residual bound (4), stage cost (7));
* **Simulate**: the closed loop with a progress bar and a live plot of the optimal
  value, then plots of the path and of the value;
* **Export**: the standalone controller module and the proof sketch (``.tex``) as
  files in a folder, with download links.

A mistake in an entry is shown beside the field it concerns (a red label), never as
a traceback.  Everything is reachable from Python, so the form can be driven without
a browser (this is what the tests do)::

    >>> from designer.widgets import ModelDesigner            # doctest: +SKIP
    >>> form = ModelDesigner()                                 # doctest: +SKIP
    >>> form.library.value = "car-trailer-1"                   # doctest: +SKIP
    >>> form.fields["G"].value = "cos(theta0), 0\\n..."       # doctest: +SKIP
    >>> form.analyze_button.click()                            # doctest: +SKIP
    >>> form.errors["G"].value                                 # doctest: +SKIP

In a notebook, ``ModelDesigner()`` as the last line of a cell shows the form.

Entry syntax
------------
* lists of names and numbers are separated by commas: ``x, y, theta``;
* assignments by commas or new lines: ``l = 1, c_v = 0.1``;
* ``G``: one line per state, the entries of a line separated by commas
  (``cos(theta), 0``); ``f``: one entry per line;
* a state bound is ``phi = pi/3`` (meaning ``[-pi/3, pi/3]``) or ``phi = -1 : 2``.

Expressions use the whitelist of :mod:`designer.model._parsing` (``sin``, ``cos``, ``tan``,
``sqrt``, ``exp``, ``pi``, ...); nothing the user types is evaluated as Python.
"""

from __future__ import annotations

import base64
import html
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import sympy as sp

from .errors import DesignerError, DomainError, FieldError, NotBracketGenerating
from .model._loading import library_models, load_model, model_from_strings
from .model._model import Model

try:  # the widgets are an optional extra
    import ipywidgets as W
except ImportError as exc:  # pragma: no cover - depends on the environment
    raise ImportError(
        "designer.widgets needs ipywidgets; install it with `pip install 'designer[notebooks]'` "
        "(or `pip install ipywidgets jupyterlab`)."
    ) from exc

__all__ = ["FieldError", "ModelDesigner", "FIELDS", "split_top_level"]

#: The form's fields: key -> (label, placeholder, multi-line).
FIELDS: Mapping[str, tuple[str, str, bool]] = {
    "name": ("Name", "my vehicle", False),
    "states": ("States", "x, y, theta", False),
    "inputs": ("Inputs", "v1, v2", False),
    "parameters": ("Parameters", "l = 1, m = 2", False),
    "kind": ("Model kind", "", False),
    "G": ("G(q)", "one line per state, entries separated by commas:\ncos(theta), 0\nsin(theta), 0\n0, 1", True),
    "f": ("f(x, u)", "one entry per line:\nx4\nu1*cos(x3)/m", True),
    "setpoint": ("Setpoint", "phi = pi/6   (states not named are 0)", False),
    "bounds": ("State bounds", "phi = pi/3   or   phi = -1 : 2", False),
    "actuation_D": ("Actuation D", "1/m, 1/J   (vdot = diag(D) u; empty: kinematics only)", False),
    "actuation_inputs": ("Actuation inputs", "u1, u2", False),
    "dt": ("Sampling time dt (s)", "empty: proposed by the designer", False),
    "horizon": ("Horizon N", "empty: proposed by the designer", False),
    "input_bounds": ("Input bounds", "u1 = 0.2, u2 = pi/5   (empty: none)", False),
    "start": ("Start state", "x = -1.5, y = 0.75   (absolute; empty: the default start)", False),
    "duration": ("Duration (s)", "empty: proposed by the designer", False),
}

#: The form's fields that are settings of the design (the others describe the model).
_SETTING_FIELDS = ("dt", "horizon", "input_bounds", "start", "duration")

LIVE_FRAMES = 25
"""How often the live plot of a running simulation is redrawn (frames per run)."""

_KINDS = (("driftless: qdot = G(q) v", "driftless"), ("with drift: xdot = f(x, u)", "drift"))

#: The model-file fields (an error's ``field``) that the form names differently; the
#: others (``"G"``, ``"states"``, ``"setpoint"``, ``"actuation_D"``, ...) are the same.
_FORM_FIELDS: Mapping[str, str] = {"kinematics": "G", "dynamics": "f", "actuation": "actuation_D"}


# -- reading the entries -----------------------------------------------------------------
def split_top_level(text: str, separators: str = ",", *, field: str = "", what: str = "entry") -> list[str]:
    """Split ``text`` at ``separators`` outside parentheses; stripped, empty pieces dropped.

    Raises :class:`FieldError` (for ``field``) on unbalanced parentheses, so that
    ``cos(theta, 0`` is reported as such and not as a wrong number of entries.

    >>> split_top_level("atan2(y, x), 0")
    ['atan2(y, x)', '0']
    """
    pieces, depth, current = [], 0, []
    for ch in text:
        if ch in "([":
            depth += 1
        elif ch in ")]":
            depth -= 1
            if depth < 0:
                raise FieldError(field, f"{what}: {text.strip()!r} closes a parenthesis that was never opened.")
        if ch in separators and depth == 0:
            pieces.append("".join(current))
            current = []
        else:
            current.append(ch)
    if depth > 0:
        unclosed = "a parenthesis that is" if depth == 1 else f"{depth} parentheses that are"
        raise FieldError(field, f"{what}: {text.strip()!r} opens {unclosed} never closed.")
    pieces.append("".join(current))
    return [p.strip() for p in pieces if p.strip()]


def _names(text: str, field: str) -> list[str]:
    return split_top_level(text, ",", field=field, what="list")


def _assignments(text: str, field: str) -> dict[str, str]:
    """``a = 1, b = pi/2`` (commas or new lines) as ``{"a": "1", "b": "pi/2"}``."""
    out: dict[str, str] = {}
    for piece in split_top_level(text, ",\n;", field=field, what="entry"):
        name, sep, value = piece.partition("=")
        name, value = name.strip(), value.strip()
        if not sep or not name or not value:
            raise FieldError(field, f"{piece!r} is not an assignment; write name = value, e.g. l = 1.", entry=piece)
        if name in out:
            raise FieldError(field, f"{name!r} is given twice.", entry=name)
        out[name] = value
    return out


def _rows(text: str, field: str) -> list[list[str]]:
    lines = [line for line in text.splitlines() if line.strip()]
    if not lines:
        raise FieldError(field, "empty; give one line per state, entries separated by commas, e.g. cos(theta), 0.")
    rows = []
    return [split_top_level(line, ",", field=field, what=f"line {i}") for i, line in enumerate(lines, start=1)]


def _bounds(text: str, field: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for name, value in _assignments(text, field).items():
        if ":" in value:
            lo, _, hi = value.partition(":")
            out[name] = [lo.strip(), hi.strip()]
        else:
            out[name] = value
    return out


def _number(text: str, field: str, *, integer: bool = False, positive: bool = True) -> float | int:
    from .model._parsing import parse_number

    try:
        value = parse_number(text.strip(), where=FIELDS[field][0])
    except DesignerError as exc:
        raise FieldError(field, str(exc)) from None
    number = float(value)
    if integer:
        if number != int(number):
            raise FieldError(field, f"must be a whole number, got {text.strip()!r}.")
        number = int(number)
    if positive and not number > 0:
        raise FieldError(field, f"must be positive, got {text.strip()!r}.")
    return number


def _strings(exprs) -> str:
    return ", ".join(sp.sstr(e) for e in exprs)


def _tuple(items) -> str:
    return "(" + ", ".join(sp.latex(sp.sympify(x)) for x in items) + ")"


@dataclass(frozen=True)
class _Entries:
    """What the form holds, read and checked: the model and the settings of its design."""

    model: Model
    settings: Any


# -- the form ----------------------------------------------------------------------------
class ModelDesigner:
    """The interactive model designer (see the module docstring).

    Parameters
    ----------
    start_from:
        A library model to fill the form with (``"car-trailer-1"``); default empty.
    out_dir:
        Folder for exported files (one sub-folder per model).
    certify:
        Certify the constants of the residual bound (4) on Analyze (interval arithmetic;
        a second or so).

    Attributes
    ----------
    library: drop-down of library models; choosing one fills the form.
    fields: ``{key: widget}`` for the keys of :data:`FIELDS`.
    errors: ``{key: HTML label}`` beside each field; empty when the entry is fine.
    status: an HTML line for messages that concern no single field.
    analyze_button, simulate_button, export_button: the buttons.
    analysis_view: ``HTMLMath`` with the analysis in LaTeX (MathJax renders it).
    plot_output: ``Output`` area of the simulation: progress bar, summary and plots.
    live_output: ``Output`` area of the live plot of ``V(t)`` while a simulation runs;
        ``live_trace`` holds its data ``(times, values)``.
    export_output: ``HTML`` with download links of the exported files.
    design: the last :class:`designer.Design`, or ``None``.
    result: the last :class:`designer.control.simulation.SimulationResult`, or ``None``.
    figures: the figures of the last simulation.
    exported: ``{"controller": path, "proof": path}`` of the last export.
    """

    def __init__(self, start_from: str | None = None, *, out_dir: str | Path = "designer-export",
                 certify: bool = True) -> None:
        self.out_dir = Path(out_dir)
        self.certify = certify
        self.design = None
        self.result = None
        self.figures: list[Any] = []
        self.exported: dict[str, Path] = {}
        self._design_key: tuple | None = None

        models = library_models()
        self.library = W.Dropdown(
            options=[("(start from a library model)", "")] + [(f"{k}: {v}"[:90], k) for k, v in models.items()],
            value="",
            description="Library",
            layout=W.Layout(width="640px"),
            style={"description_width": "150px"},
        )
        self.library.observe(self._on_library, names="value")

        self.fields: dict[str, W.Widget] = {}
        self.errors: dict[str, W.HTML] = {}
        for key, (label, placeholder, multiline) in FIELDS.items():
            common = dict(description=label, style={"description_width": "150px"})
            if key == "kind":
                widget = W.Dropdown(options=_KINDS, value="driftless", layout=W.Layout(width="420px"), **common)
                widget.observe(lambda change: self._show_kind(), names="value")
            elif multiline:
                widget = W.Textarea(placeholder=placeholder, layout=W.Layout(width="420px", height="110px"), **common)
            else:
                widget = W.Text(placeholder=placeholder, layout=W.Layout(width="420px"), **common)
            self.fields[key] = widget
            self.errors[key] = W.HTML(value="", layout=W.Layout(width="420px"))
        self.fields["dt"].value = "0.1"
        self.fields["horizon"].value = "20"
        self.fields["duration"].value = "20"

        self.status = W.HTML(value="")
        self.analyze_button = W.Button(description="Analyze", button_style="primary", icon="calculator")
        self.simulate_button = W.Button(description="Simulate", button_style="success", icon="play")
        self.export_button = W.Button(description="Export", button_style="info", icon="download")
        self.analyze_button.on_click(lambda _: self.analyze())
        self.simulate_button.on_click(lambda _: self.simulate())
        self.export_button.on_click(lambda _: self.export())

        self.analysis_view = W.HTMLMath(value="")
        self.plot_output = W.Output()
        self.live_output = W.Output()
        self.live_trace: tuple[list[float], list[float]] = ([], [])
        self.export_output = W.HTML(value="")
        self._rows = {key: W.HBox([self.fields[key], self.errors[key]]) for key in FIELDS}
        self._show_kind()
        if start_from:
            self.library.value = start_from

    # -- display ------------------------------------------------------------------------------
    def widget(self) -> W.Widget:
        """The whole form as one widget."""
        rows = self._rows
        model_box = W.VBox([rows[k] for k in ("name", "states", "inputs", "parameters", "kind", "G", "f",
                                              "setpoint", "bounds", "actuation_D", "actuation_inputs")])
        control_box = W.VBox([rows[k] for k in ("dt", "horizon", "input_bounds", "start", "duration")])
        return W.VBox([
            self.library,
            W.HTML("<b>Model</b>"),
            model_box,
            W.HTML("<b>Controller and closed loop</b>"),
            control_box,
            W.HBox([self.analyze_button, self.simulate_button, self.export_button]),
            self.status,
            self.analysis_view,
            self.plot_output,
            self.live_output,
            self.export_output,
        ])

    def _ipython_display_(self) -> None:
        from IPython.display import display

        display(self.widget())

    def _show_kind(self) -> None:
        drift = self.fields["kind"].value == "drift"
        for key, hidden in (("G", drift), ("f", not drift), ("actuation_D", drift), ("actuation_inputs", drift)):
            self._rows[key].layout.display = "none" if hidden else None

    # -- filling the form -------------------------------------------------------------------
    def _on_library(self, change: Mapping[str, Any]) -> None:
        if change["new"]:
            self.fill(change["new"])

    def fill(self, model: Model | str) -> None:
        """Fill the form from a model (or a library name), with the settings of its design
        (the ones its file states, e.g. the paper's for the paper's vehicles)."""
        from ._design import default_start
        from .settings import design_settings

        self._clear_errors()
        try:
            model = load_model(model) if isinstance(model, str) else model
            settings = design_settings(model)
        except DesignerError as exc:
            self._set_status(str(exc))
            return
        # the pose and the file's settings are not fields of the form: they stay with it
        self._base = model
        f = self.fields
        f["name"].value = model.name
        f["states"].value = ", ".join(s.name for s in model.states)
        f["inputs"].value = ", ".join(s.name for s in model.inputs)
        f["parameters"].value = ", ".join(f"{p.name} = {sp.sstr(v)}" for p, v in model.parameters)
        if model.kind == "driftless":
            f["kind"].value = "driftless"
            f["G"].value = "\n".join(_strings(model.G.row(i)) for i in range(model.n))
            f["f"].value = ""
        else:
            f["kind"].value = "drift"
            f["f"].value = "\n".join(sp.sstr(e) for e in model.f)
            f["G"].value = ""
        f["setpoint"].value = ", ".join(
            f"{s.name} = {sp.sstr(v)}" for s, v in zip(model.states, model.setpoint) if v != 0
        )
        f["bounds"].value = ", ".join(
            f"{s.name} = {sp.sstr(i.end)}" if i.start == -i.end else f"{s.name} = {sp.sstr(i.start)} : {sp.sstr(i.end)}"
            for s, i in model.state_bounds
        )
        act = model.actuation
        f["actuation_D"].value = _strings(act.D) if act else ""
        f["actuation_inputs"].value = ", ".join(u.name for u in act.inputs) if act else ""
        # a setting nobody stated stays empty: the designer proposes it (shown after Analyze)
        s = settings.controller

        def stated(name: str, text: str) -> str:
            return text if settings.origin(name).origin != "default" else ""

        f["dt"].value = stated("dt", f"{s.dt:g}")
        f["horizon"].value = stated("horizon", str(s.horizon))
        f["input_bounds"].value = stated("input_bounds", ", ".join(
            f"{k} = {hi:g}" if lo == -hi else f"{k} = {lo:g} : {hi:g}" for k, (lo, hi) in s.input_bounds
        ))
        f["duration"].value = stated("duration", f"{settings.closed_loop.duration:g}")
        start = settings.closed_loop.start
        f["start"].value = "" if start is None else ", ".join(f"{k} = {v:g}" for k, v in start)

    # -- reading the form ----------------------------------------------------------------------
    def read_model(self) -> Model:
        """The model the form describes.

        Raises :class:`~designer.errors.DesignerError`: a :class:`FieldError` (``field`` a
        key of :data:`FIELDS`) for an entry the form cannot read, otherwise the loader's
        error, whose ``field`` is the model file's name of the wrong field.
        """
        f = {key: widget.value for key, widget in self.fields.items()}
        arguments: dict[str, Any] = {
            "name": f["name"].strip() or "my vehicle",
            "states": _names(f["states"], "states"),
            "inputs": _names(f["inputs"], "inputs"),
            "parameters": _assignments(f["parameters"], "parameters"),
            "setpoint": _assignments(f["setpoint"], "setpoint") or None,
            "state_bounds": _bounds(f["bounds"], "bounds") or None,
            "source": "designer.widgets",
        }
        base = getattr(self, "_base", None)
        if base is not None and {s.name for s in base.states} == set(arguments["states"]):
            # the form was filled from this model: keep what the form does not show
            arguments["pose"] = base.pose and {"position": base.pose.position, "heading": base.pose.heading}
            arguments["settings"] = {section: dict(pairs) for section, pairs in base.settings}
            arguments["source"] = base.source
        if not arguments["states"]:
            raise FieldError("states", "declare at least one state, e.g. x, y, theta.")
        if not arguments["inputs"]:
            raise FieldError("inputs", "declare at least one input, e.g. v1, v2.")
        if f["kind"] == "driftless":
            arguments["G"] = _rows(f["G"], "G")
            D = _names(f["actuation_D"], "actuation_D")
            act_inputs = _names(f["actuation_inputs"], "actuation_inputs")
            if D or act_inputs:
                if not act_inputs:
                    raise FieldError("actuation_inputs", "name the inputs of the actuator dynamics, e.g. u1, u2.")
                if not D:
                    raise FieldError("actuation_D", "give one constant per kinematic input, e.g. 1/m, 1/J.")
                arguments["actuation"] = {"D": D, "inputs": act_inputs}
        else:
            lines = [line.strip() for line in f["f"].splitlines() if line.strip()]
            if not lines:
                raise FieldError("f", "empty; give one entry of f(x, u) per line.")
            for line in lines:
                split_top_level(line, "", field="f", what="entry")  # parenthesis check
            arguments["f"] = lines
        return model_from_strings(**arguments)

    def read(self) -> _Entries:
        """The model and the settings of its design the form describes: the model's own
        settings, with the form's non-empty entries where they differ (origin ``form``);
        what stays empty the designer proposes."""
        from .settings import design_settings

        model = self.read_model()
        base = design_settings(model)
        f = {key: widget.value.strip() for key, widget in self.fields.items() if key in _SETTING_FIELDS}
        entries: dict[str, Any] = {}
        if f["dt"]:
            entries["dt"] = float(_number(f["dt"], "dt"))
        if f["horizon"]:
            entries["horizon"] = _number(f["horizon"], "horizon", integer=True)
        if f["duration"]:
            entries["duration"] = float(_number(f["duration"], "duration"))
        if f["input_bounds"]:
            entries["input_bounds"] = _bounds(f["input_bounds"], "input_bounds")
        if f["start"]:
            entries["start"] = {k: float(_number(v, "start", positive=False))
                                for k, v in _assignments(f["start"], "start").items()}
        current = {
            "dt": base.controller.dt,
            "horizon": base.controller.horizon,
            "duration": base.closed_loop.duration,
            "input_bounds": dict(base.controller.input_bounds),
            "start": dict(base.closed_loop.start) if base.closed_loop.start is not None else None,
        }
        changes = {}
        for key, value in entries.items():
            try:
                if key == "input_bounds":
                    value_now = dict(base.with_changes({key: value}).controller.input_bounds)
                elif key == "start":
                    value_now = dict(value)
                else:
                    value_now = value
            except DesignerError as exc:
                raise FieldError(key, str(exc)) from None
            if value_now != current[key] or base.origin(key).origin == "default":
                changes[key] = value
        try:
            settings = base.with_changes(changes, origin="form")
        except DesignerError as exc:
            raise FieldError(next(iter(changes), "dt"), str(exc)) from None
        return _Entries(model=model, settings=settings)

    # -- the buttons ---------------------------------------------------------------------------
    def analyze(self) -> bool:
        """Analyze the form's model; the results go to :attr:`analysis_view`.  ``True`` on success."""
        d = self._design()
        if d is None:
            return False
        self.analysis_view.value = self.analysis_html(d)
        return True

    def simulate(self) -> bool:
        """Simulate the closed loop (progress bar, then plots).  ``True`` on success."""
        d = self._design()
        if d is None:
            return False
        self.plot_output.clear_output()
        self.live_trace = ([], [])
        every = max(1, int(round(d.duration / d.settings.controller.dt)) // LIVE_FRAMES)

        def on_step(step: int, t: float, x, value: float) -> None:
            self.live_trace[0].append(t)
            self.live_trace[1].append(value)
            if step % every == 0:
                self._draw_live()

        try:
            with self.plot_output:
                result = d.simulate(progress=True, on_step=on_step)
        except DesignerError as exc:
            self._report(exc)
            return False
        except Exception as exc:  # a solver failure is no reason for a traceback in the form
            self._set_status(f"the simulation failed unexpectedly ({type(exc).__name__}: {exc}); please report it.")
            return False
        self.result = result
        self.figures = [result.plot_path(), result.plot_value()]
        self.plot_output.clear_output()
        self.live_output.clear_output()
        if _in_kernel():
            from IPython.display import display

            with self.plot_output:
                print(result)
                for fig in self.figures:
                    display(fig)
        import matplotlib.pyplot as plt  # the plots above chose the backend

        for fig in self.figures:
            plt.close(fig)  # shown once, in the Output area, not again at the end of the cell
        self._set_status(f"closed loop: {_accuracy_text(result)}", ok=True)
        return True

    def _draw_live(self) -> None:
        """Redraw the value function so far (the live plot of a running simulation)."""
        if not _in_kernel():
            return
        import matplotlib.pyplot as plt
        from IPython.display import clear_output, display

        ts, values = self.live_trace
        fig, ax = plt.subplots(figsize=(6, 2.4))
        ax.semilogy(ts, np.maximum(values, np.finfo(float).tiny))
        ax.set_xlabel("time t in s")
        ax.set_ylabel("value V")
        ax.set_title("running ...")
        ax.grid(True, alpha=0.3)
        with self.live_output:
            clear_output(wait=True)
            display(fig)
        plt.close(fig)

    def export(self) -> bool:
        """Write ``controller.py`` and ``proof-<model>.tex`` to :attr:`out_dir`; show links."""
        d = self._design()
        if d is None:
            return False
        folder = self.out_dir / _slug(d.model.name)
        files: dict[str, Path] = {}
        try:
            folder.mkdir(parents=True, exist_ok=True)
            files["controller"] = folder / "controller.py"
            files["controller"].write_text(d.controller_source(), encoding="utf-8")
            files["proof"] = folder / f"proof-{_slug(d.model.name)}.tex"
            files["proof"].write_text(d.proof_tex(), encoding="utf-8")
        except DesignerError as exc:
            self._report(exc)
            return False
        except OSError as exc:
            self._set_status(f"cannot write to {folder}: {exc.strerror}.")
            return False
        except Exception as exc:  # never a traceback in the form
            self._set_status(f"the export failed unexpectedly ({type(exc).__name__}: {exc}); please report it.")
            return False
        self.exported = files
        links = [_download_link(path) for path in files.values()]
        note = "".join(f"<br><i>{html.escape(n)}</i>" for n in d.notes)
        self.export_output.value = "Exported: " + " &nbsp; ".join(links) + note
        self._set_status(f"wrote {', '.join(str(p) for p in files.values())}", ok=True)
        return True

    # -- rendering --------------------------------------------------------------------------------
    @staticmethod
    def analysis_html(d) -> str:
        """The analysis of a :class:`~designer.Design` as HTML with LaTeX (for ``HTMLMath``)."""
        return "".join(f"<p>{line}</p>" for line in analysis_lines(d))

    # -- internals ----------------------------------------------------------------------------------
    def _design(self):
        """The design for the current entries (cached while they do not change), or ``None``."""
        from ._design import design

        self._clear_errors()
        key = tuple(w.value for w in self.fields.values())
        if self.design is not None and key == self._design_key:
            return self.design
        try:
            entries = self.read()
            settings = entries.settings
            if not self.certify:
                settings = settings.with_changes({"certify": False}, origin="form")
            d = design(entries.model, settings)
        except DesignerError as exc:
            self._report(exc)
            return None
        except Exception as exc:  # never a traceback in the form
            self._set_status(f"the design failed unexpectedly ({type(exc).__name__}: {exc}); please report it.")
            return None
        self.design, self._design_key = d, key
        self._set_status(f"designed {d.model.name}", ok=True)  # plain text: _set_status escapes it, once
        return d

    def _report(self, exc: DesignerError) -> None:
        field = _form_field(exc, self.fields["kind"].value)
        if field is not None:
            self._set_error(field, str(exc))
            self._set_status(f"please correct the entry {FIELDS[field][0]!r}.")
        else:
            self._set_status(str(exc))

    def _set_error(self, field: str, message: str) -> None:
        self.errors[field].value = f'<span style="color:#b00020">&#9888; {html.escape(message)}</span>'

    def _set_status(self, message: str, ok: bool = False) -> None:
        """Show ``message``, plain text (never HTML: it is escaped here, so callers must not escape it)."""
        color = "#1b5e20" if ok else "#b00020"
        self.status.value = f'<span style="color:{color}">{html.escape(message)}</span>'

    def _clear_errors(self) -> None:
        for label in self.errors.values():
            label.value = ""
        self.status.value = ""



def _form_field(exc: DesignerError, kind: str) -> str | None:
    """The field of the form that ``exc`` concerns (``kind``: the form's model kind), or ``None``."""
    field = _FORM_FIELDS.get(exc.field, exc.field)
    if field is None:
        # Both fail at the setpoint without a wrong entry: the rank condition is a
        # property of the dynamics, a point outside the domain one of the setpoint.
        if isinstance(exc, NotBracketGenerating):
            field = "G"
        elif isinstance(exc, DomainError):
            field = "setpoint"
    if field == "G" and kind == "drift":
        field = "f"  # a drift model's form has no G; its f plays G's part
    return field if field in FIELDS else None


def analysis_lines(d) -> list[str]:
    """The analysis of a design as lines of HTML with inline (``$...$``) and display LaTeX."""
    a = d.analysis
    model = d.model
    # the name is text, not LaTeX: MathJax must not typeset a "$" in it (HTMLMath typesets every $...$)
    lines = [f'<b><span class="tex2jax_ignore mathjax_ignore">{html.escape(model.name)}</span></b> ({model.kind}), setpoint '
             f"${_tuple(model.setpoint)}$ in ${_tuple(model.states)}$"]
    if model.kind == "driftless":
        la = a.lie_algebra
        q = sp.Matrix(model.states)
        lines.append(f"$$\\dot{{{sp.latex(q)}}} = {sp.latex(model.G)} {sp.latex(sp.Matrix(model.inputs))}$$")
        lines.append(f"growth vector $(n_1, \\dots, n_r) = {_tuple(la.growth_vector)}$, degree of nonholonomy "
                     f"$r = {la.degree_of_nonholonomy}$" + ("" if la.regular else " (the setpoint is singular)"))
        lines.append(f"adapted frame ${', '.join(html.escape(label) for label in la.frame_labels)}$")
        pc = a.coordinates
        lines.append(f"weights $w = {_tuple(pc.weights)}$")
        rows = " \\\\ ".join(f"{sp.latex(s)} &= {sp.latex(e)} && (w = {w})"
                             for s, e, w in zip(pc.symbols, pc.z_of_q, pc.weights))
        lines.append("privileged coordinates at the setpoint" + ("" if pc.aligned else
                     " (not the model's own coordinates: linear and polynomial corrections needed)") +
                     f"$$\\begin{{aligned}}{rows}\\end{{aligned}}$$")
        h = a.approximation.h
        lines.append("homogeneous approximation $$\\dot z = " + sp.latex(sp.Matrix(h)) + "$$")
    hp = a.homogeneity
    lines.append(f"homogeneity $r = {_tuple(hp.r)}$, $s = {_tuple(hp.s)}$, $\\tau = {sp.latex(hp.tau)}$")
    if model.kind == "drift":
        rows = " \\\\ ".join(f"\\dot {sp.latex(x)} &= {sp.latex(e)}" for x, e in zip(hp.states, hp.h))
        lines.append(f"homogeneous approximation $$\\begin{{aligned}}{rows}\\end{{aligned}}$$")
    ext = getattr(a, "extension", None)
    if ext is not None:
        lines.append(f"second-order extension (Proposition 3.1): $\\bar r = {_tuple(ext.homogeneity.r)}$, "
                     f"$\\bar s = {_tuple(ext.homogeneity.s)}$")
    eta = a.residual.eta
    eta_tex = sp.latex(eta) if eta is not None else r"\infty"
    lines.append(f"residual (4): $\\eta = {eta_tex}$")
    cert = d.certificate
    if cert is not None:
        from .certificate import format_constant

        lines.append(f"certified constants: $\\rho = {sp.latex(sp.sympify(cert.rho))}$, "
                     f"$M = {format_constant(cert.M)}$, $\\eta = {sp.latex(sp.sympify(cert.eta))}$")
    cost = a.stage_cost
    lines.append(f"stage cost (7), $d = {sp.latex(cost.d)}$: $$\\ell = {sp.latex(cost.expression)}$$")
    if ext is not None:
        lines.append(f"stage cost of the extension (controller): $$\\ell = {sp.latex(ext.stage_cost.in_states)}$$")
    for note in d.notes:
        lines.append(f"<i>{html.escape(note)}</i>")
    s = d.settings.controller
    origin = {name: d.settings.origin(name).origin for name in ("dt", "horizon", "duration")}
    lines.append(f"controller (6): $\\Delta t = {s.dt:g}$ s ({origin['dt']}), $N = {s.horizon}$ ({origin['horizon']}), "
                 f"solver {s.solver}; closed loop of {d.duration:g} s ({origin['duration']})")
    return lines


def _in_kernel() -> bool:
    """Whether we run inside a Jupyter kernel (where ``Output`` widgets capture display)."""
    try:
        from IPython import get_ipython
    except ImportError:  # pragma: no cover
        return False
    shell = get_ipython()
    return shell is not None and hasattr(shell, "kernel")


def _accuracy_text(result) -> str:
    t = result.first_accuracy_time
    return "accuracy not reached" if t is None else f"first sub-mm, sub-degree accuracy at t = {t:.2f} s"


def _slug(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "-", name).strip("-").lower() or "model"


def _download_link(path: Path) -> str:
    """An HTML download link carrying the file's content (works without a file server), and its path."""
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    mime = "text/x-python" if path.suffix == ".py" else "application/x-tex"
    return (f'<a download="{html.escape(path.name)}" href="data:{mime};base64,{data}" target="_blank">'
            f"{html.escape(path.name)}</a> <small>({html.escape(str(path))})</small>")
