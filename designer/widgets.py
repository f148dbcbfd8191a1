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
  files in a folder, with download links.  A folder holding files designer did not
  write is refused (:mod:`designer.products._files`) unless **overwrite** is ticked.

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

Where a closed loop runs, and how it stops
------------------------------------------
The kernel handles one message at a time, and a button's click is a message.  So:

* **Simulate clicked in the browser** runs the closed loop in a worker thread
  (:meth:`ModelDesigner.start_simulation`) and returns at once: the kernel stays free,
  **Stop** (or **Kernel > Interrupt** while no cell runs) ends the run after its current
  step, and the progress bar and the live plot are in the form.  Everything the form
  shows is updated from the kernel's own thread (the worker hands each step to the
  kernel's event loop), so while another cell runs the form's progress waits for it.
* **From code** (``form.simulate()``, or ``form.simulate_button.click()`` in a cell) the
  closed loop runs in the call, which returns its result; its progress bar is the cell's.
  A click on Stop cannot reach the kernel then (it waits behind the cell): use
  **Kernel > Interrupt** (the stop square of the toolbar).  The simulation turns that
  ``KeyboardInterrupt`` into a partial result, which the form keeps and plots as after Stop.

The outputs below the buttons always belong together: Analyze, and choosing a library
model, clear the analysis, the plots, the live plot and the export links before
showing anything new; Simulate analyzes again when the entries changed since the
analysis shown.  The plots are set as the outputs of the form's ``Output`` areas (PNG
images), never printed, so nothing lands in JupyterLab's log console.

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

import asyncio
import contextlib
import html
import signal
import threading
import time
from pathlib import Path
from typing import Any, Callable

import sympy as sp

from ._form import (
    FIELDS,
    Entries,
    _assignments,
    _bounds,
    _names,
    _number,
    _rows,
    _strings,
    accuracy_text,
    analysis_lines,
    download_link,
    figure_output as _figure_output,
    form_field,
    from_front_end as _from_front_end,
    slug,
    split_top_level,
)
from .errors import DesignerError, FieldError, OutputError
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

