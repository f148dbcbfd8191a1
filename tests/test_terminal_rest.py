"""``terminal_rest``: every plan of (6) ends with the extension's velocities at 0.

The shifted plan, held at rest over its new last interval, is then a plan of the problem
again, of cost ``V - l_0 + l(x_N, 0)`` (``l_0`` the cost of its first interval, ``l(x_N, 0)``
that of resting one interval at the plan's end): checked here as an identity on a small
case, in the library and in the generated module.
"""

import importlib.util
import shutil

import numpy as np
import pytest

from designer import SettingsError, design, load_model
from designer.control.settings import ControllerSettings
from designer.products.codegen import write_controller_module
from designer.products.proof import proof_sketch

START = [-0.3, 0.1, 0.0, 0.0, 0.0]  # x, y, theta, v1, v2 of the differential drive's extension


@pytest.fixture(scope="module")
def resting():
    return design(load_model("diffdrive"), {"certify": False, "restarts": 1, "horizon": 10, "terminal_rest": True})


def _interval_cost(c, x, u):
    return float(c.F(x, u)[1])


def test_plans_end_at_rest_and_the_shifted_plan_costs_the_tail_plus_resting(resting):
    c = resting.controller
    assert c.brake.states == (3, 4)
    lo, hi = c.end_bounds
    np.testing.assert_array_equal(lo[3:], 0.0) and np.testing.assert_array_equal(hi[3:], 0.0)
    assert np.all(np.isinf(lo[:3]))
    first = c.solve(START)
    assert first.success
    np.testing.assert_allclose(first.x_pred[-1][3:], 0.0, atol=1e-9)
    x1 = first.x_pred[1]
    shifted = c._rolled_shift(x1, c._shifted(x1))
    X, U = first.x_pred, first.u_pred
    expected = first.value - _interval_cost(c, X[0], U[0]) + _interval_cost(c, X[-1], np.zeros(c.m))
    assert shifted.value == pytest.approx(expected, rel=1e-9)
    np.testing.assert_allclose(shifted.w[-c.n:], X[-1], atol=1e-9)  # it rested where the plan ended
    second = c.solve(x1)
    assert second.success and second.value <= shifted.value * (1 + 1e-9) < first.value
    # without the constraint the same problem's plan ends in motion
    free = design(load_model("diffdrive"), {"certify": False, "restarts": 1, "horizon": 10}).controller
    assert np.linalg.norm(free.solve(START).x_pred[-1][3:]) > 1e-3


def test_a_rolled_out_iterate_brakes_in_its_last_interval(resting):
    c = resting.controller
    first = c.solve(START)
    x1 = first.x_pred[1]
    U = c._split(c._shifted(x1)["w"])[1]
    U[-1] = [0.5, -0.5]  # an iterate that does not end at rest
    rolled = c._rolled(x1, U, 1.0, {"lam_x": None, "lam_g": None}, "iterate")
    np.testing.assert_allclose(rolled.w[-c.n:][3:], 0.0, atol=1e-12)
    np.testing.assert_allclose(rolled.w[:-c.n].reshape(c.N, -1)[:-1, c.n:], U[:-1])  # the others kept


def test_the_generated_module_ends_its_plans_at_rest_too(resting, tmp_path):
    c = resting.controller
    path = write_controller_module(c, tmp_path / "dd.py")
    text = path.read_text()
    assert "TERMINAL_REST = True" in text
    spec = importlib.util.spec_from_file_location("dd", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    ctrl = module.Controller()
    c.reset()
    np.testing.assert_allclose(ctrl.step(np.array(START)), c.solve(START).u, atol=1e-6)
    X, U = ctrl.last_plan
    np.testing.assert_allclose(X[-1][3:], 0.0, atol=1e-9)
    x1 = X[1]
    shifted = c._rolled_shift(x1, c._shifted(x1))
    _, value, _, _ = ctrl._rolled_shift(x1, ctrl._shifted(x1))
    assert value == pytest.approx(shifted.value, rel=1e-9)
    # the constant is the switch: edited to False, the module's plans end in motion
    path.write_text(text.replace("TERMINAL_REST = True", "TERMINAL_REST = False"))
    spec = importlib.util.spec_from_file_location("dd_free", path)
    free = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(free)
    ctrl = free.Controller()
    ctrl.step(np.array(START))
    assert np.linalg.norm(ctrl.last_plan[0][-1][3:]) > 1e-3


def test_the_proof_sketch_states_the_terminal_constraint(resting):
    tex = proof_sketch(resting.analysis, resting.certificate, controller=resting.controller)
    assert "the terminal constraint $v_{1}(T) = 0$, $v_{2}(T) = 0$ is added to (6)" in tex
    assert r"\textbf{The terminal constraint.}" in tex  # among what the user must still verify
    plain = design(load_model("diffdrive"), {"certify": False, "horizon": 10})
    assert "terminal constraint" not in proof_sketch(plain.analysis, plain.certificate, controller=plain.controller)


def test_refused_where_no_velocity_is_driven_by_the_inputs_alone():
    with pytest.raises(SettingsError, match="terminal_rest"):
        design(load_model("boat"), {"certify": False, "terminal_rest": True}).controller
    with pytest.raises(SettingsError, match="terminal_rest must be true or false"):
        ControllerSettings(terminal_rest="yes")


def test_proposed_from_degree_three_on():
    two = design(load_model("unicycle"), {"certify": False})  # degree of nonholonomy 2
    assert two.settings.controller.terminal_rest is False
    assert two.settings.origin("terminal_rest").origin == "default"
    for name in ("chained-4", "chained-5"):  # degrees of nonholonomy 3 and 4
        deep = design(load_model(name), {"certify": False})
        assert deep.settings.controller.terminal_rest is True
        assert deep.settings.origin("terminal_rest").origin == "proposed"
    stated = design(load_model("chained-5"), {"certify": False, "terminal_rest": False})
    assert not stated.settings.controller.terminal_rest and stated.settings.origin("terminal_rest").origin != "proposed"
    # the paper's car (degree 3) keeps (6) as the paper states it: its file says so
    car = design(load_model("car"), {"certify": False, "jit": False}).settings
    assert car.controller.terminal_rest is False and car.origin("terminal_rest").origin == "model file"


@pytest.mark.latex
@pytest.mark.skipif(shutil.which("pdflatex") is None, reason="needs pdflatex (texlive-latex-base)")
def test_the_proof_sketch_with_the_terminal_constraint_compiles(resting, tmp_path):
    from designer.products.proof import write_proof

    run = resting.simulate(duration=1.0, progress=False)
    files = write_proof(resting.analysis, tmp_path, pdf=True, certificate=resting.certificate,
                        controller=resting.controller, result=run)
    assert files.pdf is not None and files.pdf.stat().st_size > 0 and not files.warnings
