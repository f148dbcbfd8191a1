"""Pure bracket displacements and the sizes and speed bounds proposed from them.

The values are checked against the isoperimetric problem they solve: for the unicycle's
approximation ``ydot = v1 theta`` a closed manoeuvre moves ``y`` by the area its ``(x, theta)``
path encloses; with ``|v1|, |v2| <= 1`` for unit time the largest area is the square turned by
45 degrees travelled at full speed in both coordinates, ``1/8``; Brockett's integrator moves
``x3`` by twice the area, ``1/4``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from designer import analyze, design, load_model
from designer.control._displacements import _extrapolated, bracket_displacements
from designer.proposal import RANGE_PER_INTERVAL


def _kappa(name: str):
    model = load_model(name)
    return bracket_displacements(analyze(model).approximation, dict(model.parameters))


def test_unicycle_moves_y_by_the_largest_enclosed_area():
    d = _kappa("unicycle")
    assert d.weights == (1, 2, 1)
    assert d.coefficients[0] == 1.0 and d.coefficients[2] == 1.0
    assert d.coefficients[1] == pytest.approx(1 / 8, rel=1e-4)


def test_brockett_moves_x3_by_twice_the_area():
    d = _kappa("brockett")
    assert d.coefficients == pytest.approx((1.0, 1.0, 1 / 4), rel=1e-4)


def test_deeper_coordinates_move_less():
    d = _kappa("car-trailer-1")
    assert d.weights == (1, 1, 2, 3, 4)
    kappa = d.coefficients
    assert all(k is not None and k > 0 for k in kappa)
    # the weight-2 coordinate with the speeds' coordinates back at 0 is the unicycle's area
    assert kappa[2] == pytest.approx(1 / 8, rel=1e-4)
    # every weight further down, the pure displacement drops by an order of magnitude or more
    assert kappa[3] < kappa[2] / 5 and kappa[4] < kappa[3] / 5


def test_deeper_states_leave_the_lighter_displacements_alone():
    # the approximation is triangular by weight, and the coordinates deeper than z_i are free:
    # a second trailer behind the car changes none of the first trailer's kappa
    one, two = _kappa("car-trailer-1"), _kappa("car-trailer-2")
    assert two.weights[:5] == one.weights
    assert two.coefficients[:5] == pytest.approx(one.coefficients, rel=1e-6)


def test_deepest_vehicle_gets_displacement_sizes_and_speed_bounds():
    d = design(load_model("car-trailer-2"), {"certify": False})  # degree of nonholonomy 5
    sizes = d.settings.analysis.sizes
    a = sp.Rational(1, 1000)
    assert sizes[:2] == (a, a)
    kappa = _kappa("car-trailer-2").coefficients
    for size, k, r in zip(sizes[2:6], kappa[2:], (2, 3, 4, 5)):
        assert 10 ** -0.5 <= float(size) / (k * float(a) ** r) <= 10 ** 0.5  # kappa rounded to 10^(r k / d), d = 10
    assert d.settings.origin("sizes").origin == "proposed"
    assert "pure displacement" in d.settings.origin("sizes").why
    dt = d.settings.controller.dt
    bounds = dict(d.settings.controller.state_bounds)
    # the steering rate v2 moves the bounded phi (|phi| <= pi/3): a quarter of its range per interval
    steer = RANGE_PER_INTERVAL * float(2 * sp.pi / 3) / dt
    assert set(bounds) == {"v1", "v2"}
    assert bounds["v1"] == pytest.approx((-1 / dt, 1 / dt)) and bounds["v2"] == pytest.approx((-steer, steer))
    assert d.settings.origin("state_bounds").origin == "proposed"
    assert d.settings.controller.warm_start == "primal-dual"
    # the controller enforces them, beside the model's own steering bound
    c = d.controller
    names = [s.name for s in d.analysis.control_model.states]
    assert c.x_ub[names.index("v1")] == pytest.approx(1 / dt)
    assert c.x_ub[names.index("phi")] == pytest.approx(float(sp.pi / 3))


def _balanced(name: str) -> dict:
    """The balanced cost's settings stated for a vehicle below degree 5."""
    d = _kappa(name)
    a = 1e-3
    sizes = [k * a**r for k, r in zip(d.coefficients, d.weights)] + [1] * 4
    return {"certify": False, "sizes": sizes, "state_bounds": {"v1": [-1, 1], "v2": [-1, 1]}}


def test_stated_bounds_and_sizes_win():
    stated = {"certify": False, "state_bounds": {"v1": [-0.5, 0.5]}, "sizes": [1] * 9}
    d = design(load_model("car-trailer-1"), stated)
    assert dict(d.settings.controller.state_bounds) == {"v1": (-0.5, 0.5)}
    assert d.settings.origin("state_bounds").origin == "argument"
    assert all(s == 1 for s in d.settings.analysis.sizes)


@pytest.mark.parametrize("name, n", [("chained-4", 4), ("car-trailer-1", 5)])
def test_shallower_vehicles_keep_their_sizes(name, n):
    d = design(load_model(name), {"certify": False})  # degree of nonholonomy 3 and 4
    a = sp.Rational(1, 1000)
    assert d.settings.analysis.sizes[:n] == tuple(a**r for r in d.analysis.coordinates.weights)
    if name == "chained-4":  # at degree 3 the speeds are bounded by one length unit per sampling interval
        speed = 1 / d.settings.controller.dt
        assert dict(d.settings.controller.state_bounds) == {"v1": (-speed, speed), "v2": (-speed, speed)}
        assert d.settings.origin("state_bounds").origin == "proposed"
    else:  # at degree 4 they were measured to slow the car with a trailer down
        assert d.settings.controller.state_bounds == ()


