"""The generated standalone controller module behaves like the library's controller."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import sympy as sp

from designer.products.codegen import render_controller_module, write_controller_module
from designer.products._templating import load_template
from designer.control.controller import ControllerSettings, build_controller
from designer.errors import ModelError
from designer.symbolic.stage_cost import stage_cost


SETTINGS = ControllerSettings(dt=0.1, horizon=20, input_bounds={"u1": 0.2, "u2": "pi/5"})

CHILD = """
import json, sys
import numpy as np
sys.path.insert(0, {folder!r})
import generated
assert "designer" not in sys.modules, "the generated module imported designer"
ctrl = generated.Controller()
x = generated.start_pose()
out = []
for _ in range(5):
    u = ctrl.step(x)
    out.append([u.tolist(), ctrl.last_value])
    x = np.array(generated.F(x, u)[0]).ravel()
print(json.dumps(out))
"""


@pytest.fixture(scope="module")
def generated(tmp_path_factory, diffdrive_model):
    model = diffdrive_model.second_order()
    cost = stage_cost([1, 2, 1, 1, 1], [1, 1], model.states, model.inputs)
    folder = tmp_path_factory.mktemp("gen")
    path = write_controller_module(
        build_controller(model, cost, SETTINGS), folder / "generated.py", demo_duration=0.3, start={"x": -1.5, "y": 0.75}
    )
    return model, cost, path


def test_generated_module_gives_the_library_inputs(generated):
    model, cost, path = generated
    run = subprocess.run(
        [sys.executable, "-I", "-c", CHILD.format(folder=str(path.parent))],
        capture_output=True, text=True, timeout=300, check=True,
    )
    got = json.loads(run.stdout.strip().splitlines()[-1])
    ctrl = build_controller(model, cost, SETTINGS)
    x = np.array([-1.5, 0.75, 0, 0, 0])
    for u_gen, v_gen in got:
        sol = ctrl.solve(x)
        np.testing.assert_allclose(u_gen, sol.u, rtol=1e-9, atol=1e-12)
        assert v_gen == pytest.approx(sol.value, rel=1e-9)
        x = np.array(ctrl.F(x, sol.u)[0]).ravel()


def test_running_the_module_prints_the_final_state(generated):
    _, _, path = generated
    run = subprocess.run([sys.executable, "-I", str(path)], capture_output=True, text=True, timeout=300, check=True)
    assert "final state after 0.30 s" in run.stdout
    assert "theta = " in run.stdout and "value = " in run.stdout


def test_module_documents_dynamics_and_cost(generated):
    text = generated[2].read_text()
    assert "d/dt x = v1*cos(theta)" in text
    assert "theta**4 + u1**4" in text
    compile(text, "generated.py", "exec")


def test_template_is_found():
    assert "class Controller" in load_template("controller.py.j2")


def test_codegen_writes_a_controller_of_the_extension_only(diffdrive_model):
    # the module is written from a built controller, and none is built for kinematics
    with pytest.raises(ModelError, match=r"second_order\(\)"):
        build_controller(diffdrive_model, sp.Symbol("x") ** 2, SETTINGS)


def test_a_compiled_design_is_written_without_a_compiler(generated):
    model, cost, _ = generated
    text = render_controller_module(build_controller(model, cost, SETTINGS.replace(jit=True)), start={"x": 1.0})
    assert "EXPAND = True" in text and "'jit'" not in text
    # one meaning of a start: absolute values, unlisted states at the setpoint
    assert "START = {'x': 1.0, 'y': 0.0, 'theta': 0.0, 'v1': 0.0, 'v2': 0.0}" in text


def test_start_must_name_states(generated):
    from designer.errors import SettingsError

    model, cost, _ = generated
    with pytest.raises(SettingsError, match="the start names"):
        render_controller_module(build_controller(model, cost, SETTINGS), start={"q": 1.0})

