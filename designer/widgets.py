"""An interactive model designer for Jupyter (ipywidgets).

:class:`ModelDesigner` is a form for a new vehicle: name, states, inputs,
parameters, the kinematics ``G(q)`` (or the dynamics ``f(x, u)`` of a system with
drift), setpoint, state bounds, actuator dynamics and the controller's settings.
A drop-down fills the form from a library model.  Three buttons run the design:

* **Analyze**: :func:`designer.design` and the results as LaTeX (growth
  vector, weights, privileged coordinates, homogeneous approximation, ``(r, s, tau)``,
  residual bound (4), stage cost (7));
* **Simulate**: the closed loop with a progress bar and a live plot of the optimal
  value, then plots of the path and of the value; **Stop** ends a running closed loop
  after the current step and keeps (and plots) what ran;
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

Stopping a run in Jupyter: the kernel handles a button's click only between two
messages, and a running simulation (started by Simulate, or by ``form.simulate()`` in a
cell) is one message; the click on Stop waits behind it.  Pumping the kernel's messages
from inside the run is neither cheap nor safe with ipykernel 7 (its message loop is
asynchronous and would run other cells inside this one), so the form does not try:
inside a running cell use **Kernel > Interrupt** (or the stop square of the toolbar).
The simulation turns that ``KeyboardInterrupt`` into a partial result, which the form
keeps and plots exactly as after Stop.  ``stop_button`` (or :meth:`ModelDesigner.stop`)
acts at once whenever the click reaches the form during a run (from Python, from a
thread, or a front end that delivers it).

The outputs below the buttons always belong together: Analyze, and choosing a library
model, clear the analysis, the plots, the live plot and the export links before
showing anything new; Simulate analyzes again when the entries changed since the
analysis shown.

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
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import sympy as sp

from ._form import (
    FIELDS,
    _assignments,
    _bounds,
    _names,
    _number,
    _rows,
    _strings,
    analysis_lines,
    split_top_level,
)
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


#: The form's fields that are settings of the design (the others describe the model).
_SETTING_FIELDS = ("dt", "horizon", "input_bounds", "start", "duration")

LIVE_INTERVAL = 0.5
"""Least wall time (s) between two redraws of the live plot of a running simulation.  The
interval also grows to ten times the cost of the last redraw, so the live plot takes
under 10 % of a run however slow drawing is."""

STOPPED = "stopped"
"""What the status line says (first word) after a run ended by Stop or Kernel > Interrupt."""

_KINDS = (("driftless: qdot = G(q) v", "driftless"), ("with drift: xdot = f(x, u)", "drift"))

#: The model-file fields (an error's ``field``) that the form names differently; the
#: others (``"G"``, ``"states"``, ``"setpoint"``, ``"actuation_D"``, ...) are the same.
_FORM_FIELDS: Mapping[str, str] = {"kinematics": "G", "dynamics": "f", "actuation": "actuation_D"}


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
    fields: ``{key: widget}`` for the keys of ``FIELDS`` (the form's fields).
    errors: ``{key: HTML label}`` beside each field; empty when the entry is fine.
    status: an HTML line for messages that concern no single field.
    analyze_button, simulate_button, export_button: the buttons.
    stop_button: ends a running simulation after its current step (disabled unless one
        runs); see the module docstring for Jupyter's Kernel > Interrupt.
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
        self._shown = None  # the design whose analysis analysis_view shows
        self._stop_requested = False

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
        self.stop_button = W.Button(description="Stop", button_style="danger", icon="stop", disabled=True,
                                    tooltip="end the running closed loop after this step (inside a running "
                                            "cell: Kernel > Interrupt)")
        self.stop_button.on_click(lambda _: self.stop())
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
            W.HBox([self.analyze_button, self.simulate_button, self.stop_button, self.export_button]),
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
            self._clear_outputs()
            self.fill(change["new"])

    def fill(self, model: Model | str) -> None:
        """Fill the form from a model (or a library name), with the settings of its design
        (the ones its file states, e.g. the paper's for the paper's vehicles)."""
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
        key of ``FIELDS`` (the form's fields)) for an entry the form cannot read, otherwise the loader's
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
        self._clear_outputs()
        d = self._design()
        if d is None:
            return False
        self._show_analysis(d)
        return True

    def stop(self) -> None:
        """Ask the running simulation to stop after its current step (what Stop does)."""
        if not self.stop_button.disabled:
            self._stop_requested = True

    def simulate(self) -> bool:
        """Simulate the closed loop (progress bar, then plots).  ``True`` on success."""
        d = self._design()
        if d is None:
            self._clear_outputs()
            return False
        if d is not self._shown:  # the entries changed since the analysis shown: all of it is stale
            self._clear_outputs()
            self._show_analysis(d)
        else:
            self._clear_results()
        self.live_trace = ([], [])
        self._stop_requested = False
        clock = {"last": time.perf_counter(), "interval": LIVE_INTERVAL}

        def on_step(step: int, t: float, x, value: float) -> None:
            self.live_trace[0].append(t)
            self.live_trace[1].append(value)
            if self._stop_requested:
                raise KeyboardInterrupt  # the simulation returns the partial run (interrupted)
            now = time.perf_counter()
            if now - clock["last"] >= clock["interval"]:
                self._draw_live()
                clock["last"] = time.perf_counter()
                clock["interval"] = max(LIVE_INTERVAL, 10 * (clock["last"] - now))

        self.stop_button.disabled = False
        try:
            with self.plot_output:
                result = d.simulate(progress=True, on_step=on_step)
        except KeyboardInterrupt:  # Kernel > Interrupt outside a step (e.g. while it starts)
            self._set_status(f"{STOPPED} before the first step; nothing to show.")
            return False
        except DesignerError as exc:
            self._report(exc)
            return False
        except Exception as exc:  # a solver failure is no reason for a traceback in the form
            self._set_status(f"the simulation failed unexpectedly ({type(exc).__name__}: {exc}); please report it.")
            return False
        finally:
            self.stop_button.disabled = True
            self._stop_requested = False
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
        if result.interrupted:
            steps = int(result.u.shape[0])
            self._set_status(f"{STOPPED} at t = {float(result.t[-1]):.2f} s after {steps} step"
                             f"{'s' if steps != 1 else ''} (kept and plotted); closed loop so far: "
                             f"{_accuracy_text(result)}", ok=True)
        else:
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
        if d is not self._shown:  # exporting another design than the one shown: start afresh
            self._clear_outputs()
            self._show_analysis(d)
        self.export_output.value = ""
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
    def _show_analysis(self, d) -> None:
        self.analysis_view.value = self.analysis_html(d)
        self._shown = d

    def _clear_results(self) -> None:
        """Clear the simulation's plots, the live plot and the export links."""
        self.result = None
        self.figures = []
        self.exported = {}
        self.live_trace = ([], [])
        self.plot_output.clear_output()
        self.live_output.clear_output()
        self.export_output.value = ""

    def _clear_outputs(self) -> None:
        """Clear every output below the buttons (analysis, plots, live plot, export links)."""
        self.analysis_view.value = ""
        self._shown = None
        self._clear_results()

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
    return (f'<a download="{html.escape(path.name)}" href="data:{mime};base64,{data}" target="_blank" '
            f'style="color:#0b57d0; text-decoration:underline; cursor:pointer">'
            f"{html.escape(path.name)}</a> <small>({html.escape(str(path))})</small>")
