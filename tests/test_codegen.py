"""The generated standalone controller module: readable code that behaves like the library's
controller, and stays consistent when its constants are edited."""

from __future__ import annotations

import ast
import dataclasses
import importlib.util
import inspect
import json
import os
import re
import shutil
import subprocess
import sys

import casadi as ca
import numpy as np
import pytest
import sympy as sp
from hypothesis import given, settings as hsettings, strategies as st

from designer import design, load_model
from designer.control import _casadi
from designer.control.controller import ControllerSettings, build_controller
from designer.control.settings import ControllerSettings as Settings
from designer.errors import ModelError, SettingsError
from designer.model import model_from_strings
from designer.products import codegen
from designer.products._templating import load_template
from designer.products.codegen import SETTINGS_IN_MODULE, python_casadi, render_controller_module, write_controller_module
from designer.symbolic.stage_cost import stage_cost

#: A model name that would run as code if it were pasted into the module.
HOSTILE = 'car """; __import__("os").system("touch {marker}"); """\n# x[0] = 1\r\\'

CHILD = """
import json, sys
import numpy as np
sys.path.insert(0, {folder!r})
import diffdrive as generated
assert "designer" not in sys.modules, "the generated module imported designer"
ctrl = generated.Controller()
x = generated.start_pose()
out = []
for _ in range(3):
    u = ctrl.step(x)
    out.append([x.tolist(), u.tolist(), ctrl.last_value])
    x = np.array(ctrl.F(x, u)[0]).ravel()
print(json.dumps(out))
"""


def _import(path, name):
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _unicycle(name, states=("x", "y", "theta")):
    th = states[2]
    return model_from_strings(name, list(states), ["v1", "v2"], G=[[f"cos({th})", 0], [f"sin({th})", 0], [0, 1]],
                              actuation={"D": [2, "1/2"], "inputs": ["u1", "u2"]})


@pytest.fixture(scope="module")
def designs(tmp_path_factory):
    """Short designs (N = 20) and their generated modules: ``{key: (design or controller, path)}``."""
    folder = tmp_path_factory.mktemp("gen")
    marker = folder / "pwned"
    hostile_model = _unicycle(HOSTILE.replace("{marker}", str(marker)), states=("_", "__class__", "θ"))
    made = {
        "diffdrive": design(load_model("diffdrive"), {"certify": False, "horizon": 20}),
        # the car: phi bounded by pi/3, 12th powers; jit off (the module's JIT is tested below)
        "car": design(load_model("car"), {"certify": False, "horizon": 20, "jit": False}),
        "boat": design(load_model("boat"), {"certify": False, "horizon": 20, "jit": False}),
        "hostile": design(hostile_model, {"certify": False, "horizon": 10, "input_bounds": {"u1": 1, "u2": 1}}),
    }
    out = {}
    for key, d in made.items():
        path = write_controller_module(d.controller, folder / f"{key}.py", demo_duration=0.3, start=dict(d.start))
        out[key] = (d, path)
    assert not marker.exists()
    return out


@pytest.fixture(scope="module")
def modules(designs):
    return {key: _import(path, f"generated_{key}") for key, (_, path) in designs.items()}


def _closed_loop(module, controller, x, steps):
    """Both controllers from the same states (the library's plan applied): their inputs and values."""
    controller.reset()
    ctrl = module.Controller()
    out = []
    for _ in range(steps):
        u = ctrl.step(x)
        sol = controller.solve(x)
        assert sol.success, sol.status
        out.append((u, sol.u, ctrl.last_value, sol.value))
        x = np.array(controller.F(x, sol.u)[0]).ravel()
    return out


@pytest.mark.parametrize("key", ["diffdrive", "car", "boat", "hostile"])
def test_generated_inputs_agree_with_the_library(designs, modules, key):
    d, _ = designs[key]
    x0 = np.array([dict(d.start).get(s.name, 0.0) for s in d.control_model.states])
    if key == "hostile":
        x0 = np.array([-0.5, 0.25, 0.1, 0.0, 0.0])
    for u_gen, u_lib, v_gen, v_lib in _closed_loop(modules[key], d.controller, x0, 3):
        np.testing.assert_allclose(u_gen, u_lib, rtol=0, atol=1e-6)
        assert v_gen == pytest.approx(v_lib, rel=1e-6)
        assert np.max(np.abs(u_lib)) > 1e-3  # a real input, not the setpoint's zero


