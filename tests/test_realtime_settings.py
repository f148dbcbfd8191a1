"""Settings that make a solve faster must change the solves they claim to change.

Ipopt reads ``mu_init`` (the setting ``warm_mu_init``) only with its monotone barrier update;
its adaptive update takes the first barrier parameter from the complementarity of the
initial point (``IpAdaptiveMuUpdate.cpp`` reads no ``mu_init``).  The car's settings use the
adaptive update, so :data:`designer.paper.CAR_FAST` holds no ``warm_mu_init``
(docs/paper-results.md, "The car in real time").
"""

from __future__ import annotations

import numpy as np
import pytest

from designer import design_settings, load_model
from designer.control.controller import ControllerSettings, build_controller
from designer.paper import CAR_FAST
from designer.symbolic.stage_cost import stage_cost


def _closed_loop(mu_strategy: str, warm_mu_init: float | None, steps: int = 4):
    """A few primal-dual warm-started steps of the differential drive's MPC (6), N = 10."""
    model = load_model("diffdrive").second_order()
    cost = stage_cost([1, 2, 1, 1, 1], [1, 1], model.states, model.inputs)
    settings = ControllerSettings(dt=0.1, horizon=10, input_bounds={"u1": 0.2, "u2": 0.6}, tolerance=1e-10,
                                  warm_start="primal-dual", mu_strategy=mu_strategy, warm_mu_init=warm_mu_init)
    ctrl = build_controller(model, cost, settings)
    x = np.array([-0.3, 0.15, 0.0, 0.0, 0.0])
    inputs, iterations = [], []
    for _ in range(steps):
        sol = ctrl.solve(x)
        assert sol.success, sol.status
        inputs.append(sol.u)
        iterations.append(sol.iterations)
        x = np.array(ctrl.F(x, sol.u)[0]).ravel()
    return np.array(inputs), iterations


def test_warm_mu_init_changes_the_monotone_solves():
    # the check below can fail: with the monotone update the barrier parameter is used
    u_default, its_default = _closed_loop("monotone", None)
    u_small, its_small = _closed_loop("monotone", 1e-9)
    assert its_small[1:] != its_default[1:]
    assert sum(its_small[1:]) < sum(its_default[1:])
    np.testing.assert_allclose(u_small, u_default, atol=1e-6)  # the same optima


def test_warm_mu_init_has_no_effect_on_the_adaptive_solves():
    u_default, its_default = _closed_loop("adaptive", None)
    u_small, its_small = _closed_loop("adaptive", 1e-9)
    assert its_small == its_default
    np.testing.assert_array_equal(u_small, u_default)


@pytest.mark.parametrize("changes", [{}, dict(CAR_FAST)])
def test_car_fast_states_no_setting_without_effect(changes):
    s = design_settings(load_model("car"), changes, paper=True).controller  # as run_scenario
    assert s.mu_strategy == "adaptive" and s.solver == "ipopt"
    assert s.warm_mu_init is None
    if changes:
        assert s.warm_start == "primal-dual" and s.tolerance == 1e-10 and s.solver_options == ()
