"""The NLP works in deviations from the setpoint (``MPCController.F_dev``, the model moved to
its setpoint in SymPy): a state near ``x = 2`` is known to 4e-16 only in absolute numbers, and
an AGV parked at (2, 1) rose after settling at 43 steps, at none moved to the origin."""

from pathlib import Path

import numpy as np
import sympy as sp

from designer import design, load_model
from designer.control._centred import centred_model

MODELS = Path(__file__).parent / "models"


def test_the_model_moved_to_its_setpoint_is_exact():
    model = load_model(str(MODELS / "north-unicycle.toml"))  # parked facing north at (2, -1)
    d = design(model, {"certify": False, "jit": False})
    f, cost = centred_model(d.controller.model, d.controller.cost)
    x, y, theta = d.controller.model.states[:3]
    # cos(theta + pi/2) is -sin(theta): no pi left to round
    assert not f.has(sp.pi) and sp.simplify(f[0] + d.controller.model.states[3] * sp.sin(theta)) == 0
    # the cost moved there: the original cost at p + q, and 0 at q = 0
    p = dict(zip(d.controller.model.states, d.controller.model.setpoint))
    at = {q: sp.Rational(k + 1, 7) for k, q in enumerate(d.controller.model.states)}
    moved = {q: at[q] + p[q] for q in at}
    assert sp.N(cost.subs(at) - d.controller.cost.subs(moved), 30) == 0 or abs(
        float(cost.subs(at)) - float(d.controller.cost.subs(moved))) <= 1e-12 * abs(float(cost.subs(at)))
    assert cost.subs({q: 0 for q in (*d.controller.model.states, *d.controller.model.inputs)}) == 0
    # the interval map in deviations agrees with the absolute one where both are accurate
    c = d.controller
    xa = c.setpoint + np.array([0.3, -0.2, 0.1, 0.05, -0.02])
    u = np.array([0.5, -0.25])
    xf, qf = c.step(xa, u)
    np.testing.assert_allclose(xf, np.array(c.F(xa, u)[0]).ravel(), rtol=0, atol=1e-14)
    assert abs(qf - float(c.F(xa, u)[1])) <= 1e-12 * qf
    # at the origin nothing moves
    origin = design(load_model("unicycle"), {"certify": False})
    assert centred_model(origin.controller.model, origin.controller.cost) is None


def test_a_translated_setpoint_solves_the_same_problem_to_the_last_digits(tmp_path):
    """Translation invariance: the vehicle parked at (2, -1) and at (0, 0), both facing north,
    start 6e-8 from their setpoints; in absolute numbers the plans near 2 keep 8 of their digits."""
    text = (MODELS / "north-unicycle.toml").read_text()
    (tmp_path / "at-origin.toml").write_text(text.replace("x = 2\ny = -1\n", "x = 0\ny = 0\n"))
    dev = np.array([1.0, -2.0, 3.0, 1.0, -1.0]) * 2.0**-24  # 2 + dev is exact: the two starts are the same
    settings = {"certify": False, "jit": False, "horizon": 30, "restarts": 0}
    solves = []
    for path in (MODELS / "north-unicycle.toml", tmp_path / "at-origin.toml"):
        c = design(load_model(str(path)), settings).controller
        sol = c.solve(c.setpoint + dev)
        assert sol.success, sol.status
        solves.append((sol.value, sol.u, sol.x_pred - c.setpoint))
    (v1, u1, X1), (v2, u2, X2) = solves
    assert abs(v1 - v2) <= 1e-12 * v2
    np.testing.assert_allclose(u1, u2, rtol=1e-10, atol=1e-12 * np.abs(u2).max())
    np.testing.assert_allclose(X1, X2, rtol=0, atol=1e-15)


def test_a_deviation_below_the_spacing_of_the_doubles_is_solved_from(tmp_path):
    """A closed loop carries the deviation (the plant integrates it): at y = -1 the doubles are
    2.2e-16 apart, and a forklift held at the cost of that one step rose after settling at 56
    steps.  Given the deviation, the solve at (2, -1) is the solve at the origin."""
    import pytest

    from designer.errors import SettingsError

    text = (MODELS / "north-unicycle.toml").read_text()
    (tmp_path / "at-origin.toml").write_text(text.replace("x = 2\ny = -1\n", "x = 0\ny = 0\n"))
    dev = np.array([0.0, 3e-17, 0.0, 0.0, 0.0])  # y - (-1) = 3e-17 is not a double apart from -1
    settings = {"certify": False, "jit": False, "horizon": 30, "restarts": 0}
    far = design(load_model(str(MODELS / "north-unicycle.toml")), settings).controller
    near = design(load_model(str(tmp_path / "at-origin.toml")), settings).controller
    x = far.setpoint + dev
    assert np.array_equal(x, far.setpoint)  # the absolute state has lost it: it is the setpoint
    given = far.solve(x, deviation=dev)
    origin = near.solve(near.setpoint + dev)
    assert given.success and origin.success and origin.value > 0
    assert abs(given.value - origin.value) <= 1e-12 * origin.value
    np.testing.assert_allclose(given.u, origin.u, rtol=1e-10, atol=0)
    with pytest.raises(SettingsError, match="not the measured state"):
        far.solve(x, deviation=dev + 0.1)