def test_an_active_state_bound_is_the_same_constraint(designs, modules):
    d, _ = designs["car"]
    # steered near the bound phi <= pi/3 (without it the plan would steer 0.7 rad past): the plan rides on it
    x0 = np.array([0.5, 0.75, 0.0, np.pi / 3 - 0.01, 0.0, 0.0])
    ctrl = modules["car"].Controller()
    u = ctrl.step(x0)
    d.controller.reset()
    sol = d.controller.solve(x0)
    X, _ = ctrl.last_plan
    # active, to the interior point's distance at the car's tolerance 1e-10
    assert np.max(X[1:, 3]) == pytest.approx(modules["car"].X_UB[3], abs=1e-5)
    assert np.max(sol.x_pred[1:, 3]) == pytest.approx(d.controller.x_ub[3], abs=1e-5)
    np.testing.assert_allclose(u, sol.u, rtol=0, atol=1e-6)


def test_the_module_is_code_not_serialised_functions(designs):
    text = designs["car"][1].read_text()
    # the class, checks, three solvers, the guesses of restarts, the shifted plan, its braking tail, standing
    # still, terminal rest, the dilation's sizes, the tiny-step rule and a failed first solve's iterate
    # (about 50 KB of plain code since the continued solves of 2026-12-25; 119 KB serialised)
    assert "deserialize" not in text and len(text) < 55_000
    for line in ("DT = 0.25", "N = 20", "COST_WEIGHTS = [1e12, 1e6, 1e6, 1, 1, 1, 0.01, 0.01]",
                 "COST_EXPONENTS = [12, 4, 6, 12, 12, 12, 12, 12]", "x[4] * ca.tan(x[3]) / P['l'],",
                 "P['c_v'] * u[0],", "TOLERANCE = 1e-10", 'VARIABLE_SCALING = "dilation"', "U_UB = np.array([5, 2.5], dtype=float)"):
        assert line in text, line
    assert "# d/dt theta = v1*tan(phi)/l" in text
    # a privileged coordinate and an odd exponent (of |y|): car-trailer-1's module was 119 KB of serialised CasADi
    trailer = render_controller_module(design(load_model("car-trailer-1"), {"certify": False, "horizon": 2}).controller)
    for line in ("x[4] - x[1] / P['d1'],", "ca.fabs(x[1]),", "COST_EXPONENTS = [8, 8 / 3, 8, 4, 2, 8, 8, 8, 8]"):
        assert line in trailer, line
    assert len(trailer) < 55_000  # 119 KB as serialised CasADi
    compile(text, "car.py", "exec")


def test_a_hostile_name_never_becomes_code(designs, modules):
    d, path = designs["hostile"]
    text = path.read_text(encoding="utf-8")
    tree = ast.parse(text)
    names = {node.id for node in ast.walk(tree) if isinstance(node, ast.Name)}
    attributes = {node.attr for node in ast.walk(tree) if isinstance(node, ast.Attribute)}
    assert "θ" not in names and "__class__" not in attributes and "__import__" not in names | attributes
    assert modules["hostile"].NAME == d.control_model.name
    assert modules["hostile"].STATE_NAMES == ["_", "__class__", "θ", "v1", "v2"]
    # the names are documented where a reader looks for them
    assert "x[2] θ" in modules["hostile"].Controller.step.__doc__


def test_the_generated_module_runs_alone_and_gives_the_library_inputs(designs):
    d, path = designs["diffdrive"]
    run = subprocess.run([sys.executable, "-I", "-c", CHILD.format(folder=str(path.parent))],
                         capture_output=True, text=True, timeout=300, check=True)
    d.controller.reset()
    for x, u, value in json.loads(run.stdout.strip().splitlines()[-1]):
        sol = d.controller.solve(x)
        np.testing.assert_allclose(u, sol.u, rtol=0, atol=1e-6)
        assert value == pytest.approx(sol.value, rel=1e-6)


