"""The interactive model designer, driven without a browser (widget values and button clicks)."""

from __future__ import annotations

import importlib.util
import re

import pytest

pytest.importorskip("ipywidgets")

from designer.errors import DesignerError  # noqa: E402
from designer.widgets import FIELDS, FieldError, ModelDesigner, split_top_level  # noqa: E402

TRAILER_G = "\n".join(
    [
        "cos(theta0), 0",
        "sin(theta0), 0",
        "0, 1",
        "tan(phi)/l, 0",
        "sin(theta0 - theta1)/d1, 0",
    ]
)


def fill_trailer(form: ModelDesigner) -> None:
    """Type the car with one trailer into an empty form, field by field."""
    f = form.fields
    f["name"].value = "car with one trailer"
    f["states"].value = "x, y, phi, theta0, theta1"
    f["inputs"].value = "v1, v2"
    f["parameters"].value = "l = 1, d1 = 1"
    f["kind"].value = "driftless"
    f["G"].value = TRAILER_G
    f["bounds"].value = "phi = pi/3"


def errors(form: ModelDesigner) -> dict[str, str]:
    return {key: label.value for key, label in form.errors.items() if label.value}


def plain(html_text: str) -> str:
    return re.sub(r"<[^>]+>", "", html_text)


@pytest.fixture
def form(tmp_path):
    return ModelDesigner(out_dir=tmp_path / "export")


def test_form_has_a_widget_and_an_error_label_per_field(form):
    assert set(form.fields) == set(FIELDS) == set(form.errors)
    assert form.widget() is not None


def test_car_with_one_trailer_is_analyzed(form):
    fill_trailer(form)
    assert form.analyze() is True
    assert errors(form) == {}
    text = form.analysis_view.value
    assert "growth vector" in text and "(2, 3, 4, 5)" in text
    assert "weights $w = (1, 1, 2, 3, 4)$" in text
    assert "degree of nonholonomy $r = 4$" in text
    assert r"\theta_{1} - \frac{y}{d_{1}}" in text  # a privileged coordinate that needs the correction
    # degree of nonholonomy 4: 2 lcm(r) = 24 is too wide for floating point, 2 max(r) = 8 is proposed
    assert r"\ell =" in text and "d = 8" in text
    assert form.design is not None and form.design.analysis.growth_vector == (2, 3, 4, 5)
    origin = form.design.settings.origin("d")
    assert origin.origin == "proposed" and "2 lcm(r, s) = 24" in origin.why
    assert "designed" in form.status.value


@pytest.mark.parametrize(
    "broken, expected",
    [
        ("cos(theta0", "never closed"),
        ("__import__('os')", "unsupported function '__import__'"),
        ("cos(theta0))", "never opened"),
        ("cos(thetta0)", "unknown name 'thetta0'"),
        ("cos(theta0).real", "attribute access is not allowed"),
    ],
)
def test_broken_expression_is_reported_beside_G(form, broken, expected):
    fill_trailer(form)
    form.fields["G"].value = TRAILER_G.replace("cos(theta0)", broken, 1)
    form.analyze_button.click()
    assert form.analyze() is False  # called directly: an exception would fail the test (click() logs them)
    found = errors(form)
    assert list(found) == ["G"], found
    assert expected in plain(found["G"]).replace("&#x27;", "'")
    assert "G(q)" in plain(form.status.value).replace("&#x27;", "'")
    assert form.design is None and form.analysis_view.value == ""


@pytest.mark.parametrize(
    "field, value, expected",
    [
        ("states", "x, y, 2phi, theta0, theta1", "not a valid name"),
        ("parameters", "l = one, d1 = 1", "parameter 'l'"),
        ("parameters", "l 1", "not an assignment"),
        ("setpoint", "psi = 1", "unknown state 'psi'"),
        ("bounds", "phi = -1", "must be positive"),
        ("horizon", "2.5", "whole number"),
        ("dt", "-0.1", "must be positive"),
    ],
)
def test_other_mistakes_are_reported_beside_their_field(form, field, value, expected):
    fill_trailer(form)
    form.fields[field].value = value
    assert form.analyze() is False
    found = errors(form)
    assert list(found) == [field], found
    assert expected in plain(found[field]).replace("&#x27;", "'")


