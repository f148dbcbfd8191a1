"""Proposed speed bounds from degree 3 on (``designer.proposal.SPEED_BOUNDED``).

The robot with an off-axle trailer of ``benchmarks/models/`` (degree of nonholonomy 3)
planned, without them, 20 m/s from rest into a point where it then stood still for good.
"""

from pathlib import Path

import numpy as np

from designer import design, load_model

OFF_AXLE = Path(__file__).resolve().parent.parent / "benchmarks" / "models" / "off-axle-trailer.toml"


def test_the_first_plan_of_the_off_axle_trailer_keeps_to_the_speed_bounds():
    d = design(load_model(str(OFF_AXLE)), {"certify": False})
    speed = 1 / d.settings.controller.dt
    assert dict(d.settings.controller.state_bounds) == {"v": (-speed, speed), "w": (-speed, speed)}
    c = d.controller
    names = [sym.name for sym in c.model.states]
    start = np.array(c.setpoint, float)
    for name, value in d.start:
        start[names.index(name)] = value
    plan = c.solve(start)
    assert plan.success
    assert np.max(np.abs(plan.x_pred[:, 4:])) <= speed * (1 + 1e-6)
    # the same first solve without them drives several times faster
    free = design(load_model(str(OFF_AXLE)), {"certify": False, "state_bounds": {}}).controller
    assert np.max(np.abs(free.solve(start).x_pred[:, 4:])) > 2 * speed