def test_running_the_module_prints_the_final_state(designs):
    run = subprocess.run([sys.executable, "-I", str(designs["diffdrive"][1])], capture_output=True, text=True,
                         timeout=300, check=True)
    assert "final state after 0.30 s" in run.stdout
    assert "theta = " in run.stdout and "value = " in run.stdout
    for bad in ("-1", "0", "0.01", "nan", "soon"):  # nothing to simulate: argparse's message, exit 2
        run = subprocess.run([sys.executable, "-I", str(designs["diffdrive"][1]), "--duration", bad],
                             capture_output=True, text=True, timeout=300)
        assert run.returncode == 2 and "Traceback" not in run.stderr and "--duration" in run.stderr, run.stderr


# ------------------------------------------------------------------ edited constants
def _edited(path, tmp_path, replacements):
    text = path.read_text()
    for old, new in replacements:
        assert text.count(old) == 1, old
        text = text.replace(old, new)
    target = tmp_path / "edited.py"
    target.write_text(text)
    return _import(target, "generated_edited")


def test_an_edited_module_is_the_controller_of_the_edited_settings(designs, modules, tmp_path):
    d, path = designs["diffdrive"]
    assert "COST_WEIGHTS = [1, 1, 1, 1, 1, 1, 1]" in path.read_text()  # x, y, theta, v1, v2, u1, u2
    edited = _edited(path, tmp_path, [("DT = 0.1 ", "DT = 0.2 "), ("N = 20 ", "N = 15 "),
                                      ("COST_WEIGHTS = [1, 1, 1, 1, 1, 1, 1]", "COST_WEIGHTS = [1, 4, 1, 1, 1, 1, 1]")])
    changed = design(load_model("diffdrive"), {"certify": False, "dt": 0.2, "horizon": 15,
                                               "cost_weights": [1, 4, 1, 1, 1, 1, 1]})
    assert changed.settings.controller == d.settings.controller.replace(dt=0.2, horizon=15)
    x0 = np.array([-1.5, 0.75, 0.0, 0.0, 0.0])
    for u_gen, u_lib, v_gen, v_lib in _closed_loop(edited, changed.controller, x0, 3):
        np.testing.assert_allclose(u_gen, u_lib, rtol=0, atol=1e-6)
        assert v_gen == pytest.approx(v_lib, rel=1e-6)
    # the interval map follows DT: one interval of 0.2 s, not of the generated 0.1 s
    u = np.array([0.1, -0.2])
    np.testing.assert_allclose(np.array(edited.Controller().F(x0, u)[0]).ravel(),
                               np.array(changed.controller.F(x0, u)[0]).ravel(), rtol=0, atol=1e-14)
    # and the edit matters: the unedited module gives another input
    unedited = modules["diffdrive"].Controller().step(x0)
    assert np.max(np.abs(unedited - edited.Controller().step(x0))) > 1e-3


def test_edited_bounds_and_tolerance_reach_the_problem(designs, tmp_path):
    d, path = designs["car"]
    edited = _edited(path, tmp_path, [("U_UB = np.array([5, 2.5], dtype=float)", "U_UB = np.array([1, 2.5], dtype=float)"),
                                      ("U_LB = np.array([-5, -2.5], dtype=float)", "U_LB = np.array([-1, -2.5], dtype=float)"),
                                      ("TOLERANCE = 1e-10 ", "TOLERANCE = 1e-9 ")])
    changed = design(load_model("car"), {"certify": False, "horizon": 20, "jit": False, "tolerance": 1e-9,
                                         "input_bounds": {"u1": 1, "u2": 2.5}})
    assert edited.COLD_OPTIONS == changed.controller.solver_options(False)
    x0 = np.array([-1.5, 0.75, 0.0, 0.0, 0.0, 0.0])
    for u_gen, u_lib, _, _ in _closed_loop(edited, changed.controller, x0, 2):
        np.testing.assert_allclose(u_gen, u_lib, rtol=0, atol=1e-6)
        assert abs(u_gen[0]) <= 1 + 1e-8