def test_wrong_shape_of_G_is_reported_beside_G(form):
    fill_trailer(form)
    form.fields["G"].value = TRAILER_G.replace("0, 1", "0, 1, 0")
    form.analyze_button.click()
    assert list(errors(form)) == ["G"]


def test_not_bracket_generating_is_reported_beside_G(form):
    fill_trailer(form)
    form.fields["G"].value = TRAILER_G.replace("sin(theta0 - theta1)/d1", "0")
    form.analyze_button.click()
    assert list(errors(form)) == ["G"]
    assert "rank" in plain(form.errors["G"].value).lower()


def test_selecting_a_library_model_fills_the_form(form):
    form.library.value = "car-trailer-1"
    f = form.fields
    assert f["states"].value == "x, y, phi, theta0, theta1"
    assert f["inputs"].value == "v1, v2"
    assert f["G"].value.splitlines()[3] == "tan(phi)/l, 0"
    assert "l = 1" in f["parameters"].value and "d1 = 1" in f["parameters"].value
    assert f["bounds"].value == "phi = pi/3"
    form.library.value = "diffdrive"
    assert f["actuation_D"].value == "1/m, 1/J" and f["actuation_inputs"].value == "u1, u2"
    assert f["horizon"].value == "60" and f["dt"].value == "0.1"  # the paper's Section 5
    assert "u1 = 0.2" in f["input_bounds"].value
    form.library.value = "boat"
    assert f["kind"].value == "drift"
    assert len(f["f"].value.splitlines()) == 6 and f["G"].value == ""
    assert form._rows["f"].layout.display is None and form._rows["G"].layout.display == "none"


def test_a_library_model_round_trips_through_the_form(form):
    from designer import load_model

    for name in ("car", "boat", "car-trailer-1"):
        form.library.value = name
        model, original = form.read_model(), load_model(name)
        assert model.states == original.states and model.inputs == original.inputs
        assert (model.G if model.G is not None else model.f) == (original.G if original.G is not None else original.f)
        assert model.setpoint == original.setpoint and model.state_bounds == original.state_bounds


def test_drift_model_is_analyzed(form):
    form.library.value = "boat"
    form.analyze_button.click()
    assert errors(form) == {}
    assert "r = (1, 2, 1, 1, 2, 1)" in form.analysis_view.value


def test_kinematics_without_actuation_get_unit_gains_and_say_so(form):
    fill_trailer(form)
    form.fields["duration"].value = "0.3"
    assert form.analyze() is True
    assert "unit gains" in plain(form.analysis_view.value)
    assert form.simulate() is True and form.result.u.shape[1] == 2
    form.export_button.click()
    assert set(form.exported) == {"controller", "proof"}
    assert "unit gains" in form.export_output.value


def test_simulate_shows_a_result(form):
    form.library.value = "diffdrive"
    form.fields["horizon"].value = "10"
    form.fields["duration"].value = "0.5"
    assert form.simulate() is True
    assert errors(form) == {}, form.status.value
    assert form.result is not None and form.result.u.shape == (5, 2)
    assert len(form.figures) == 2
    assert "closed loop" in form.status.value
    # the live plot's data: one point per step, the optimal values of the run
    times, values = form.live_trace
    assert times == pytest.approx([0.1, 0.2, 0.3, 0.4, 0.5])
    assert values == pytest.approx(list(form.result.V))


def test_export_writes_a_controller_module_that_imports(form, tmp_path):
    fill_trailer(form)
    form.fields["actuation_D"].value = "1, 1"
    form.fields["actuation_inputs"].value = "u1, u2"
    form.fields["horizon"].value = "8"
    form.fields["input_bounds"].value = "u1 = 1, u2 = 1"
    assert form.export() is True
    assert errors(form) == {}, form.status.value
    controller, proof = form.exported["controller"], form.exported["proof"]
    assert controller.is_file() and proof.is_file()
    assert proof.read_text(encoding="utf-8").startswith("\\documentclass") or "\\begin{document}" in proof.read_text()
    assert 'download="controller.py"' in form.export_output.value and "base64," in form.export_output.value
    spec = importlib.util.spec_from_file_location("exported_controller", controller)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert hasattr(module, "Controller")


