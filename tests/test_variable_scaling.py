"""``variable_scaling = "dilation"``: the NLP (6) solved in the variables divided by their sizes.

The sizes are those of the dilation of the homogeneous approximation (theory note, Section 12):
for the cost (7), ``c_i |z_i|^p_i``, the size of variable ``i`` at the level ``L = l(x, 0)`` is
``(L / c_i)^(1 / p_i)``, checked here against that formula from the cost's own weights.  The scaled
NLP is the same problem: its optimum is the unscaled one's (in the library's two transcriptions
and in the generated module), and the optimal value of the exactly homogeneous chained form obeys
``V(Lambda_alpha x) = alpha^d V(x)``.
"""

import importlib.util

import numpy as np
import pytest

from designer import SettingsError, design, design_settings, load_model
from designer.control._transcription import has_compiler
from designer.control.settings import ControllerSettings
from designer.products.codegen import write_controller_module

# the paper's car: 1e12 x^12 + 1e6 y^4 + 1e6 theta^6 + phi^12 + v1^12 + v2^12 + 1e-2 (u1^12 + u2^12)
CAR_WEIGHTS = np.array([1e12, 1e6, 1e6, 1, 1, 1, 1e-2, 1e-2])
CAR_EXPONENTS = np.array([12, 4, 6, 12, 12, 12, 12, 12])


@pytest.fixture(scope="module")
def car():
    return design(load_model("car"), {"certify": False, "horizon": 2, "jit": False,
                                      "variable_scaling": "dilation"}).controller


def test_the_sizes_are_the_dilation_of_the_cost(car):
    rng = np.random.default_rng(3)
    for _ in range(5):
        x = rng.uniform(-1, 1, car.n) * np.array([1e-2, 1e-5, 1e-3, 1e-2, 1e-2, 1e-2])
        level = float(car.l(x, np.zeros(car.m)))
        assert 0 < level < 1
        expected = np.minimum(1.0, (level / CAR_WEIGHTS) ** (1.0 / CAR_EXPONENTS))
        np.testing.assert_allclose(car.sizes(x), expected, rtol=1e-9)
    # the size of x is eps_x rho with rho^12 the level: each term of the cost is at most the level
    x = np.array([3e-3, 0, 0, 0, 0, 0])
    assert car.sizes(x)[0] == pytest.approx(3e-3, rel=1e-9)


def test_the_sizes_cover_the_initial_guess_and_stop_at_one(car):
    x = np.array([1e-3, 0, 0, 0, 0, 0])
    X = np.zeros((car.N + 1, car.n))
    U = np.zeros((car.N, car.m))
    X[1, 3], U[0, 1] = 0.2, 5.0  # the guess steers 0.2 rad with an input beyond 1
    sizes = car.sizes(x, car._join(X, U))
    assert sizes[3] == pytest.approx(0.2) and sizes[7] == 1.0
    assert sizes[0] == pytest.approx(1e-3, rel=1e-9)
    far = np.array([-1.5, 0.75, 0, 0, 0, 0])  # the paper's start, outside the unit sphere
    np.testing.assert_array_equal(car.sizes(far), 1.0)
    np.testing.assert_array_equal(car.sizes(np.zeros(car.n)), 1.0)  # at the setpoint: nothing to scale


@pytest.mark.parametrize("jit", [False, pytest.param(True, marks=pytest.mark.skipif(not has_compiler(), reason="no gcc"))])
def test_the_unscaled_optimum_is_the_scaled_problems(jit):
    # the problem has local optima, so the two solvers are compared at one: the scaled NLP, started
    # from the unscaled optimum and its multipliers, stays there (in the model's units)
    changes = {"certify": False, "horizon": 12, "jit": jit, "solver_options": {}, "warm_start": "primal-dual"}
    plain = design(load_model("chained-4"), {**changes, "variable_scaling": "none"}).controller
    scaled = design(load_model("chained-4"), {**changes, "variable_scaling": "dilation"}).controller
    assert scaled._structured == jit
    x = np.zeros(plain.n)
    x[:4] = [0.05, -0.02, 0.004, -0.001]
    for _ in range(2):
        a = plain.solve(x)
        assert a.success
        prev = plain._previous
        b = scaled._attempt(x, prev["w"], True, (prev["lam_x"], prev["lam_g"], prev["scale"]))
        assert b.success and b.iterations <= 5
        assert b.value == pytest.approx(a.value, rel=1e-9)
        # the input applied; the plan's tail, where the 12th powers are flat, agrees to about 1e-3
        np.testing.assert_allclose(scaled._split(b.w)[1][0], a.u, atol=1e-6)
        assert np.all(scaled.sizes(x)[:4] < 0.2)  # the scaling was at work
        x = a.x_pred[1]


def test_the_value_of_the_homogeneous_chained_form_is_homogeneous_of_degree_d():
    d = design(load_model("chained-4"), {"certify": False, "horizon": 30, "variable_scaling": "dilation"})
    c = d.controller
    degree = d.analysis.control_cost.d
    r = d.analysis.extension.homogeneity.r
    z = np.array([1.0, -1.0, 1.0, -1.0, 0, 0])
    values = []
    for alpha in (1e-2, 1e-3):
        c.reset()
        sol = c.solve(z * np.power(alpha, np.array(r, dtype=float)))
        assert sol.success
        values.append(sol.value)
    assert values[1] / values[0] == pytest.approx(10.0 ** -degree, rel=1e-3)


def test_the_generated_module_scales_as_the_library(tmp_path):
    d = design(load_model("chained-4"), {"certify": False, "horizon": 12, "jit": False})
    assert d.settings.controller.variable_scaling == "dilation"  # proposed at degree 3
    c = d.controller
    path = write_controller_module(c, tmp_path / "chained.py")
    text = path.read_text()
    assert "VARIABLE_SCALING = 'dilation'" in text
    spec = importlib.util.spec_from_file_location("chained", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    ctl = module.Controller()
    x = np.zeros(c.n)
    x[:4] = [0.02, -0.01, 0.003, 0.001]
    for _ in range(3):
        sol = c.solve(x)
        u = ctl.step(x, allow_failure=True)
        np.testing.assert_allclose(ctl.sizes(x), c.sizes(x), rtol=1e-12)
        np.testing.assert_allclose(u, sol.u, atol=1e-6)
        x = sol.x_pred[1]


def test_proposed_from_degree_three_and_stated_by_the_car_for_its_design_only():
    for name, expected in (("unicycle", "none"), ("chained-4", "dilation"), ("diffdrive", "none")):
        s = design(load_model(name), {"certify": False}).settings
        assert s.controller.variable_scaling == expected
        assert s.origin("variable_scaling").origin == ("proposed" if expected == "dilation" else "default")
    car = load_model("car")
    design_run, paper_run = design_settings(car), design_settings(car, paper=True)
    assert design_run.controller.variable_scaling == "dilation" and design_run.origin("variable_scaling").origin == "model file"
    assert paper_run.controller.variable_scaling == "none" and paper_run.origin("variable_scaling").origin == "paper"


def test_an_unknown_scaling_is_refused():
    with pytest.raises(SettingsError, match="variable_scaling must be one of none, dilation"):
        ControllerSettings(variable_scaling="homogeneous")