# ------------------------------------------------------------------ what the settings become
def test_every_controller_setting_has_its_constant(designs):
    text = designs["diffdrive"][1].read_text()
    assert set(SETTINGS_IN_MODULE) == {f.name for f in dataclasses.fields(Settings)}
    for where in SETTINGS_IN_MODULE.values():
        for constant in re.findall(r"[A-Z_]{2,}", where):
            assert re.search(rf"^{constant} = ", text, re.M), constant


@pytest.mark.parametrize("changes", [
    {},
    {"solver": "fatrop", "warm_mu_init": 1e-9, "tolerance": 1e-10},
    {"solver": "sqpmethod", "max_iterations": 40, "solver_options": {"max_iter_ls": 5}},
    {"max_iterations": 100, "cold_max_iterations": 300},
    {"solver": "fatrop", "max_iterations": 20, "cold_max_iterations": 70},
    {"warm_start": "primal-dual", "warm_mu_init": 1e-6, "mu_strategy": "adaptive", "solver_options": {"print_level": 1},
     "time_limit": 0.05},
    {"integrator": "collocation", "steps": 2, "cost_rule": "sampled-end", "objective_scale": 1e-3},
])
def test_solver_options_and_the_interval_map_are_the_library_s(diffdrive_model, tmp_path, changes):
    model = diffdrive_model.second_order()
    cost = stage_cost([1, 2, 1, 1, 1], [1, 1], model.states, model.inputs)
    ctrl = build_controller(model, cost, ControllerSettings(dt=0.1, horizon=6, input_bounds={"u1": 0.2}, **changes))
    path = tmp_path / "variant.py"
    path.write_text(render_controller_module(ctrl))
    module = _import(path, "generated_variant")
    assert module.COLD_OPTIONS == ctrl.solver_options(False)
    assert module.WARM_OPTIONS == ctrl.solver_options(True)
    if "cold_max_iterations" in changes:  # the first solve and the restarts may run longer
        inner = ctrl.settings.solver
        assert ctrl.solver_options(False)[inner]["max_iter"] == changes["cold_max_iterations"]
        assert ctrl.solver_options(True)[inner]["max_iter"] == changes["max_iterations"]
    x, u = np.array([0.3, -0.2, 0.4, 0.1, -0.1]), np.array([0.15, -0.3])
    for got, want in zip(module.interval_map()(x, u), ctrl.F(x, u)):
        np.testing.assert_allclose(np.array(got), np.array(want), rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("changes", [{"expand": False}, {"integrator": "collocation", "steps": 2}])
def test_an_mx_nlp_of_the_mapped_interval_map_is_the_library_s(diffdrive_model, tmp_path, changes):
    model = diffdrive_model.second_order()
    cost = stage_cost([1, 2, 1, 1, 1], [1, 1], model.states, model.inputs)
    ctrl = build_controller(model, cost, ControllerSettings(dt=0.1, horizon=8, input_bounds={"u1": 0.2, "u2": 0.5},
                                                            **changes))
    path = tmp_path / "mx.py"
    path.write_text(render_controller_module(ctrl))
    module = _import(path, "generated_mx")
    assert module.EXPANDED is False
    for u_gen, u_lib, v_gen, v_lib in _closed_loop(module, ctrl, np.array([-0.5, 0.25, 0.1, 0.0, 0.0]), 2):
        np.testing.assert_allclose(u_gen, u_lib, rtol=0, atol=1e-6)
        assert v_gen == pytest.approx(v_lib, rel=1e-6)


def test_a_new_setting_without_a_place_in_the_module_is_refused_once_set():
    extended = dataclasses.make_dataclass("Extended", [("brand_new", int, 1)], bases=(Settings,), frozen=True)
    assert codegen._module_settings(extended())["DT"] == "0.1"  # at its default: the library's controller
    with pytest.raises(SettingsError, match="brand_new.*SETTINGS_IN_MODULE"):
        codegen._module_settings(extended(brand_new=2))


# ------------------------------------------------------------------ the second-order extension
def test_kinematic_commands_integrate_the_extension(designs, modules):
    d, _ = designs["car"]
    car = modules["car"]
    xs, us = ca.SX.sym("x", 6), ca.SX.sym("u", 2)
    x = np.array([-1.5, 0.75, 0.1, 0.2, 0.3, -0.4])
    u = car.Controller().step(x)
    for t in (car.DT, car.DT / 3):
        # the library's extension (5), integrated by CVODES
        plant = ca.integrator("plant", "cvodes", {"x": xs, "p": us, "ode": d.controller.f(xs, us)}, 0.0, t,
                              {"abstol": 1e-13, "reltol": 1e-13})
        exact = np.array(plant(x0=x, p=u)["xf"]).ravel()
        np.testing.assert_allclose(car.kinematic_commands(x, u, t), exact[car.NQ:], rtol=0, atol=1e-10)
    # the velocities after DT are what the interval map predicts, and they moved
    np.testing.assert_allclose(car.kinematic_commands(x, u), np.array(car.Controller().F(x, u)[0]).ravel()[4:],
                               rtol=0, atol=1e-12)
    assert np.max(np.abs(car.kinematic_commands(x, u) - x[4:])) > 1e-3
    with pytest.raises(ValueError, match="outside the interval"):
        car.kinematic_commands(x, u, 2 * car.DT)
    with pytest.raises(ValueError, match="the input must be 2 finite numbers"):
        car.kinematic_commands(x, [1.0])


def test_step_documents_the_state_and_the_input(modules):
    doc = modules["car"].Controller.step.__doc__
    for line in ("x[0] x", "x[3] phi", "x[5] v2", "u[0] u1, d/dt v1 = c_v*u1", "kinematic_commands(x, u)"):
        assert line in doc, line
    assert modules["car"].NQ == 4
    # a model with drift is controlled in its own inputs: no kinematic commands
    assert not hasattr(modules["boat"], "kinematic_commands") and not hasattr(modules["boat"], "NQ")
    assert "actuator" not in modules["boat"].Controller.step.__doc__


# ------------------------------------------------------------------ compiled interval map
def test_a_jit_design_gives_a_module_that_compiles_when_it_can(diffdrive_model, tmp_path):
    model = diffdrive_model.second_order()
    cost = stage_cost([1, 2, 1, 1, 1], [1, 1], model.states, model.inputs)
    settings = ControllerSettings(dt=0.1, horizon=8, input_bounds={"u1": 0.2, "u2": 0.5})
    text = render_controller_module(build_controller(model, cost, settings.replace(jit=True)), start={"x": 1.0})
    assert "JIT = True" in text
    # one meaning of a start: absolute values, unlisted states at the setpoint
    assert "START = {'x': 1.0, 'y': 0.0, 'theta': 0.0, 'v1': 0.0, 'v2': 0.0}" in text
    path = tmp_path / "jit.py"
    path.write_text(text)
    x0 = [-0.5, 0.25, 0.0, 0.0, 0.0]
    reference = build_controller(model, cost, settings).solve(x0).u
    script = f"import sys; sys.path.insert(0, {str(tmp_path)!r}); import jit; print(jit.USE_JIT, jit.Controller().step({x0}).tolist())"
    if shutil.which("gcc"):
        run = subprocess.run([sys.executable, "-I", "-c", script], capture_output=True, text=True, timeout=300, check=True)
        used, u = run.stdout.strip().split(" ", 1)
        assert used == "True"
        np.testing.assert_allclose(json.loads(u), reference, rtol=0, atol=1e-6)
    # without gcc: the same problem uncompiled, and a warning that says so
    env = {k: v for k, v in os.environ.items() if k != "PATH"}
    env["PATH"] = str(tmp_path)
    run = subprocess.run([sys.executable, "-I", "-c", script], capture_output=True, text=True, timeout=300, check=True, env=env)
    used, u = run.stdout.strip().split(" ", 1)
    assert used == "False" and "not on PATH" in run.stderr
    np.testing.assert_allclose(json.loads(u), reference, rtol=0, atol=1e-6)


def _jit_module(diffdrive_model, tmp_path):
    model = diffdrive_model.second_order()
    cost = stage_cost([1, 2, 1, 1, 1], [1, 1], model.states, model.inputs)
    settings = ControllerSettings(dt=0.1, horizon=8, input_bounds={"u1": 0.2, "u2": 0.5}, jit=True)
    (tmp_path / "jit.py").write_text(render_controller_module(build_controller(model, cost, settings), start={"x": 1.0}))
    return "import sys; sys.path.insert(0, %r); import jit; jit.Controller()" % str(tmp_path)


@pytest.mark.skipif(not (shutil.which("gcc") and hasattr(os, "killpg")), reason="needs gcc and process groups")
def test_ctrl_c_during_the_module_s_compile_stops_the_compiler(diffdrive_model, tmp_path):
    """The module compiles with gcc as a child it waits for, as the library does: a SIGINT sent
    to the process alone (a kernel's interrupt) raises at once, and the compiler's process group
    (a driver with two children here) is stopped. Under CasADi's own JIT (system()) the signal
    was lost until the compiler ended."""
    import signal
    import time

    script = _jit_module(diffdrive_model, tmp_path)
    tools = tmp_path / "bin"
    tools.mkdir()
    started = tmp_path / "compiler.pid"
    (tools / "gcc").write_text(f'#!/bin/sh\necho $$ > {started}\nsleep 60 & sleep 61\nwait\n')
    (tools / "gcc").chmod(0o755)
    env = {**os.environ, "PATH": f"{tools}{os.pathsep}{os.environ['PATH']}"}
    child = subprocess.Popen([sys.executable, "-I", "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True, env=env)
    try:
        for _ in range(6000):  # the "compiler" has started, with its children
            if started.exists() and started.read_text().strip() and child.poll() is None:
                break
            assert child.poll() is None, child.communicate()[1]
            time.sleep(0.02)
        group = int(started.read_text())
        time.sleep(0.2)
        child.send_signal(signal.SIGINT)
        out, err = child.communicate(timeout=30)  # lost, it would wait for the sleeps (60 s)
    finally:
        if child.poll() is None:
            child.kill()
    assert "KeyboardInterrupt" in err and child.returncode != 0, err
    for _ in range(250):  # the driver and both sleeps are gone (reaped, or never a zombie for long)
        try:
            os.killpg(group, 0)
        except ProcessLookupError:
            break
        time.sleep(0.02)
    else:
        raise AssertionError("the compiler's process group is still running")


def test_a_failing_compile_in_the_module_says_so(diffdrive_model, tmp_path):
    script = _jit_module(diffdrive_model, tmp_path)
    tools = tmp_path / "bin"
    tools.mkdir()
    (tools / "gcc").write_text("#!/bin/sh\necho 'gcc: fatal error: no space left' >&2\nexit 1\n")
    (tools / "gcc").chmod(0o755)
    env = {**os.environ, "PATH": f"{tools}{os.pathsep}{os.environ['PATH']}"}
    run = subprocess.run([sys.executable, "-I", "-c", script], capture_output=True, text=True, env=env, timeout=300)
    assert run.returncode != 0
    assert ("RuntimeError: JIT = True: the C compile of the interval map failed (gcc: fatal error: no space left); "
            "set JIT = False.") in run.stderr


# ------------------------------------------------------------------ the printer
X, Y, TH, L = sp.symbols("x y theta l")
NAMES = {X: "x[0]", Y: "x[1]", TH: "x[2]", L: "P['l']"}


def test_the_printer_has_the_whitelist_of_the_translation():
    assert set(codegen._FUNCTIONS) == set(_casadi._UNARY)
    with pytest.raises(ModelError, match="cannot translate gamma"):
        python_casadi(sp.gamma(X), NAMES)
    with pytest.raises(ModelError, match="'q', which is neither"):
        python_casadi(X + sp.Symbol("q"), NAMES)
    with pytest.raises(ModelError, match="not a finite real number"):
        python_casadi(X + sp.I, NAMES)


def _evaluate(code, values):
    x = ca.DM(values[:3])
    return float(eval(code, {"ca": ca, "x": x, "P": {"l": values[3]}}))  # code made by the printer, not input


LEAVES = st.sampled_from([X, Y, TH, L, sp.Integer(2), sp.Integer(-3), sp.Rational(1, 3), sp.pi])


def _tree(children):
    return st.one_of(
        st.tuples(children, children).map(lambda ab: ab[0] + ab[1]),
        st.tuples(children, children).map(lambda ab: ab[0] - ab[1]),
        st.tuples(children, children).map(lambda ab: ab[0] * ab[1]),
        st.tuples(children, children).map(lambda ab: ab[0] / (1 + ab[1] ** 2)),
        st.tuples(children, st.sampled_from([2, 3, -1, sp.Rational(1, 2), sp.Rational(8, 3)])).map(
            lambda ab: sp.Abs(ab[0]) ** ab[1] if not sp.sympify(ab[1]).is_integer else ab[0] ** ab[1]),
        children.map(lambda a: -a),
        st.tuples(st.sampled_from([sp.sin, sp.cos, sp.atan, sp.tanh, sp.Abs, sp.exp]), children).map(
            lambda fa: fa[0](fa[1] / 4)),
        st.tuples(children, children).map(lambda ab: sp.atan2(ab[0], ab[1])),
    )


@hsettings(max_examples=150, deadline=None)
@given(expr=st.recursive(LEAVES, _tree, max_leaves=8), values=st.permutations([0.31, 0.73, 1.17, 1.41]))
def test_printed_code_computes_what_the_library_s_translation_computes(expr, values):
    if expr.has(sp.zoo, sp.nan, sp.oo, -sp.oo):
        return
    code = python_casadi(expr, NAMES)
    symbols = ca.SX.sym("s", 4)
    library = ca.Function("e", [symbols], [_casadi.to_casadi(expr, dict(zip([X, Y, TH, L], ca.vertsplit(symbols))))])
    want = float(library(values))
    if not np.isfinite(want) or abs(want) > 1e100:
        return
    assert _evaluate(code, values) == pytest.approx(want, rel=1e-9, abs=1e-12), code


def test_the_printer_writes_python_precedence_correctly():
    for expr, code in [
        (X * sp.tan(TH) / L, "x[0] * ca.tan(x[2]) / P['l']"),
        ((X - TH / 2) ** 2, "(x[0] - x[2] / 2)**2"),
        ((-X) ** 3, "-x[0]**3"),
        (X / (2 * L), "x[0] / (2 * P['l'])"),
        (sp.Abs(Y) ** sp.Rational(10, 3), "ca.fabs(x[1])**(10 / 3)"),
        (1 / sp.sqrt(X), "1 / ca.sqrt(x[0])"),
        (sp.Integer(10) ** 12 * X ** 12, "1e12 * x[0]**12"),
    ]:
        assert python_casadi(expr, NAMES) == code


# ------------------------------------------------------------------ what stays as it was
def test_template_is_found():
    assert "class Controller" in load_template("controller.py.j2")


def test_codegen_writes_a_controller_of_the_extension_only(diffdrive_model):
    # the module is written from a built controller, and none is built for kinematics
    with pytest.raises(ModelError, match=r"second_order\(\)"):
        build_controller(diffdrive_model, sp.Symbol("x") ** 2, ControllerSettings())


def test_start_must_name_states(designs):
    with pytest.raises(SettingsError, match="the start names"):
        render_controller_module(designs["diffdrive"][0].controller, start={"q": 1.0})


def test_the_real_part_sympy_writes_for_a_real_variable_is_the_variable():
    """SymPy writes abs(exp(x / 8)) as exp(re(x) / 8) (its symbols are complex); the model's are
    real (found by the property test above)."""
    expr = sp.Abs(sp.exp(X / 8)) + sp.im(X)
    assert expr == sp.exp(sp.re(X) / 8) + sp.im(X)
    values = [0.31, 0.73, 1.17, 1.41]
    symbols = ca.SX.sym("s", 4)
    library = ca.Function("e", [symbols], [_casadi.to_casadi(expr, dict(zip([X, Y, TH, L], ca.vertsplit(symbols))))])
    assert float(library(values)) == pytest.approx(np.exp(0.31 / 8))
    assert _evaluate(python_casadi(expr, NAMES), values) == pytest.approx(np.exp(0.31 / 8))


def test_a_tiny_step_at_the_tolerance_is_converged_in_both_controllers(modules):
    # Ipopt's stop on a step that no longer changes the iterate: a kinematic AUV's 111 of 200
    # solves ended so at inf_pr 1e-17, inf_du 1.1e-13, mu 2e-14 (tol 1e-13) and counted as failed
    from designer.control._solver_status import AT_TOLERANCE, TINY_STEP, TINY_STEP_ACCURACY, converged

    tol = modules["diffdrive"].TOLERANCE

    def stats(status, inf_pr, inf_du, mu):
        return {"return_status": status, "success": False,
                "iterations": {"inf_pr": [1.0, inf_pr], "inf_du": [1.0, inf_du], "mu": [0.1, mu]}}

    at = stats(TINY_STEP, 1e-17, 1.1 * tol, 0.2 * tol)
    cases = {
        "at the tolerance": (at, (True, TINY_STEP + AT_TOLERANCE)),
        "dual infeasibility beyond it": (stats(TINY_STEP, 1e-17, 2 * TINY_STEP_ACCURACY * tol, 0.2 * tol), (False, TINY_STEP)),
        "infeasible": (stats(TINY_STEP, 1e-6, tol, tol), (False, TINY_STEP)),
        "barrier still large": (stats(TINY_STEP, 1e-17, tol, 1e-4), (False, TINY_STEP)),
        "no iterations recorded": ({"return_status": TINY_STEP}, (False, TINY_STEP)),
        "another failure at the same numbers": (stats("Maximum_Iterations_Exceeded", 1e-17, tol, tol),
                                                 (False, "Maximum_Iterations_Exceeded")),
        "Ipopt's success": ({"return_status": "Solve_Succeeded", "success": True}, (True, "Solve_Succeeded")),
    }
    for name, (st_, expected) in cases.items():
        assert converged(st_, tol) == expected, name
        assert modules["diffdrive"].converged(st_) == expected, name


def test_the_module_solves_in_deviations_from_a_setpoint_away_from_the_origin(tmp_path):
    """As the library's NLP (F_dev): the module's is in deviations from SETPOINT, through the model
    moved there exactly; at the AGV's (2, 1) the absolute states are known to 4e-16, above the
    solver's tolerance on the gaps of states of size 1e-11 (docs/controller.md)."""
    from pathlib import Path


    d = design(load_model(str(Path(__file__).parent / "models" / "north-unicycle.toml")), {"certify": False})
    module = _import(write_controller_module(d.controller, tmp_path / "nu.py", **d.module_options()), "nu")
    assert "-x[3] * ca.sin(x[2])," in inspect.getsource(module.deviation_dynamics)  # cos(theta + pi/2), exactly
    rng = np.random.default_rng(3)
    for dev in rng.normal(0, 0.3, (5, 5)):
        u = rng.normal(0, 1, 2)
        np.testing.assert_allclose(np.array(module.deviation_dynamics(ca.DM(dev), ca.DM(u))).ravel(),
                                   np.array(module.dynamics(ca.DM(module.SETPOINT + dev), ca.DM(u))).ravel(), atol=1e-12)
        assert float(module.deviation_stage_cost(ca.DM(dev), ca.DM(u))) == pytest.approx(
            float(module.stage_cost(ca.DM(module.SETPOINT + dev), ca.DM(u))), rel=1e-9)
    # the same inputs as the library's, state by state along its closed loop
    X = d.simulate(duration=2.0, plant="rk4", progress=False).x
    c, ctrl = d.controller, module.Controller()
    c.reset()
    for x in X:
        np.testing.assert_allclose(ctrl.step(x, allow_failure=True), c.solve(x).u, atol=1e-6)