def test_design_is_reused_while_the_entries_do_not_change(form):
    fill_trailer(form)
    form.analyze_button.click()
    first = form.design
    form.analyze_button.click()
    assert form.design is first
    form.fields["parameters"].value = "l = 2, d1 = 1"
    form.analyze_button.click()
    assert form.design is not first


def test_split_top_level_respects_parentheses():
    assert split_top_level("atan2(y, x), 0") == ["atan2(y, x)", "0"]
    with pytest.raises(FieldError, match="never closed") as info:
        split_top_level("cos(theta, 0", field="G")
    assert info.value.field == "G"
    with pytest.raises(FieldError, match="never opened"):
        split_top_level("theta), 0", field="G")


# The loader's errors name their field (exc.field); these are the mistakes whose messages
# the form once matched by their wording, now marked by that field alone.
@pytest.mark.parametrize(
    "library, entries, field, message",
    [
        (None, {"G": TRAILER_G.replace("cos(theta0)", "q", 1)}, "G", "G[1][1]: unknown name 'q'"),
        (None, {"G": "\n".join(TRAILER_G.splitlines()[:4])}, "G", "G must have one row per state"),
        ("boat", {"f": "x4\nx5 +"}, "f", "f[2]: syntax error"),
        (None, {"parameters": "l = x, d1 = 1"}, "parameters", "parameter 'l': non-numeric value"),
        (None, {"setpoint": "phi = q"}, "setpoint", "setpoint 'phi': non-numeric value"),
        (None, {"setpoint": "phi = 2"}, "bounds", "the setpoint phi = 2 lies outside its bounds"),
        (None, {"actuation_D": "1, 1", "actuation_inputs": "u 1, u2"}, "actuation_inputs",
         "actuation inputs: 'u 1' is not a valid name"),
        (None, {"actuation_D": "1", "actuation_inputs": "u1, u2"}, "actuation_D", "[actuation] needs one entry of D"),
    ],
)
def test_loader_errors_are_marked_by_their_field(form, library, entries, field, message):
    if library:
        form.library.value = library
    else:
        fill_trailer(form)
    if library == "boat":  # f has one entry per state: keep the other four
        entries = {"f": "\n".join(entries["f"].splitlines() + form.fields["f"].value.splitlines()[2:])}
    for key, value in entries.items():
        form.fields[key].value = value
    assert form.analyze() is False
    found = errors(form)
    assert list(found) == [field], found
    assert message in plain(found[field]).replace("&#x27;", "'")


def test_an_error_of_no_field_goes_to_the_status_line(form):
    form._report(DesignerError("something else entirely"))
    assert errors(form) == {}
    assert "something else entirely" in form.status.value
    form._report(DesignerError("the mass matrix is singular", field="mechanics_M"))  # no such field in the form
    assert errors(form) == {}
    assert "singular" in form.status.value


# -- Stop, and outputs that belong together --------------------------------------------------
def _quick_diffdrive(form: ModelDesigner, duration: str = "0.5") -> None:
    form.library.value = "diffdrive"
    form.fields["horizon"].value = "10"
    form.fields["duration"].value = duration


def test_stop_ends_a_running_simulation_and_keeps_what_ran(form, monkeypatch):
    from designer._design import Design

    _quick_diffdrive(form, duration="1.0")  # 10 steps; Stop is pressed after the third
    assert form.stop_button.disabled  # nothing runs
    seen = {}
    original = Design.simulate

    def simulate(self, *args, on_step=None, **kwargs):
        def pressing_stop(step, t, x, value):
            if step == 3:
                seen["enabled while running"] = not form.stop_button.disabled
                form.stop_button.click()  # what the browser's click does
            on_step(step, t, x, value)

        return original(self, *args, on_step=pressing_stop, **kwargs)

    monkeypatch.setattr(Design, "simulate", simulate)
    assert form.simulate() is True
    assert seen == {"enabled while running": True}
    result = form.result
    assert result.interrupted and result.u.shape == (3, 2)
    assert len(form.figures) == 2  # what ran is plotted
    assert "stopped" in plain(form.status.value) and "3 steps" in plain(form.status.value)
    assert form.stop_button.disabled and not form._stop_requested.is_set()
    form.stop_button.click()  # nothing runs: no effect on the next run
    assert not form._stop_requested.is_set()