#: The names of the files Export writes (``fnmatch`` patterns, for the folder's check).
_EXPORTS = ("controller.py", "proof-*.tex")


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
    out_dir: the folder of the exports (``Path``).
    library: drop-down of library models; choosing one fills the form.
    fields: ``{key: widget}`` for the keys of ``FIELDS`` (the form's fields).
    errors: ``{key: HTML label}`` beside each field; empty when the entry is fine.
    status: an HTML line for messages that concern no single field.
    analyze_button, simulate_button, export_button: the buttons.
    stop_button: ends a running simulation after its current step (disabled unless one
        runs); see the module docstring for where a run can be stopped from.
    overwrite: check box beside Export: write into a folder that holds files designer did
        not write (files of the same names are replaced).
    analysis_view: ``HTMLMath`` with the analysis in LaTeX (MathJax renders it).
    progress: the progress bar of a run started in the browser (hidden otherwise).
    plot_output: ``Output`` area of the simulation: its summary and plots.
    live_output: ``Output`` area of the live plot of ``V(t)`` while a simulation runs;
        ``live_trace`` holds its data ``(times, values)``.
    export_output: ``HTML`` with download links of the exported files.
    design: the last :class:`designer.Design`, or ``None``.
    result: the last :class:`designer.control.simulation.SimulationResult`, or ``None``.
    ran: ``(design, design of its last run, notes)`` of the last simulation, or ``None``: a run
        that stalled under a proposed horizon runs again with a longer one, as in ``designer
        design``, and Export writes the controller of the run shown.
    figures: the figures of the last simulation.
    exported: ``{"controller": path, "proof": path}`` of the last export.
    """

    def __init__(self, start_from: str | None = None, *, out_dir: str | Path = "designer-export",
                 certify: bool = True) -> None:
        self.out_dir = Path(out_dir)
        self.certify = certify
        self.design = None
        self.result = None
        self.ran: tuple | None = None
        self.figures: list[Any] = []
        self.exported: dict[str, Path] = {}
        self._design_key: tuple | None = None
        self._shown = None  # the design whose analysis analysis_view shows
        self._stop_requested = threading.Event()  # set by Stop; read by the run's thread
        self._worker: threading.Thread | None = None  # the background run, until its result is shown
        self._sigint: tuple[Callable, Any] | None = None  # (our handler, the one it replaced)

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
                                    tooltip="end the running closed loop after this step, keeping what ran "
                                            "(a run started from a cell: Kernel > Interrupt)")
        self.overwrite = W.Checkbox(value=False, description="overwrite", indent=False,
                                    tooltip="Export into a folder holding files designer did not write "
                                            "(files of the same names are replaced)",
                                    layout=W.Layout(width="110px"))
        self.stop_button.on_click(lambda _: self.stop())
        self.analyze_button.on_click(lambda _: self._clicked(self.analyze))
        self.simulate_button.on_click(lambda _: self._clicked(self.start_simulation, self.simulate))
        self.export_button.on_click(lambda _: self._clicked(self.export))

        self.analysis_view = W.HTMLMath(value="")
        self.progress = W.IntProgress(value=0, min=0, max=1, description="",
                                      layout=W.Layout(width="420px", display="none"))
        self.progress_text = W.HTML(value="")
        self.work_output = W.Output()  # what a click's work prints while it runs (the certificate's bar)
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
            W.HBox([self.analyze_button, self.simulate_button, self.stop_button, self.export_button, self.overwrite]),
            self.status,
            W.HBox([self.progress, self.progress_text]),
            self.work_output,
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
            arguments["pose"] = base.pose and {"position": base.pose.position, "heading": base.pose.heading,
                                               "angles": base.pose.angles}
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

    def read(self) -> Entries:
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
        return Entries(model=model, settings=settings)

    # -- the buttons ---------------------------------------------------------------------------
    def analyze(self) -> bool:
        """Analyze the form's model; the results go to :attr:`analysis_view`.  ``True`` on success."""
        if self._busy():
            return False
        self._clear_outputs()
        d = self._design()
        if d is None:
            return False
        self._show_analysis(d)
        return True

    def stop(self) -> None:
        """Ask the running simulation to stop after its current step (what Stop does)."""
        if not self.stop_button.disabled:
            self._stop_requested.set()

    @property
    def running(self) -> bool:
        """Whether a closed loop started by :meth:`start_simulation` runs (or its result is
        not shown yet)."""
        return self._worker is not None

    def simulate(self) -> bool:
        """Simulate the closed loop in this call (its progress bar is the caller's), then show
        the plots.  ``True`` on success; a run ended by Stop or Kernel > Interrupt counts,
        and what ran is kept and plotted."""
        d = self._prepare_run()
        if d is None:
            return False

        def on_step(step: int, t: float, x, value: float) -> None:
            self._tick(t, value)
            if self._stop_requested.is_set():
                raise KeyboardInterrupt  # the simulation returns the partial run (interrupted)

        self._begin_run()
        try:
            outcome: Any = self._run_until_parked(d, progress=True, on_step=on_step, on_rerun=self._rerunning)
        except (KeyboardInterrupt, Exception) as exc:  # Interrupt before the first step, a failure
            outcome = exc
        return self._finish(outcome)

    def _run_until_parked(self, d, **options: Any):
        """The closed loop as ``designer design`` runs it (:func:`designer.run_until_parked`); the
        design of its last run is kept (:attr:`ran`) for Export."""
        from ._design import STALL_RETRIES, rerun_notes, run_until_parked

        last, result, reruns = run_until_parked(d, **options)
        self.ran = (d, last, tuple(rerun_notes(last, result, reruns, STALL_RETRIES)))
        return result

    def _rerunning(self, rerun, change: dict) -> None:
        """A run that did not park runs again (in the kernel's thread): say so, restart the trace."""
        self.live_trace = ([], [])
        if self.progress.layout.display != "none":
            self.progress.max, self.progress.value = max(1, round(change.get("duration", rerun.duration) / rerun.dt)), 0
        self._clock["start"] = time.perf_counter()
        self._set_status(f"the closed loop did not park ({rerun.describe()}); "
                         f"running it again {rerun.announce(change)}", ok=True)

    def start_simulation(self) -> bool:
        """Start the closed loop in a worker thread and return at once (what Simulate does when
        clicked in the browser): Stop, and Kernel > Interrupt while no cell runs, end it after
        its current step.  ``True`` when it started; :attr:`running` says when it is over.

        The worker only computes: it hands every step to the event loop of the calling
        thread (the kernel's), where the progress bar, the live plot and at the end the
        plots are updated.  Without a running event loop it runs here, as :meth:`simulate`.
        """
        try:
            loop = asyncio.get_running_loop()
        except RuntimeError:
            return self.simulate()
        d = self._prepare_run()
        if d is None:
            return False
        stop = self._stop_requested

        def later(function: Callable, *args: Any) -> None:
            with contextlib.suppress(RuntimeError):  # the loop is closed: the kernel shuts down
                loop.call_soon_threadsafe(function, *args)

        def on_step(step: int, t: float, x, value: float) -> None:
            later(self._tick, t, value)
            if stop.is_set():
                raise KeyboardInterrupt  # the simulation returns the partial run (interrupted)

        def work() -> None:
            try:
                d.controller  # built here, not in the kernel's thread; Stop meanwhile ends the run before it starts
                if stop.is_set():
                    raise KeyboardInterrupt
                outcome: Any = self._run_until_parked(
                    d, progress=False, on_step=on_step,
                    on_rerun=lambda rerun, change: later(self._rerunning, rerun, change))
            except (KeyboardInterrupt, Exception) as exc:
                outcome = exc
            later(self._finish, outcome)

        self._begin_run(steps=max(1, int(round(d.duration / d.settings.controller.dt))))
        self._worker = threading.Thread(target=work, name=f"designer closed loop of {d.model.name}", daemon=True)
        self._worker.start()
        loop.call_soon(self._catch_interrupt, loop)
        return True

    def export(self) -> bool:
        """Write ``controller.py`` and ``proof-<model>.tex`` to :attr:`out_dir`; show links.

        The model's folder must be new, empty or written by designer before; one holding other
        files is refused with their names, unless :attr:`overwrite` is ticked."""
        from .products._files import OutputFolder

        if self._busy():
            return False
        d = self._design()
        if d is None:
            return False
        if d is not self._shown:  # exporting another design than the one shown: start afresh
            self._clear_outputs()
            self._show_analysis(d)
        if self.ran is not None and self.ran[0] is d:  # the controller of the run shown, after reruns
            d = self.ran[1]
        self.export_output.value, self.exported = "", {}
        name = slug(d.model.name)
        try:
            folder = OutputFolder(self.out_dir / name, force=self.overwrite.value, writes=_EXPORTS,
                                  option="the export folder")
            files = {"controller": folder.write_text("controller.py", d.controller_source()),
                     "proof": folder.write_text(f"proof-{name}.tex", d.proof_tex())}
        except OutputError as exc:
            self._set_status(str(exc).replace("pass --force (in Python: force=True)", "tick 'overwrite' beside Export"))
            return False
        except DesignerError as exc:
            self._report(exc)
            return False
        except OSError as exc:
            self._set_status(f"cannot write to {self.out_dir / name}: {exc.strerror}.")
            return False
        except Exception as exc:  # never a traceback in the form
            self._set_status(f"the export failed unexpectedly ({type(exc).__name__}: {exc}); please report it.")
            return False
        self.exported = files
        links = [download_link(path) for path in files.values()]
        note = "".join(f"<br><i>{html.escape(n)}</i>" for n in d.notes)
        self.export_output.value = "Exported: " + " &nbsp; ".join(links) + note
        self._set_status(f"wrote {', '.join(str(p) for p in files.values())}", ok=True)
        return True

    def _clicked(self, action: Callable[[], bool], from_code: Callable[[], bool] | None = None) -> None:
        """A button's click.  From the browser the work's own output (the certificate's progress
        bar) goes to :attr:`work_output`, shown while it runs and cleared after: it belongs to
        no cell, and JupyterLab would put it into its log console.  From a cell's code
        (``button.click()``), ``from_code`` (default ``action``) runs and prints to the cell."""
        if not _from_front_end():
            (from_code or action)()
            return
        try:
            with self.work_output:
                action()
        finally:
            self.work_output.clear_output()

    # -- rendering --------------------------------------------------------------------------------
    @staticmethod
    def analysis_html(d) -> str:
        """The analysis of a :class:`~designer.Design` as HTML with LaTeX (for ``HTMLMath``)."""
        return "".join(f"<p>{line}</p>" for line in analysis_lines(d))

    # -- a run ----------------------------------------------------------------------------------------
    def _prepare_run(self):
        """The design to simulate, with the outputs made to belong to it; ``None`` if there is none."""
        if self._busy():
            return None
        d = self._design()
        if d is None:
            self._clear_outputs()
            return None
        if d is not self._shown:  # the entries changed since the analysis shown: all of it is stale
            self._clear_outputs()
            self._show_analysis(d)
        else:
            self._clear_results()
        return d

    def _begin_run(self, steps: int | None = None) -> None:
        """Enable Stop; for a run in the background (``steps`` of it) also show the progress bar
        and keep the other buttons from starting anything until it ends."""
        self._stop_requested.clear()
        self._clock = {"last": time.perf_counter(), "interval": LIVE_INTERVAL, "start": time.perf_counter()}
        self.stop_button.disabled = False
        if steps is not None:
            for control in (self.analyze_button, self.simulate_button, self.export_button, self.library):
                control.disabled = True
            self.progress.max, self.progress.value = steps, 0
            self.progress.layout.display = None
            self.progress_text.value = ""
            self._set_status(f"running {steps} steps; Stop keeps what ran", ok=True)

    def _tick(self, t: float, value: float) -> None:
        """One step done (in the kernel's thread): the live trace, the progress, the live plot."""
        self.live_trace[0].append(t)
        self.live_trace[1].append(value)
        clock = self._clock
        now = time.perf_counter()
        if self.progress.layout.display != "none":
            from tqdm import tqdm

            self.progress.value += 1
            self.progress_text.value = html.escape(tqdm.format_meter(
                self.progress.value, self.progress.max, now - clock["start"], unit="step",
                bar_format="{n_fmt}/{total_fmt} steps [{elapsed}<{remaining}, {rate_fmt}]"))
        if now - clock["last"] >= clock["interval"]:
            self._draw_live()
            clock["last"] = time.perf_counter()
            clock["interval"] = max(LIVE_INTERVAL, 10 * (clock["last"] - now))

    def _draw_live(self) -> None:
        """Redraw the value function so far (the live plot of a running simulation)."""
        from .products.plots import plot_live_values

        self.live_output.outputs = (_figure_output(plot_live_values(*self.live_trace)),)

    def _finish(self, outcome: Any) -> bool:
        """A run ended (in the kernel's thread): show its result, or why there is none."""
        self._end_run()
        if isinstance(outcome, KeyboardInterrupt) or (  # Stop or Kernel > Interrupt before the first step
                not isinstance(outcome, BaseException) and outcome.u.shape[0] == 0):
            self._set_status(f"{STOPPED} before the first step; nothing to show.")
            return False
        if isinstance(outcome, DesignerError):
            self._report(outcome)
            return False
        if isinstance(outcome, Exception):  # a solver failure is no reason for a traceback in the form
            self._set_status(f"the simulation failed unexpectedly ({type(outcome).__name__}: {outcome}); "
                             "please report it.")
            return False
        import matplotlib.pyplot as plt

        result = self.result = outcome
        try:
            self.figures = [result.plot_path()]
            self.figures.append(result.plot_value())
            self.live_output.outputs = ()
            self.plot_output.outputs = ({"output_type": "stream", "name": "stdout", "text": f"{result}\n"},
                                        *(_figure_output(fig) for fig in self.figures))
        finally:
            for fig in self.figures:
                plt.close(fig)  # shown once, in the Output area, never by the inline backend after a cell
        if result.interrupted:
            steps = int(result.u.shape[0])
            self._set_status(f"{STOPPED} at t = {float(result.t[-1]):.2f} s after {steps} step"
                             f"{'s' if steps != 1 else ''} (kept and plotted); closed loop so far: "
                             f"{accuracy_text(result)}", ok=True)
        else:
            self._set_status(f"closed loop: {accuracy_text(result)}", ok=True)
        if self.ran is not None and self.ran[2]:
            self.status.value += "".join(f"<br><i>{html.escape(note)}</i>" for note in self.ran[2])
        return True

    def _end_run(self) -> None:
        self._stop_requested.clear()
        self.stop_button.disabled = True
        for control in (self.analyze_button, self.simulate_button, self.export_button, self.library):
            control.disabled = False
        self.progress.layout.display = "none"
        self.progress_text.value = ""
        self._worker = None
        self._release_interrupt()

    def _busy(self) -> bool:
        if self._worker is None:
            return False
        self._set_status("a closed loop is running: press Stop first (it keeps what ran).")
        return True

    # -- Kernel > Interrupt for a run in the background ------------------------------------------------
    def _catch_interrupt(self, loop, tries: int = 50) -> None:
        """While a background run goes on, let SIGINT (Kernel > Interrupt between cells) press Stop.

        Between messages ipykernel ignores SIGINT; while it handles one (a cell, a click) it
        sets Python's default handler and puts back afterwards whatever it found.  So the
        handler is installed from the event loop, between messages, and a cell run meanwhile
        still gets its own ``KeyboardInterrupt``."""
        if self._worker is None or self._sigint is not None or threading.current_thread() is not threading.main_thread():
            return
        current = signal.getsignal(signal.SIGINT)
        if current is signal.default_int_handler:  # inside a message's handler: after it
            if tries:
                loop.call_later(0.05, self._catch_interrupt, loop, tries - 1)
            return

        def handler(signum, frame) -> None:
            self.stop()

        signal.signal(signal.SIGINT, handler)
        self._sigint = (handler, current)

    def _release_interrupt(self) -> None:
        if self._sigint is None:
            return
        handler, previous = self._sigint
        self._sigint = None
        if threading.current_thread() is threading.main_thread() and signal.getsignal(signal.SIGINT) is handler:
            signal.signal(signal.SIGINT, previous)

    # -- internals ----------------------------------------------------------------------------------
    def _on_library(self, change) -> None:
        if change["new"]:
            self._clear_outputs()
            self.fill(change["new"])

    def _show_analysis(self, d) -> None:
        self.analysis_view.value = self.analysis_html(d)
        self._shown = d

    def _clear_results(self) -> None:
        """Clear the simulation's plots, the live plot and the export links."""
        self.result = None
        self.ran = None
        self.figures = []
        self.exported = {}
        self.live_trace = ([], [])
        self.plot_output.outputs = ()
        self.live_output.outputs = ()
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
        field = form_field(exc, self.fields["kind"].value)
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
