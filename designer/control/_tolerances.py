"""The tolerances a closed loop is judged by (issue "honest success"): per state, by kind.

A coordinate is inside when it is within 1 mm (a length) or 1 degree (an angle) of the
setpoint. A speed, a state that moves coordinates and is moved by none (the second-order
extension's ``v``, a boat's surge and yaw rates), is judged by what it moves: it is inside
when nothing it moves moves by more than that coordinate's tolerance a second. A unicycle's
speed is then held to 1 mm/s and its turning rate to 1 degree per second, while a wheel of
radius 0.1 m that drives a point at 0.05 m per radian is held to 0.02 rad/s, not to a
"1 mm/s" read in its own radians per second.
"""

from __future__ import annotations

import math

import sympy as sp

__all__ = ["ANGLE_TOLERANCE", "LENGTH_TOLERANCE", "default_accuracy", "default_tolerances"]

#: Default tolerance of a length, metres: 1 mm (and 1 mm/s for a speed that moves a length at unit rate).
LENGTH_TOLERANCE = 1e-3
#: Default tolerance of an angle, radians: 1 degree (and of a rate that turns an angle at unit
#: rate, a turning or steering rate: 1 degree per second).
ANGLE_TOLERANCE = math.pi / 180

#: Below this a linearization's entry counts as zero (a cosine of pi/2 is 6e-17, not a motion).
_NO_MOTION = 1e-12


def default_tolerances(model, length: float = LENGTH_TOLERANCE) -> tuple[tuple[str, float], ...]:
    """Every state of ``model`` with its default tolerance: 1 degree for an angle
    (:attr:`Model.angle_states`), ``length`` (1 mm) for another coordinate, and for a speed
    (a state that, linearized at the setpoint at rest, moves other states and is moved by
    none) ``min_i tol_i / |df_i/ds|`` over the coordinates ``i`` it moves: what moves each of
    them by its tolerance a second.  The declared position (``[pose]``) counts as one
    coordinate moved at the rate ``|(df_x/ds, df_y/ds)|``, so that the tolerances do not depend
    on where the vehicle faces.

    For unit vector fields (every library vehicle) a speed gets 1 mm/s and a turning or
    steering rate 1 degree per second: a steering rate held to 1 mm/s would be held to 0.057
    degrees per second (the car's closed loop under its fast settings had every other state
    inside from 440 s on and the steering rate still at 0.39 degrees per second at 450 s)."""
    states = list(model.states)
    angles = set(model.angle_states)
    base = [ANGLE_TOLERANCE if s in angles else float(length) for s in states]
    if model.f is None:  # a kinematic model qdot = G(q) v: its states are coordinates
        return tuple((s.name, tol) for s, tol in zip(states, base))
    at = {**dict(zip(states, model.setpoint)), **{u: sp.Integer(0) for u in model.inputs}}
    J = sp.Matrix(model.f).jacobian(states).xreplace(at).xreplace(model.parameter_values)
    rates = [[_rate(J[i, j]) if i != j else 0.0 for j in range(len(states))] for i in range(len(states))]
    names = [s.name for s in states]
    pose = getattr(model, "pose", None)
    plane = [names.index(nm) for nm in (pose.position or ())] if pose is not None else []
    out = []
    for j, s in enumerate(states):
        moved = [i for i in range(len(states)) if rates[i][j] > 0]
        moved_by = [k for k in range(len(states)) if rates[j][k] > 0]
        if s in angles or not moved or moved_by:
            out.append((s.name, base[j]))
            continue
        limits = [base[i] / rates[i][j] for i in moved if i not in plane]
        if any(i in plane for i in moved):
            limits.append(float(length) / math.hypot(*(rates[i][j] for i in plane)))
        out.append((s.name, min(limits)))
    return tuple(out)


def _rate(entry: sp.Expr) -> float:
    """``|entry|``, 0 below :data:`_NO_MOTION`; 1 where it is not a number (moves, at an unknown rate)."""
    if not entry.is_number:
        return 1.0
    value = abs(complex(entry))
    return value if value >= _NO_MOTION else 0.0


def default_accuracy(model) -> tuple[tuple[str, float], ...]:
    """The paper's parking accuracy (Section 5): 1 mm on the declared position, 1 degree on
    the heading; for a model without a declared pose, every state as in
    :func:`default_tolerances`."""
    if model.pose is None or not model.pose.names:
        return default_tolerances(model)
    heading = model.pose.heading
    return tuple((nm, ANGLE_TOLERANCE if nm == heading else LENGTH_TOLERANCE) for nm in model.pose.names)