def test_a_stall_runs_again_with_a_longer_horizon_and_export_writes_that_controller(form, monkeypatch):
    """As ``designer design``: a run that stalled under the proposed horizon runs again with twice
    it, the status says so, and Export writes the controller of the run shown."""
    import numpy as np

    from designer._design import Design
    from designer.control.simulation import SimulationResult

    form.library.value = "unicycle"
    form.fields["duration"].value = "1"  # stated: only the horizon, proposed, may change
    K = 5
    stall = SimulationResult(
        t=np.arange(K + 1.0), x=np.ones((K + 1, 5)), u=np.zeros((K, 2)), V=np.r_[10.0, np.ones(K - 1)],
        iterations=np.ones(K, int), solve_time=np.ones(K), success=np.ones(K, bool), status=("ok",) * K,
        fine_t=np.arange(K + 1.0), fine_x=np.ones((K + 1, 5)), first_accuracy_time=None, accuracy=(),
        state_names=("x", "y", "theta", "v1", "v2"), input_names=("u1", "u2"), setpoint=np.zeros(5),
        wall_time=1.0, settling_time=None,
    )
    original, horizons = Design.simulate, []

    def simulate(self, *args, **kwargs):
        horizons.append(self.settings.controller.horizon)
        return stall if len(horizons) == 1 else original(self, *args, **kwargs)

    monkeypatch.setattr(Design, "simulate", simulate)
    assert form.simulate() is True
    assert horizons == [30, 60] and form.ran[1].settings.controller.horizon == 60
    assert form.result.u.shape == (5, 2)  # the second run's, 1 s at dt = 0.2 s
    assert "the closed loop was run again (N = 30 (T = 6 s) stalled" in plain(form.status.value)
    assert form.export() is True
    assert "N = 60" in form.exported["controller"].read_text()


def test_analyze_and_a_new_model_clear_every_output_below(form):
    _quick_diffdrive(form)
    assert form.simulate() is True and form.export() is True
    assert form.figures and form.result is not None and "Exported" in form.export_output.value
    assert form.analyze() is True
    assert form.figures == [] and form.result is None and form.exported == {}
    assert form.export_output.value == "" and form.live_trace == ([], [])
    assert form.plot_output.outputs == () and form.live_output.outputs == ()
    assert "N = 10" in form.analysis_view.value
    assert form.export() is True and form.export_output.value
    form.library.value = "car"
    assert form.analysis_view.value == "" and form.export_output.value == "" and form.exported == {}
    assert form.figures == [] and form.result is None
    assert form.analyze() is True and "car" in plain(form.analysis_view.value)


def test_simulate_reanalyzes_when_the_entries_changed(form):
    _quick_diffdrive(form)
    assert form.analyze() is True
    shown = form.analysis_view.value
    assert "N = 10" in shown
    form.fields["horizon"].value = "12"
    assert form.simulate() is True
    assert "N = 12" in form.analysis_view.value and form.analysis_view.value != shown
    assert form.design.settings.controller.horizon == 12 and form._shown is form.design  # what ran is what is shown
    # unchanged entries: the analysis stays, only the plots are redrawn
    before = form.analysis_view.value
    assert form.simulate() is True and form.analysis_view.value == before


def test_the_live_plot_is_redrawn_by_wall_time_not_by_steps(form, monkeypatch):
    import designer.widgets as widgets

    draws = []
    monkeypatch.setattr(form, "_draw_live", lambda: draws.append(len(form.live_trace[0])))
    _quick_diffdrive(form)
    monkeypatch.setattr(widgets, "LIVE_INTERVAL", 1e6)
    assert form.simulate() is True
    assert draws == []  # a run shorter than the interval is never redrawn
    monkeypatch.setattr(widgets, "LIVE_INTERVAL", 0.0)
    assert form.simulate() is True
    assert draws == [1, 2, 3, 4, 5]  # every step once the interval has passed


def test_export_links_look_like_links(form):
    _quick_diffdrive(form)
    assert form.export() is True
    links = re.findall(r"<a [^>]*>", form.export_output.value)
    assert len(links) == 2
    for link in links:
        assert "text-decoration:underline" in link and "color:" in link