def test_no_speed_bounds_below_degree_three():
    d = design(load_model("unicycle"), {"certify": False})  # degree of nonholonomy 2
    assert d.settings.controller.state_bounds == () and d.settings.origin("state_bounds").origin == "default"


def test_the_balanced_cost_leaves_the_old_stall_at_once():
    # where the car with a trailer stood still under sizes a^(r_i) (tests/test_restarts.py),
    # the first solve under the balanced sizes already drives: far below standing still
    stall = np.array([0.4864, -0.0715, 0.1341, -0.0244, -0.2024, 0.0, 0.0])
    c = design(load_model("car-trailer-1"), _balanced("car-trailer-1")).controller
    first = c.solve(stall)
    still = c.value_of(np.tile(stall, (c.N + 1, 1)), np.zeros((c.N, c.m)))
    assert first.success and first.value < 0.1 * still
    assert np.ptp(first.x_pred[:, 0]) > 0.5
    assert np.all(np.abs(first.x_pred[:, 5:7]) <= 1 / c.settings.dt + 1e-6)  # within the speed bounds


def test_past_the_solve_budget_the_deepest_are_extrapolated():
    model = load_model("car-trailer-2")
    approx = analyze(model).approximation
    full = bracket_displacements(approx, dict(model.parameters))
    short = bracket_displacements(approx, dict(model.parameters), solve_budget=0)
    assert not any(full.estimated)
    # nothing solved but the weight-1 coordinates: kappa_r = q^(r - 1) / r! with q = 1/4
    assert short.estimated == (False, False, True, True, True, True)
    assert short.coefficients[2:] == pytest.approx([0.25 ** (w - 1) / math.factorial(w) for w in (2, 3, 4, 5)])
    # a count of solves, not seconds: weights 2 to 4 take 8 + 6 + 16 solves, weight 5 ten more
    assert bracket_displacements(approx, dict(model.parameters), solve_budget=39).estimated == (False,) * 5 + (True,)
    # where some are solved, the extrapolation continues their decay: from the car's solved
    # weights 1 to 3, weights 4 and 5 within a factor 2 of their solved values
    r, kappa = list(full.weights), list(full.coefficients[:4]) + [None, None]
    estimated = [False] * 4 + [True, True]
    for w, ref in ((4, full.coefficients[4]), (5, full.coefficients[5])):
        assert 0.5 < _extrapolated(r, kappa, estimated, w) / ref < 2


LONG_TRAILER = Path(__file__).resolve().parent / "models" / "car-long-trailer.toml"


def test_a_longer_vehicle_gets_smaller_sizes_by_its_displacements_over_its_chained_form_s():
    """A trial's car (wheelbase l = 1.5 m) with a 2 m trailer stood still 0.5 m short under the
    chained forms' sizes 1/1000^r_i.  Its approximation is the chained form's with the
    coefficients 1/l and 1/d^2 (zdot_3 = v z_2 / l, zdot_5 = -v z_4 / d^2), so its pure
    displacements are the chained form's times the products of them along each bracket."""
    from designer.control._displacements import unit_coefficients
    from designer.proposal import _vehicle_scale

    model = load_model(str(LONG_TRAILER))
    analysis = analyze(model)
    params = dict(model.parameters)
    unit = unit_coefficients(analysis.approximation, params)
    z = analysis.approximation.states
    v, w = analysis.approximation.inputs
    assert unit.h == (v, w, v * z[1], v * z[2], -v * z[3])
    own = bracket_displacements(analysis.approximation, params).coefficients
    ref = bracket_displacements(unit, params).coefficients
    l, d = 1.5, 2.0
    for got, want in zip([a / b for a, b in zip(own, ref)], [1, 1, 1 / l, 1 / l, 1 / (l * d**2)]):
        assert got == pytest.approx(want, rel=1e-3)
    # rounded to powers 10^(r_i k_i / d) for the cost degree 8: the weights stay powers of ten
    assert [float(c) for c in _vehicle_scale(analysis, 8)] == pytest.approx([1, 1, 10 ** -0.25, 1, 0.1])
    sizes = design(model, {"certify": False}).settings.analysis.sizes
    assert [float(s) for s in sizes[:5]] == pytest.approx([1e-3, 1e-3, 10 ** -0.25 * 1e-6, 1e-9, 1e-13])
    # the unit lengths of the library's car with a trailer are its chained form: nothing changes
    ct1 = analyze(load_model("car-trailer-1"))
    assert unit_coefficients(ct1.approximation, dict(ct1.model.parameters)) is None


def test_the_car_with_a_long_trailer_parks_with_the_proposed_settings():
    """As `designer design tests/models/car-long-trailer.toml` with no flags: exit 0, parked at
    323 s of 400 s, the value falling at every step (measured 2026-12-25; under the chained
    forms' sizes it stood still 0.5 m short from 15 s on)."""
    d = design(load_model(str(LONG_TRAILER)), {"certify": False})
    result = d.simulate(progress=False)
    summary = result.summary()
    assert summary["settled"], summary["out_of_tolerance"]
    assert summary["value_falls"] and summary["value_stalled_since"] is None