def test_a_zero_residual_is_stated_once(form):
    f = form.fields
    f["name"].value = "chained form"
    f["states"].value = "x1, x2, x3"
    f["inputs"].value = "v1, v2"
    f["G"].value = "1, 0\n0, 1\n0, x1"
    assert form.analyze() is True
    text = plain(form.analysis_view.value)
    assert text.count("the residual is zero: the approximation is exact") == 1
    assert "infty" not in text and "certified constants" not in text
    assert form.design.analysis.residual.eta is None


# -- a run in the background (Simulate clicked in the browser) --------------------------------
def _in_event_loop(form: ModelDesigner, start, until=None, timeout: float = 120.0):
    """Run ``start()`` inside an asyncio event loop, as the kernel calls a click's handler, and
    keep the loop going (it shows the worker's steps) until the run's result is shown; each
    step's ``until(form)`` may act meanwhile (press Stop, send SIGINT)."""
    import asyncio
    import time

    async def main():
        started = start()
        deadline = time.monotonic() + timeout
        while form.running and time.monotonic() < deadline:
            if until is not None:
                until(form)
            await asyncio.sleep(0.01)
        return started

    return asyncio.run(main())


def _images(output) -> int:
    return sum("image/png" in out.get("data", {}) for out in output.outputs)


def test_a_run_in_the_background_shows_its_progress_and_result(form):
    import threading

    _quick_diffdrive(form, duration="1.0")
    seen = {"progress": [], "threads": set()}

    def watch(form):
        if form.running:
            seen["progress"].append(form.progress.value)
            seen["threads"].update(t.name for t in threading.enumerate())
            seen["buttons disabled"] = form.analyze_button.disabled and form.simulate_button.disabled
            assert form.analyze() is False and "press Stop first" in plain(form.status.value)

    assert _in_event_loop(form, form.start_simulation, watch) is True
    assert not form.running and form.result is not None and not form.result.interrupted
    assert form.result.u.shape == (10, 2) and form.progress.max == 10
    assert any(name.startswith("designer closed loop") for name in seen["threads"])
    assert seen["buttons disabled"] and max(seen["progress"]) <= 10
    assert not form.analyze_button.disabled and form.stop_button.disabled
    assert form.progress.layout.display == "none"
    assert _images(form.plot_output) == 2 and form.live_output.outputs == ()
    assert str(form.result) in form.plot_output.outputs[0]["text"]
    assert form.live_trace[1] == pytest.approx(list(form.result.V))  # every step reached the form
    assert "closed loop" in plain(form.status.value)


def test_stop_ends_a_run_in_the_background_and_keeps_what_ran(form):
    _quick_diffdrive(form, duration="10")  # 100 steps; Stop is pressed after the third reached the form

    def press_stop(form):
        if len(form.live_trace[0]) >= 3 and not form.stop_button.disabled:
            form.stop_button.click()

    assert _in_event_loop(form, form.start_simulation, press_stop) is True
    result = form.result
    assert result.interrupted and 3 <= result.u.shape[0] < 100
    assert len(form.live_trace[0]) == result.u.shape[0]  # every step that ran is in the trace
    assert _images(form.plot_output) == 2 and len(form.figures) == 2
    text = plain(form.status.value)
    assert text.startswith("stopped at t = ") and f"after {result.u.shape[0]} steps" in text
    assert form.stop_button.disabled and not form._stop_requested.is_set() and not form.analyze_button.disabled


def test_stop_before_the_first_step_shows_nothing(form):
    _quick_diffdrive(form, duration="10")

    def press_stop(form):  # at once: while the worker still builds the controller
        if not form.stop_button.disabled:
            form.stop_button.click()

    assert _in_event_loop(form, form.start_simulation, press_stop) is True
    assert form.result is None and form.figures == [] and form.plot_output.outputs == ()
    assert plain(form.status.value) == "stopped before the first step; nothing to show."
    assert not form.running and form.stop_button.disabled and not form.simulate_button.disabled


def test_kernel_interrupt_between_cells_stops_a_run_in_the_background(form):
    import os
    import signal

    _quick_diffdrive(form, duration="10")
    # between messages ipykernel ignores SIGINT; the form catches it while it runs in the background
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    sent = []

    def interrupt(form):
        if len(form.live_trace[0]) >= 3 and not sent:
            assert signal.getsignal(signal.SIGINT) not in (signal.SIG_IGN, signal.default_int_handler)
            sent.append(os.kill(os.getpid(), signal.SIGINT))

    try:
        assert _in_event_loop(form, form.start_simulation, interrupt) is True
        assert sent and form.result.interrupted and form.result.u.shape[0] < 100
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN  # given back after the run
    finally:
        signal.signal(signal.SIGINT, previous)


def test_a_click_in_the_browser_runs_in_the_background_and_one_in_a_cell_here(form, monkeypatch):
    import designer.widgets as widgets

    class Kernel:
        msg_type = "comm_msg"

        def get_parent(self):
            return {"header": {"msg_type": self.msg_type}}

    class Shell:
        kernel = Kernel()

    monkeypatch.setattr("IPython.get_ipython", lambda: Shell())
    assert widgets._from_front_end() is True
    Shell.kernel.msg_type = "execute_request"
    assert widgets._from_front_end() is False
    monkeypatch.setattr("IPython.get_ipython", lambda: None)
    assert widgets._from_front_end() is False

    _quick_diffdrive(form, duration="0.3")
    started = {}
    monkeypatch.setattr(form, "start_simulation", lambda: started.setdefault("background", True))
    monkeypatch.setattr(widgets, "_from_front_end", lambda: True)
    form.simulate_button.click()
    assert started == {"background": True} and form.result is None
    monkeypatch.setattr(widgets, "_from_front_end", lambda: False)
    form.simulate_button.click()  # from a cell: the result is there when the call returns
    assert form.result is not None and form.result.u.shape == (3, 2) and started == {"background": True}


def test_start_simulation_without_an_event_loop_runs_in_the_call(form):
    _quick_diffdrive(form, duration="0.3")
    assert form.start_simulation() is True
    assert not form.running and form.result.u.shape == (3, 2) and _images(form.plot_output) == 2


# -- Export refuses a folder holding other files ---------------------------------------------------
def test_export_refuses_a_folder_with_files_designer_did_not_write(form, tmp_path):
    _quick_diffdrive(form)
    form.fields["name"].value = "mine"
    other = tmp_path / "export" / "mine"
    other.mkdir(parents=True)
    (other / "data.csv").write_text("1,2\n", encoding="utf-8")
    assert form.export() is False
    message = plain(form.status.value).replace("&#x27;", "'")
    assert "holds files designer did not write: data.csv" in message, message
    assert "tick 'overwrite' beside Export" in message and "--force" not in message
    assert form.exported == {} and form.export_output.value == ""
    assert sorted(p.name for p in other.iterdir()) == ["data.csv"]  # nothing written

    form.overwrite.value = True  # the explicit choice: written beside the user's file, which stays
    assert form.export() is True
    assert (other / "data.csv").read_text(encoding="utf-8") == "1,2\n"
    assert {p.name for p in form.exported.values()} == {"controller.py", "proof-mine.tex"}


def test_export_writes_again_into_its_own_folder_but_not_over_a_users_proof(form):
    _quick_diffdrive(form)
    assert form.export() is True
    folder = form.exported["controller"].parent
    (folder / "notes.txt").write_text("mine", encoding="utf-8")  # not a name Export writes: no matter
    assert form.export() is True  # designer's own folder (its manifest): its files are replaced
    (folder / "proof-old.tex").write_text("mine", encoding="utf-8")  # a name Export could write
    assert form.export() is False
    assert "proof-old.tex" in plain(form.status.value) and form.exported == {}
    assert (folder / "notes.txt").read_text() == "mine" and (folder / "proof-old.tex").read_text() == "mine"


def test_the_state_vector_has_a_dot_over_each_state(form):
    fill_trailer(form)
    assert form.analyze() is True
    text = form.analysis_view.value
    assert r"\dot{\theta}_{0} \\ \dot{\theta}_{1}" in text and r"\dot{x} \\ \dot{y} \\ \dot{\phi}" in text
    assert r"\dot{\left[" not in text
    form.library.value = "boat"
    assert form.analyze() is True
    assert r"\dot{x}_{1} &=" in form.analysis_view.value
