"""Settings the designer proposes for a model nobody tuned (theory note, Section 12).

:func:`propose_settings` fills in every setting that neither the model file nor the
caller stated (origin ``default``) from what the analysis found, and records for each
that it was ``proposed`` and why.  The rules, measured on the library's vehicles
(docs/choosing-settings.md, ``benchmarks/new_vehicles.py``):

* **Cost degree.** ``d = 2 lcm(r, s)`` makes every exponent of (7) an even integer; from a
  degree of nonholonomy of :data:`DEEP` on (a car with one trailer: 24, two trailers: 120)
  the cost spans more orders of magnitude than floating point holds near the setpoint, and
  the first solves let the value rise; ``d = 2 max(r, s)`` is proposed instead: every
  exponent ``d / r_i >= 2`` keeps the cost twice continuously differentiable and
  homogeneous of degree ``d``, which is all Theorem 3.5 asks.
* **Characteristic sizes.** From a degree of nonholonomy of 3 on, the states get the sizes
  ``eps_i = a^(r_i)`` with ``a =`` :data:`SIZE_SCALE` and the velocities and inputs 1: the
  cost keeps its homogeneity (all state terms scale alike) while moving becomes cheap
  against being away.  On the chained form of degree 3 this is what decided parking
  (``a = 1, 0.3, 0.1, 0.03`` left it 0.54 to 0.006 m away; ``1e-3`` parked it).  A vehicle
  whose approximation is a chained form's with coefficients (a car of wheelbase ``l`` with a
  trailer of length ``d``: ``zdot_5 = -v z_4 / d^2``) gets, from :data:`DEEP` on,
  ``eps_i = c_i a^(r_i)``, ``c_i`` its pure displacements over the chained form's (``1 / (l d^2)``
  for ``z_5``), where they are below 1 (:func:`_vehicle_scale`): a 1.5 m car with a 2 m trailer
  stood still 0.5 m short under ``a^(r_i)`` and parks with ``c_i a^(r_i)``.  At degree 3 the long
  car of wheelbase 2.5 m parks under either, at 132 s with none and at 66 s with 25 rises of the
  value at the floor of its cost after settling, in three times the wall time, so it keeps
  ``a^(r_i)`` there.  From
  :data:`BALANCED` on, ``eps_i = kappa_i a^(r_i)``, ``kappa_i`` the pure displacement of ``z_i``
  by a manoeuvre of unit speed and duration
  (:func:`~designer.control._displacements.bracket_displacements`): undoing an offset of
  ``z_i`` then costs what keeping it costs.  With ``kappa_i = 1`` the car with two trailers
  (``kappa_6 = 1e-5``) stood still 0.5 m short of its setpoint: the manoeuvre cost
  ``1 / kappa_6^2`` times more than the offset.
  Where an input's vector field moves a coordinate at the setpoint slower than at unit rate
  (wheel speeds as inputs), its velocity and input get the size ``1 / min_i |G_ij(p)|``, at
  every degree: moving a metre a second then costs what a metre of offset does.
* **Objective scaling.** The value falls by many orders of magnitude along a run: each
  solve's objective is divided by the cost of its initial guess and Ipopt's barrier is
  updated adaptively (theory note, Section 11), with the shifted primal warm start.
* **Termination.** Ipopt's own "acceptable" termination (:data:`IPOPT_ACCEPTABLE`) and
  :data:`MAX_ITERATIONS` per warm-started solve (:data:`COLD_MAX_ITERATIONS` from a cold
  guess): the late solves near the setpoint, at the solver's accuracy, otherwise fail on the
  iteration limit after thousands of iterations (the offset-point robot: 64 failed solves and
  46 s without, none and 10 s with), and at the floating-point floor of the cost they fail on
  any limit.
* **Sampling time and horizon.** What must be long enough is the horizon *time*
  ``T = N dt``, and it grows with the degree of nonholonomy (the shunting manoeuvres get
  longer): :data:`HORIZON_TIME` per degree, with ``N =`` :data:`INTERVALS` (``dt = T / N``).
  Where state bounds slow a turn (a car's heading turns through its bounded steering), the
  horizon holds at least two quarter turns at the tightest turning they allow, at unit speed
  (:func:`_turning_time`), with more intervals of the same ``dt``, and the duration grows with
  it: a car of wheelbase 2.5 m with ``abs(phi) <= 0.5`` gets 14.4 s instead of 6 s and parks at
  132 s of its 144 s, where it stood still 1.06 m off.
* **Duration.** :data:`RUN_TIME` per degree of nonholonomy, long enough to settle (degree 2
  settled at up to 38.6 s, a unicycle parked facing north; 60 s, tried, let the offset-point
  robot's value rise at 11 steps after 43 s, at the floor of its cost; the car with a trailer,
  degree 4, settles to 1 cm and 1 degree at 347 s; its value falls about
  an order of magnitude every 17 s near the setpoint, its position like the 8th root of it).
  At degree 5 the balanced cost settles the car with two trailers to 1 cm and 1 degree at
  68 s, and 150 s keep its design within 10 minutes here (500 s before).
* **Fallback plans.** At every degree (``fallbacks``): each solve, valued by its inputs
  rolled out from the measured state, is compared with the shifted plan, a failed solve's
  rolled-out iterate and standing still (``designer.control._fallbacks``), and the lowest
  is applied; the offset-point robot (degree 2) rose 13 times after settling without them.
* **Restarts.** From a degree of nonholonomy of :data:`RESTARTED` on, a step whose value does
  not fall by a tenth of its stage cost (relaxed dynamic programming) solves
  :data:`RESTARTS` manoeuvre guesses as well and keeps the lowest optimum
  (:mod:`designer.control._restarts`): the car with a trailer otherwise stands still
  0.5 m short of the setpoint, in a local optimum of (6) that the warm start never leaves.
* **Terminal rest.** From :data:`RESTING` on, every plan ends with the extension's velocities
  at 0 (``terminal_rest``), so that the shifted plan, held at rest over its new last
  interval, costs ``V - l_0 + dt l(x_N, 0)``.
* **Plant tolerance.** From :data:`DEEP` on, the simulated plant integrates to the absolute
  tolerance :data:`DEEP_PLANT_TOLERANCE` (``plant_tolerance``, 1e-13 below): after settling,
  the deepest coordinates are far smaller than 1e-13, and at the default the plant's
  integration error raised the value of the robot towing two trailers where the controller's
  own prediction would not have.
* **Tolerances.** From :data:`COARSE` on, "parked" means within :data:`COARSE_TOLERANCE`
  (1 cm) on lengths and velocities and 1 degree on angles; below, the defaults by kind
  (1 mm, 1 degree).
* **Input bounds.** None, recorded as proposed with its reason: the proposal does not invent
  actuator limits; bounds make the horizon needed longer (state them in ``[controller]``
  where they are known).  At
  :data:`SPEED_BOUNDED` and from :data:`BALANCED` on, the speeds (the velocity states of the extension) get
  ``|v_j| <= 1 / dt``, one unit (a metre, a radian) per sampling interval.  A robot with an off-axle trailer
  otherwise planned 20 m/s from rest into a point where it stood still for good, and at degree 5
  the balanced cost drives so fast that between samples, where no bound is enforced, the plant
  leaves the RK4 prediction (the car with two trailers ran its steering past pi/2).
* **Compiled.** From :data:`COMPILED` on, where a C compiler is on ``PATH``, the interval
  map and its derivatives are compiled (``jit``): a solve of the robot towing two trailers
  (``benchmarks/models/robot-two-trailers.toml``) takes a third of the time, its whole closed
  loop 244 s instead of 596 s; without a compiler the report says what installing one gains.
* **Variable scaling.** From :data:`SCALED` on, each solve divides the states and inputs by
  their sizes at the measured state (``variable_scaling = "dilation"``,
  :meth:`~designer.control.controller.MPCController.sizes`): for the cost (7) the dilation
  ``eps_i rho^r_i`` that takes the cost's unit sphere to the state (theory note, Section 12), so
  that every solve near the setpoint sees numbers of order one.
* **Warm start.** From :data:`BALANCED` on, the shifted plan *and multipliers* (Ipopt's
  adaptive barrier update starts from their small complementarity), ending after
  :data:`DEEP_ACCEPTABLE_ITER` acceptable iterations: 7 to 9 iterations per step for the car with two trailers instead of 50 to 230.

A proposal never overrides a stated value: the library's paper vehicles keep the paper's.

>>> from designer import load_model, design
>>> d = design(load_model("unicycle"), {"certify": False})
>>> d.settings.controller.horizon, d.settings.origin("horizon").origin
(30, 'proposed')
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
import sympy as sp

from .control.settings import PLANT_TOLERANCE
from .settings import DesignSettings
from .symbolic.stage_cost import cost_degree

__all__ = [
    "BALANCED",
    "COMPILED",
    "DEEP",
    "DEEP_ACCEPTABLE_ITER",
    "DEEP_PLANT_TOLERANCE",
    "SIZED",
    "SPEED_BOUNDED",
    "HORIZON_TIME",
    "INTERVALS",
    "IPOPT_ACCEPTABLE",
    "MAX_ITERATIONS",
    "COLD_MAX_ITERATIONS",
    "RESTARTED",
    "RESTARTS",
    "RESTING",
    "RANGE_PER_INTERVAL",
    "RUN_TIME",
    "SCALED",
    "SIZE_SCALE",
    "COARSE",
    "COARSE_TOLERANCE",
    "depth",
    "propose_settings",
    "speed_bounds_replaced",
]

#: From this degree of nonholonomy on, the cost degree ``2 max(r, s)`` is proposed.
DEEP = 4

#: From this degree of nonholonomy on, the balanced cost: sizes ``kappa_i a^(r_i)`` from the
#: pure displacements, speed bounds and a primal-dual warm start.  Degree 4 keeps ``a^(r_i)``:
#: the car with a trailer and the chained form of 5 states park with them and the value falls
#: at every step, while under the balanced cost they reach the setpoint sooner but the value
#: rises in the end game (measured 2026-12-17, docs/choosing-settings.md).
BALANCED = 5

#: From this degree of nonholonomy on, characteristic sizes ``a^(r_i)`` are proposed.
SIZED = 3
#: At this degree of nonholonomy, and from :data:`BALANCED` on, the speeds of the extension get
#: ``|v_j| <= 1 / dt``: a robot with an off-axle trailer (degree 3) otherwise planned 20 m/s from
#: rest, into a point where it stood still for good (a stationary point of the cost that only a
#: third-order bracket leaves).  Degree 4 (``dt = 1`` s, so ``|v_j| <= 1``) keeps none: with them the
#: car with a trailer settled at 399 s of its 400 s instead of 352 s, in 3.5 times the wall time,
#: and the chained form of 5 states ran over 12 minutes instead of 4 (measured 2026-12-18).
SPEED_BOUNDED = 3
#: The length scale ``a`` of those sizes.
SIZE_SCALE = sp.Rational(1, 1000)

#: Ipopt's own defaults of its "acceptable" termination, which the controller otherwise
#: tightens to the tolerance (the car's paper settings state the same).
IPOPT_ACCEPTABLE = {
    "acceptable_tol": 1e-6,
    "acceptable_iter": 15,
    "acceptable_dual_inf_tol": 1e10,
    "acceptable_constr_viol_tol": 1e-2,
    "acceptable_compl_inf_tol": 1e-2,
}

#: From :data:`BALANCED` on: the acceptable iterations in a row that end a solve.
DEEP_ACCEPTABLE_ITER = 5

#: From this degree of nonholonomy on, the controller is compiled (``jit``) where a C compiler
#: is found: each solve takes a fifth to a twentieth of its time through CasADi's SX virtual
#: machine (the first solve of the chained form of 4 states: 0.04 s instead of 0.99 s), for a
#: compile of 3 to 9 s.  Below, the solves are fast enough and the compile would dominate.
COMPILED = 3

#: From this degree of nonholonomy on, the NLP's variables are scaled by the dilation at the
#: measured state (``variable_scaling = "dilation"``): near the setpoint the deepest
#: coordinates fall far below 1, Ipopt's absolute tolerances and its tiny-step test stop
#: seeing them, and its solves end on the iteration limit.  Measured with
#: ``benchmarks/new_vehicles.py`` (2026-12-24, docs/choosing-settings.md): the failed solves of
#: the degree-3 models fell from 726 to 258, those of degrees 4 and 5 from 327 to 255, and most
#: wall times by a third to four fifths; the value rose after settling less often at degree 3
#: (80 steps to 29) and more often at degrees 4 and 5 (98 to 191).
SCALED = 3

#: Proposed iteration limit per solve.  The solves of an end game at the floating-point floor
#: of the cost (the value no longer falls) fail on any limit: with 300 the robot towing two
#: trailers had not finished its 400 s within 20 minutes, with 100 it parks (measured
#: 2026-12-18, uncompiled; there the car with a trailer parked at 368 s instead of 352 s and
#: the chained form of 5 states as before; compiled, the car with a trailer parks at 301 s).
MAX_ITERATIONS = 100
#: Proposed iteration limit of a solve from a cold guess: the first solve has no plan to fall
#: back on (the car with two trailers' takes 215 to 225 iterations), the restarts' guesses start
#: far from an optimum.
COLD_MAX_ITERATIONS = 300

#: Proposed horizon time ``T = N dt`` by degree of nonholonomy (the deepest weight), seconds.
HORIZON_TIME = {1: 2.0, 2: 6.0, 3: 6.0, 4: 60.0, 5: 60.0}
#: Proposed number of intervals ``N`` of the horizon (``dt = T / N``).
INTERVALS = {1: 20, 2: 30, 3: 30, 4: 60, 5: 60}

#: Largest sampling time proposed where the horizon N is stated and T / N would be longer:
#: a steering angle can pass pi/2 between two samples of a longer one.
MAX_SAMPLING_TIME = 1.0

#: Manoeuvre guesses solved at a step that does not decrease the value (from :data:`RESTARTED` on).
RESTARTS = 6
#: From this degree of nonholonomy on, restarts (and with them the shifted plan and a failed
#: solve's rolled-out iterate as candidates): at degree 3 the front-wheel car's value rose at 4
#: steps without them.
RESTARTED = 3

#: From this degree of nonholonomy on, every plan ends at rest (``terminal_rest``): at degree 5
#: the plans otherwise end in motion, the shifted plan costs 5 to 400 times the value, and
#: the value of the car with two trailers rose at 42 of its 150 steps (measured 2026-12-17,
#: docs/choosing-settings.md); at degree 4 the value of the robot towing two trailers rose
#: after settling at 25 steps, at 1 with its plans at rest (the other rise: the plant, see
#: :data:`DEEP_PLANT_TOLERANCE`).  At degree 3 (from 2026-12-25; 4 before) the plans ended in
#: motion too, the warm start cost up to 1e8 times the optimum near the setpoint (its scaled
#: objective ended at 1e-7 to 1e-9, so the solves were accurate to a few digits), and the
#: degree-3 vehicles of the benchmark rose after settling at 59 steps together, at 7 with their
#: plans at rest (the forklift 40 to 0, the trial's hitch 17 to 1; the off-axle trailer 1 to 2,
#: the rolling ball 0 to 4), with far fewer failed solves (the forklift 325 to 36).
RESTING = 3

#: The simulated plant's absolute tolerance from :data:`DEEP` on (``plant_tolerance``).  With
#: the default 1e-13 the one rise of the value after settling left for the robot towing two
#: trailers was the plant's (with the controller's own interval map as the plant, none); with
#: 1e-18, none either (2026-12-24).  CVODES' relative tolerance stays 1e-13.
DEEP_PLANT_TOLERANCE = 1e-18

#: From this degree of nonholonomy on, lengths and velocities are judged parked within
#: :data:`COARSE_TOLERANCE` (angles within 1 degree, as always).
COARSE = 4
#: That tolerance: 1 cm.  The position converges like a high root of the value (the car with a
#: trailer: its 8th root), so that 1 mm takes many times longer than 1 cm: the car with a trailer
#: is inside 1 cm from 352 s of its 400 s, the car with two trailers from 63 s, and inside 1 mm
#: neither within 10 minutes of wall time here.
COARSE_TOLERANCE = 1e-2

#: Proposed closed-loop duration by degree of nonholonomy, seconds; past the table's deepest
#: row it grows in proportion to the degree.
RUN_TIME = {1: 20.0, 2: 40.0, 3: 60.0, 4: 400.0, 5: 150.0}
#: A model with drift (Section 4) runs this many times longer than :data:`RUN_TIME` of its
#: largest weight: the vehicles of a new-user trial with drift (a ship with damping, a 3-DOF
#: vessel, a rigid body) parked at 50, 59 and 63 s, none within the 40 s of weight 2, and the
#: paper's boat parks at 74 s.
DRIFT_RUN_TIME = 2.0
#: A model with drift gets this many times the horizon time (and intervals) of its largest
#: weight's row: with 6 s a trial's 3-DOF vessel's value rose at 29 steps by up to 2.4 %, with 12 s
#: at none, and its ship with damping and its rigid body parked sooner (44.6 s instead of 50.1 s,
#: 55.6 s instead of 63.3 s), their solves about three times slower.
DRIFT_HORIZON = 2.0


def depth(analysis) -> int:
    """The degree of nonholonomy of the kinematics (driftless), or the largest homogeneity
    weight of the system with drift: what the horizon has to grow with."""
    la = getattr(analysis, "lie_algebra", None)
    if la is not None:
        return int(la.degree_of_nonholonomy)
    return int(max(sp.ceiling(r) for r in analysis.homogeneity.r))


def _by_depth(table: dict[int, float], k: int) -> float:
    if k in table:
        return table[k]
    top = max(table)
    # past the table: grow linearly with the depth, as between its last two rows
    return table[top] + (k - top) * (table[top] - table[top - 1])


def _displacement_scale(analysis, d: int) -> tuple[list[sp.Expr], tuple[bool, ...]]:
    """``kappa_i`` of :func:`~designer.control._displacements.bracket_displacements` for the
    cost degree ``d`` (a size, not a measurement: rounded to a power ``10^(r_i k_i / d)``), 1
    where no manoeuvre moved ``z_i``."""
    from .control._displacements import bracket_displacements

    model = analysis.model
    found = bracket_displacements(analysis.approximation, dict(model.parameters))
    return _rounded(found.coefficients, found.weights, d), found.estimated


def _rounded(coefficients, weights, d: int) -> list[sp.Expr]:
    """Each ``c_i`` rounded to ``10^(r_i k_i / d)``, ``k_i`` an integer (1 for ``c_i >= 1`` or
    ``None``): the cost weights ``(c_i a^(r_i))^(-d / r_i) = 10^(-k_i) a^(-d)`` stay powers of
    ten whatever ``d / r_i``."""
    scale = []
    for c, r in zip(coefficients, weights):
        k = 0 if c is None or c >= 1 else round(d * math.log10(c) / r)
        scale.append(sp.Integer(10) ** sp.Rational(r * k, d))
    return scale


def _vehicle_scale(analysis, d: int) -> list[sp.Expr] | None:
    """``c_i = kappa_i / kappa_i^1`` (rounded by :func:`_rounded`, at most 1), ``kappa^1`` the pure
    displacements of the same approximation with unit coefficients
    (:func:`~designer.control._displacements.unit_coefficients`: a car with trailers' chained
    form); ``None`` where the coefficients are unit already or every ``c_i`` rounds to 1.

    Proposed from :data:`DEEP` on (the module docstring says why not at degree 3).  The sizes
    ``a^(r_i)`` were found on the chained forms; a vehicle whose manoeuvres move its
    deep coordinates less (a car of wheelbase 1.5 m with a 2 m trailer: ``c_5 = 1 / (l d^2) =
    0.17``) stood still 0.5 m short under them, undoing its trailer angle costing more than
    keeping it; with ``c_i a^(r_i)`` it parks and its value falls at every step.  Above 1 (a
    vehicle of short lengths) the sizes stay ``a^(r_i)``, which park those already."""
    from .control._displacements import bracket_displacements, unit_coefficients

    params = dict(analysis.model.parameters)
    unit = unit_coefficients(analysis.approximation, params)
    if unit is None:
        return None
    own = bracket_displacements(analysis.approximation, params)
    ref = bracket_displacements(unit, params)
    ratio = [None if a is None or b is None or b <= 0 else a / b for a, b in zip(own.coefficients, ref.coefficients)]
    scale = _rounded(ratio, own.weights, d)
    return scale if any(c != 1 for c in scale) else None


def _kappa_text(scale, estimated=()) -> str:
    text = "kappa = " + ", ".join(f"{float(c):.2g}" for c in scale)
    if any(estimated):
        text += (f"; {sum(estimated)} of the deepest extrapolated from the lower weights, past the "
                 "pure displacements' budget of NLP solves")
    return text


#: The share of a bounded state's range that a proposed speed bound lets it cross in one
#: sampling interval: the bounds hold at the samples only, and a steering that swings its whole
#: range in one interval overshoots between them (a car with ``abs(phi) <= 0.5`` and
#: ``abs(w) <= 1 / dt`` reached 0.75 rad, then ``tan(phi)`` blew up at ``pi/2``).
RANGE_PER_INTERVAL = 0.25


def _speed_bounds(analysis, dt: float) -> dict[str, tuple[float, float]]:
    """``|v_j| <= 1 / dt`` on the extension's velocity states the model leaves unbounded, and
    where the ``v_j`` move a bounded state ``q_i``, together at most :data:`RANGE_PER_INTERVAL`
    of its range per interval: ``|v_j| <= RANGE_PER_INTERVAL * width_i / (S_i dt)`` with
    ``S_i = max_q sum_j |G_ij(q)|`` over where the vehicle may be (:func:`_largest_rate`).
    Read at the setpoint alone, the rates missed the rolling ball's roll rate, which moves its
    pitch once the yaw has turned: its pitch reached 1.52 between the samples against its bound
    1.2, the pole of its model at pi/2."""
    model = analysis.model
    control = analysis.control_model
    bounded = {s.name for s, _ in control.state_bounds}
    speed = 1.0 / float(dt)
    names = [s.name for s in control.states[model.n:]]
    limits = [speed] * len(names)
    G = getattr(model, "G", None)
    if G is not None and G.shape[1] == len(names):
        for sym, interval in model.state_bounds:
            i = list(model.states).index(sym)
            width = float(control.numeric(interval.end)) - float(control.numeric(interval.start))
            moving = [j for j in range(len(names)) if not model.numeric(G[i, j]).is_zero]
            rate = _largest_rate(model, [G[i, j] for j in moving])
            if rate > 0 and math.isfinite(width):
                for j in moving:
                    limits[j] = min(limits[j], RANGE_PER_INTERVAL * width / (rate * float(dt)))
    return {name: (-lim, lim) for name, lim in zip(names, limits) if name not in bounded}


#: Grid points per state on which :func:`_largest_rate` samples a range.
_RATE_GRID = 49


def _largest_rate(model, entries) -> float:
    """``max_q sum_j |e_j(q)|`` of the entries ``e_j`` of a row of ``G``, sampled where the vehicle
    may be: a bounded state over its bounds, an angle (:attr:`Model.angle_states`) over a full
    turn, any other state at the setpoint (a length moves with the vehicle, and a row of ``G``
    rarely depends on one).  The value at the setpoint where the samples are not finite."""
    at = dict(zip(model.states, model.setpoint))
    exprs = [sp.Abs(model.numeric(e)) for e in entries]
    total = sp.Add(*exprs)
    at_setpoint = float(total.xreplace(at).xreplace(model.parameter_values))
    free = sorted(total.free_symbols & set(model.states), key=lambda s: s.name)[:3]  # a grid of at most 49^3
    if not free:
        return at_setpoint
    bounds = {s: (float(model.numeric(iv.start)), float(model.numeric(iv.end))) for s, iv in model.state_bounds}
    angles = set(model.angle_states)
    axes = []
    for s in free:
        c = float(model.numeric(at[s]))
        if s in bounds and all(math.isfinite(b) for b in bounds[s]):
            axes.append(np.linspace(*bounds[s], _RATE_GRID))
        elif s in angles:
            axes.append(c + np.linspace(-math.pi, math.pi, _RATE_GRID))
        else:
            axes.append(np.array([c]))
    rest = {s: v for s, v in at.items() if s not in free}
    f = sp.lambdify(free, total.xreplace(rest).xreplace(model.parameter_values), "numpy")
    with np.errstate(all="ignore"):
        values = np.broadcast_to(np.asarray(f(*np.meshgrid(*axes, indexing="ij")), dtype=float),
                                 tuple(a.size for a in axes))
    return float(values.max()) if np.all(np.isfinite(values)) else at_setpoint


def _speeds_bounded(analysis) -> bool:
    """Whether the proposal bounds the extension's speeds (:data:`SPEED_BOUNDED`, :data:`BALANCED`)."""
    k = depth(analysis)
    return (k == SPEED_BOUNDED or k >= BALANCED) and getattr(analysis, "extension", None) is not None


def speed_bounds_replaced(analysis, settings: DesignSettings) -> str | None:
    """A note where state bounds stated by a user (not a model file) leave out speed bounds
    the proposal would have set: a stated ``state_bounds`` is the whole set (the paper's car
    states ``{}`` on purpose), so ``--state-bounds 'phi=0.5'`` alone drops them, and what
    they were for (a first plan racing off, :func:`_speed_bounds`) with them."""
    origin = settings.stated().get("state_bounds")
    if origin is None or origin.from_file or not _speeds_bounded(analysis):
        return None
    stated = settings.controller.state_bounds_dict
    left = {name: b for name, b in _speed_bounds(analysis, settings.controller.dt).items() if name not in stated}
    if not left:
        return None
    every = {**{name: (float(lo), float(hi)) for name, (lo, hi) in stated.items()}, **left}
    if origin.origin == "command line":
        keep = "--state-bounds '" + ", ".join(
            f"{name}={hi:g}" if lo == -hi else f"{name}={lo:g}:{hi:g}" for name, (lo, hi) in every.items()) + "'"
    else:
        keep = "state_bounds = {" + ", ".join(f"{name!r}: ({lo:g}, {hi:g})" for name, (lo, hi) in every.items()) + "}"
    return (f"the state bounds given ({origin.origin}) replace the ones the designer proposes, so the speeds "
            f"{_speed_text(left)} are not bounded (unbounded, a first plan can race off and stand still short of "
            f"the setpoint); to keep them, state them too: {keep}.")


def _speed_text(bounds) -> str:
    return ", ".join(f"|{name}| <= {hi:g}" for name, (lo, hi) in bounds.items())


def _brakes(analysis) -> bool:
    """Whether the controlled system has velocity states driven by the inputs alone."""
    from .control._brake import brake_map

    return brake_map(analysis.control_model) is not None


def _fields_at_setpoint(model) -> sp.Matrix | None:
    """``G(p)`` of a driftless model (its vector fields at the setpoint), else ``None``."""
    G = getattr(model, "G", None)
    if G is None:
        return None
    return G.subs(dict(zip(model.states, model.setpoint))).subs(dict(model.parameters))


#: A coordinate a vector field moves at less than this share of its fastest rate at the setpoint
#: does not set the field's speed size (:func:`_unit_speeds`); the slowest rate among the
#: vehicles measured is a twentieth (the rolling ball's position, ``r = 0.05`` m per radian).
SLOWEST_RATE = 1e-3


class _SpeedSizes(NamedTuple):
    """The sizes of the extension's velocities ``v_j`` and of its inputs ``u_j`` (:func:`_speed_sizes`)."""

    velocities: tuple[sp.Expr, ...]
    inputs: tuple[sp.Expr, ...]

    def text(self) -> str:
        if self.inputs == self.velocities:
            return f"velocities and inputs {', '.join(map(str, self.velocities))}"
        return f"velocities {', '.join(map(str, self.velocities))} and inputs {', '.join(map(str, self.inputs))}"


def _speed_sizes(analysis) -> _SpeedSizes | None:
    """Per input ``v_j`` of the kinematics ``qdot = G(q) v``, ``1 / min_i |G_ij(p)|`` over the
    coordinates its vector field moves at the setpoint ``p``: the speed at which it moves each
    of them at unit rate or faster; the input ``u_j`` of the actuation ``vdot_j = D_j u_j``
    that gives it in a second, that over ``|D_j|``.  ``None`` where all are 1 (every library
    vehicle but the paper's: a unit speed is a metre or a radian a second, a unit input a unit
    acceleration) or for a model with drift.  A robot driven by its wheel speeds (``r/2 = 0.05``
    m per radian) otherwise pays for the 20 rad/s that a metre a second takes as much as for
    20 m of offset, and creeps: 1.6 cm short after its 40 s with sizes 5 (the fastest
    coordinate's), parked at 27 s with 20.  A unicycle pushed by a force on a mass of 4 (``D =
    1/4``, a new-user trial) stood 1.2 cm short after its 40 s with unit inputs."""
    at = _fields_at_setpoint(analysis.model)
    ext = getattr(analysis, "extension", None)
    if ext is None or at is None:
        return None
    model = analysis.model
    speeds = _unit_speeds(at, model)
    gains = [sp.nsimplify(sp.Abs(model.numeric(d))) for d in model.actuation.D] \
        if model.actuation is not None else [sp.Integer(1)] * len(speeds)
    inputs = tuple(v / g for v, g in zip(speeds, gains))
    return _SpeedSizes(speeds, inputs) if any(size != 1 for size in (*speeds, *inputs)) else None


def _unit_speeds(at: sp.Matrix, model) -> tuple[sp.Expr, ...]:
    """Per column of ``G(p)``, the speed ``1 / min_i |G_ij(p)|`` at which it moves every
    coordinate it moves at unit rate or faster (1 for a column that is zero at ``p``).  The
    declared position (``[pose]``) counts as one coordinate moved at the rate
    ``|(G_xj, G_yj)|``: the same vehicle parked facing south-west (``cos = sin = -0.707``)
    otherwise got other sizes, and another horizon, than facing east (a new-user trial)."""
    names = [s.name for s in model.states]
    pose = getattr(model, "pose", None)
    plane = [names.index(nm) for nm in (pose.position or ())] if pose is not None else []
    sizes = []
    for j in range(at.shape[1]):
        rates = [sp.nsimplify(sp.Abs(at[i, j])) for i in range(at.shape[0]) if at[i, j] != 0 and i not in plane]
        if plane and any(at[i, j] != 0 for i in plane):
            rates.append(sp.nsimplify(sp.sqrt(sum(at[i, j] ** 2 for i in plane))))
        # a coordinate moved far slower than the column's fastest is moved by brackets in effect: a
        # car at tan(phi) = 1e-3 turns 1e-3 rad per metre, and its rate gave v1 the size 1e3, weight 1e-36
        rates = [q for q in rates if q >= SLOWEST_RATE * max(rates)]
        sizes.append(1 / min(rates) if rates else sp.Integer(1))
    return tuple(sizes)


class _Turn(NamedTuple):
    """Two quarter turns at the tightest turning the state bounds allow (:func:`_turning_time`)."""

    time: float  #: seconds, at unit speed
    state: str  #: the coordinate turned
    rate: float  #: its largest rate at unit speed, inside the bounds
    bounded: tuple[str, ...]  #: the bounded states that limit it

    def text(self) -> str:
        return (f"two quarter turns of {self.state} (pi at its largest rate inside the bounds of "
                f"{', '.join(self.bounded)}, {self.rate:.3g} a second at unit speed) take {self.time:.3g} s")


#: Grid points per bounded state over which :func:`_turning_time` looks for the largest rate.
_TURN_GRID = 201


def _turning_time(model) -> _Turn | None:
    """The slowest two quarter turns (pi, an S-shaped shunt) that bounded states impose on a
    driftless model: ``pi / max |G_ij(q)|`` over the ranges of the bounded states ``G_ij`` depends
    on, the other states at the setpoint, for every field component that vanishes at the setpoint
    (a direction the vehicle turns into only through a bounded state, as a car's heading through
    its steering).  ``None`` where no such component exists.  A car of wheelbase 2.5 m steering
    ``abs(phi) <= 0.5`` turns its heading at 0.218 rad/s at most, and its two quarter turns take
    14.4 s: with the 6 s of its degree it stood still 1.06 m from the setpoint."""
    G = getattr(model, "G", None)
    at = _fields_at_setpoint(model)
    if G is None or at is None or not model.state_bounds:
        return None
    bounded = {sym: interval for sym, interval in model.state_bounds}
    setpoint = dict(zip(model.states, model.setpoint))
    speeds = _unit_speeds(at, model)
    slowest = None
    for i, j in ((i, j) for i in range(G.rows) for j in range(G.cols)):
        entry = model.numeric(G[i, j])
        limiting = sorted((s for s in entry.free_symbols if s in bounded), key=lambda s: s.name)
        if at[i, j] != 0 or not limiting:
            continue
        ranges = [(float(model.numeric(bounded[s].start)), float(model.numeric(bounded[s].end))) for s in limiting]
        if not all(map(math.isfinite, (v for r in ranges for v in r))):
            continue
        points = max(3, round(_TURN_GRID ** (1 / len(limiting))))
        grid = np.meshgrid(*(np.linspace(lo, hi, points) for lo, hi in ranges))
        rate_of = sp.lambdify(limiting, entry.subs({s: v for s, v in setpoint.items() if s not in bounded}), "numpy")
        with np.errstate(all="ignore"):
            rates = np.abs(np.broadcast_to(np.asarray(rate_of(*grid), float), grid[0].shape))
        rate = float(np.nanmax(rates)) * float(speeds[j]) if np.isfinite(rates).any() else 0.0
        if rate > 0 and math.isfinite(rate) and (slowest is None or math.pi / rate > slowest.time):
            slowest = _Turn(math.pi / rate, model.states[i].name, rate, tuple(s.name for s in limiting))
    return slowest


def _weights(analysis) -> tuple[sp.Rational, ...]:
    ext = getattr(analysis, "extension", None)
    hp = ext.homogeneity if ext is not None else analysis.homogeneity
    return tuple(sp.Rational(x) for x in (*hp.r, *hp.s))


def propose_settings(analysis, settings: DesignSettings, *, compiler: bool = False) -> DesignSettings:
    """``settings`` with a proposal for every setting still at its default (origin
    ``proposed``, with the reason); stated settings are kept as they are.  ``compiler``: a
    C compiler is available (``jit`` is proposed from :data:`COMPILED` on only then).
    Values an earlier proposal made are proposed again (:meth:`~designer.settings.DesignSettings.without_proposals`)."""
    settings = settings.without_proposals()
    stated = settings.stated()
    changes: dict[str, tuple[Any, str]] = {}
    k = depth(analysis)
    # what k is, in the reasons: a model with drift has no degree of nonholonomy
    drift = getattr(analysis, "lie_algebra", None) is None
    depth_name = "largest homogeneity weight" if drift else "degree of nonholonomy"
    weights = _weights(analysis)

    if "d" not in stated and "d_rule" not in stated and k >= DEEP:
        d_lcm = cost_degree(weights, "lcm")
        d = 2 * max(weights)
        if d < d_lcm:
            changes["d"] = (
                d,
                f"2 lcm(r, s) = {d_lcm} spans too many orders of magnitude for floating point near the setpoint; "
                f"2 max(r, s) = {d} keeps every exponent d/r_i >= 2",
            )
    speeds = _speed_sizes(analysis)
    if (k >= SIZED or speeds is not None) and not {"cost_weights", "sizes"} & set(stated):
        ext = getattr(analysis, "extension", None)
        hp = ext.homogeneity if ext is not None else analysis.homogeneity
        n_kin = len(analysis.coordinates.symbols) if ext is not None else len(hp.states)
        r_states = list(hp.r)[:n_kin]
        scale = [sp.Integer(1)] * n_kin
        a = SIZE_SCALE if k >= SIZED else sp.Integer(1)
        moving = "velocities and inputs 1" if speeds is None else (
            f"{speeds.text()}: the speed of each input at which its vector field moves every coordinate it moves "
            "at the setpoint at unit rate or faster"
            + (", and the input that reaches it in a second (over the gain D_j)" if speeds.inputs != speeds.velocities
               else ""))
        states = f"states of weight r_i get the size {a}^r_i" if k >= SIZED else "states 1"
        why = f"{states}, {moving}: moving is cheap against being away ({depth_name} {k})"
        d = changes["d"][0] if "d" in changes else (settings.analysis.d or cost_degree(weights, settings.analysis.d_rule))
        vehicle = _vehicle_scale(analysis, int(d)) if DEEP <= k < BALANCED and ext is not None else None
        if vehicle is not None:
            scale = vehicle
            why = (f"states of weight r_i get the size c_i {a}^r_i, c_i the pure displacement of z_i over that of the "
                   f"same approximation with unit coefficients (c = {', '.join(f'{float(c):.2g}' for c in scale)}): "
                   f"this vehicle's manoeuvres move its deep coordinates less than a chained form's, and undoing an "
                   f"offset then costs what keeping it costs; {moving} ({depth_name} {k})")
        if k >= BALANCED and ext is not None:
            scale, estimated = _displacement_scale(analysis, int(d))
            why = (f"states of weight r_i get the size kappa_i {SIZE_SCALE}^r_i, kappa_i the pure displacement of z_i "
                   f"by a manoeuvre of unit speed and duration ({_kappa_text(scale, estimated)}): undoing an offset then costs "
                   f"what keeping it costs; {moving} ({depth_name} {k})")
        sizes = [c * a ** sp.Rational(r) for c, r in zip(scale, r_states)]
        extra = len(hp.r) - n_kin + len(hp.s)
        sizes += [1] * extra if speeds is None else list(speeds.velocities) + list(speeds.inputs)
        changes["sizes"] = (tuple(sizes), why)
    if "objective_scale" not in stated:
        changes["objective_scale"] = ("value", "the value falls by many orders of magnitude along a run: each solve "
                                               "is scaled by the cost of its initial guess")
        if "mu_strategy" not in stated:
            changes["mu_strategy"] = ("adaptive", "with the scaled objective, Ipopt's adaptive barrier update")
        if "warm_start" not in stated and k >= BALANCED:
            # no warm_mu_init: Ipopt's adaptive update starts from the complementarity of the
            # shifted solution, which is already small (mu_init is read by the monotone one only)
            changes["warm_start"] = ("primal-dual", "the previous plan and its multipliers shifted by one interval: "
                                                    "7 to 9 Ipopt iterations per step instead of 50 to 230 (the car "
                                                    "with two trailers)")
        elif "warm_start" not in stated:
            changes["warm_start"] = ("primal", "the previous plan shifted by one interval")
    if "solver_options" not in stated and settings.controller.solver == "ipopt":
        options = dict(IPOPT_ACCEPTABLE)
        why = ("Ipopt's own 'acceptable' termination: near the setpoint, at the solver's accuracy, the solves end "
               "there instead of failing on the iteration limit (the paper's car uses it too)")
        if k >= BALANCED:
            options["acceptable_iter"] = DEEP_ACCEPTABLE_ITER
            why += (f"; after {DEEP_ACCEPTABLE_ITER} acceptable iterations instead of 15, since a warm-started solve "
                    "is acceptable from its first iterations")
        changes["solver_options"] = (options, why)
    if "max_iterations" not in stated:
        changes["max_iterations"] = (MAX_ITERATIONS, "solves near the setpoint, at the floating-point floor of the cost, "
                                                     "fail on any iteration limit, and a higher one only costs time")
    # a stated limit holds for the cold solves too (the paper's vehicles state theirs)
    if "cold_max_iterations" not in stated and "max_iterations" not in stated:
        changes["cold_max_iterations"] = (COLD_MAX_ITERATIONS, "the first solve has no plan to fall back on, and a "
                                                               "restart's guess starts far from an optimum")
    T_degree = _by_depth(HORIZON_TIME, k)
    N = int(_by_depth(INTERVALS, k))
    dt = T_degree / N
    T, horizon_why = T_degree, f" for a {depth_name} of {k}"
    if drift:  # the same dt, more intervals
        T_degree, N = DRIFT_HORIZON * T_degree, int(DRIFT_HORIZON * N)
        T, horizon_why = T_degree, (f"{horizon_why}, {DRIFT_HORIZON:g} times a driftless model's, since a vehicle "
                                    "with drift coasts (with half of it a trial's 3-DOF vessel's value rose at 29 steps)")
    turn = _turning_time(analysis.model)
    if turn is not None and turn.time > T_degree:
        # the sampling time of the degree, more intervals: a longer dt let the long car's
        # steering rate bound shrink with it, and it stood still as short as with 6 s
        N = math.ceil(turn.time / dt - 1e-9)
        T = N * dt
        horizon_why = f", longer than the {T_degree:g} s of a {depth_name} of {k}: {turn.text()}"
    if "horizon" not in stated and "dt" not in stated:
        changes["dt"] = (dt, f"T / N for the proposed horizon time T = {T:g} s")
        changes["horizon"] = (N, f"T = N dt = {T:g} s{horizon_why}")
    elif "horizon" not in stated:
        dt = settings.controller.dt
        N = max(1, int(round(T / dt)))
        changes["horizon"] = (N, f"T = N dt = {N * dt:g} s{horizon_why}")
    elif "dt" not in stated:
        N = settings.controller.horizon
        dt = min(T / N, MAX_SAMPLING_TIME)
        why = f"T / N for the proposed horizon time T = {T:g} s"
        if dt < T / N:
            why = f"{MAX_SAMPLING_TIME:g} s at most (T / N = {T / N:g} s would step over the manoeuvres)"
        changes["dt"] = (dt, why)
    if "state_bounds" not in stated and _speeds_bounded(analysis):
        bounds = _speed_bounds(analysis, changes["dt"][0] if "dt" in changes else settings.controller.dt)
        if bounds:
            changes["state_bounds"] = (
                bounds,
                "speeds of at most one unit (a metre, a radian) per sampling interval"
                + (", and a quarter of a bounded state's range" if analysis.control_model.state_bounds else "")
                + f" ({_speed_text(bounds)}): "
                + ("the plant then follows the RK4 prediction between samples, where the bounds are not enforced"
                   if k >= BALANCED else
                   "unbounded, a first plan can race into a point where the vehicle then stands still for good "
                   "(a robot with an off-axle trailer: 20 m/s from rest)"),
            )
    if "fallbacks" not in stated:
        changes["fallbacks"] = (
            True,
            "each solve, valued by its inputs rolled out, against the shifted plan, a failed solve's iterate and "
            "standing still, the lowest applied: the value of the plan applied cannot rise above the shifted "
            "plan's, and near the setpoint solves end on the iteration limit above standing still",
        )
    if "restarts" not in stated and k >= RESTARTED:
        changes["restarts"] = (
            RESTARTS,
            f"a step whose value does not fall (relaxed dynamic programming) also solves {RESTARTS} manoeuvre "
            "guesses: the warm start alone stays in local optima short of the setpoint at this degree",
        )
    if "terminal_rest" not in stated and k >= RESTING and _brakes(analysis):
        changes["terminal_rest"] = (
            True,
            "every plan ends with the speeds at 0 (v(T) = 0, a terminal constraint beyond (6)): the shifted plan, "
            "held at rest over its new last interval, then costs V - l_0 + dt l(x_N, 0), where a plan ending in "
            "motion moves the deepest coordinates, whose weights are the largest",
        )
    coarse: dict[str, float] = {}
    if k >= COARSE:
        from .control._tolerances import default_tolerances

        # the defaults by kind with lengths coarsened, and with them the speeds that move them
        coarse = dict(default_tolerances(analysis.control_model, length=COARSE_TOLERANCE))
    if "state_tolerances" not in stated and coarse:
        changes["state_tolerances"] = (
            coarse,
            f"{COARSE_TOLERANCE:g} on lengths and velocities, 1 degree on angles (1 degree per second on their rates), "
            f"at a {depth_name} of {k}: "
            "the position converges like a high root of the value, and 1 mm would take runs many times longer "
            "(state --state-tolerances for a finer test)",
        )
    if "jit" not in stated and k >= COMPILED:
        if settings.controller.integrator != "rk4":  # jit compiles the RK4 map: a stated integrator wins
            changes["jit"] = (False, f"the integrator {settings.controller.integrator!r} is stated, and only the RK4 "
                                     "interval map is compiled")
        elif compiler:
            changes["jit"] = (True, "the interval map and its derivatives compiled to C (gcc): each solve takes a fifth "
                                    "to a twentieth of its time without")
        else:
            changes["jit"] = (False, "no C compiler on PATH; with gcc installed the interval map would be compiled, "
                                     "and each solve take a fifth to a twentieth of its time")
    if "variable_scaling" not in stated and k >= SCALED:
        changes["variable_scaling"] = (
            "dilation",
            "each state and input divided by its size at the measured state's level of the cost (eps_i rho^r_i, "
            "the dilation): near the setpoint the deepest coordinates otherwise fall below the solver's absolute "
            "tolerances, and its solves end on the iteration limit",
        )
    if "input_bounds" not in stated:
        # proposed as none, with the reason: a bound the actuator does not have lengthens the
        # horizon needed, and one it has is the user's to state
        changes["input_bounds"] = ((), "none: the designer invents no actuator limits (bounds lengthen the horizon "
                                       "a loop needs); state the real ones in [controller] input_bounds or --bounds")
    if "plant_tolerance" not in stated and k >= DEEP:
        changes["plant_tolerance"] = (
            DEEP_PLANT_TOLERANCE,
            f"after settling at a {depth_name} of {k} the deepest coordinates are far below the default "
            f"{PLANT_TOLERANCE:g}, where the plant's integration error, not the controller, would move the value",
        )
    if "duration" not in stated:
        top = max(RUN_TIME)
        duration = RUN_TIME[k] if k in RUN_TIME else RUN_TIME[top] * k / top
        why = f"long enough to settle at a {depth_name} of {k}"
        if drift:  # its velocities are states of the model, and it coasts
            duration *= DRIFT_RUN_TIME
            why += f", {DRIFT_RUN_TIME:g} times that of a driftless model: vehicles with drift settle later"
        if T > T_degree:
            duration *= T / T_degree
            why += f", as many horizons of {T:g} s as of its {T_degree:g} s"
        changes["duration"] = (duration, why)
    out = settings
    for name, (value, why) in changes.items():
        out = out.with_changes({name: value}, origin="proposed", why=why)
    if "state_tolerances" in stated and coarse:
        # a stated tolerance replaces the proposed one of its state only (--state-tolerances
        # 'x=0.001' on a car with two trailers leaves its speeds at the proposed 1 cm/s)
        named = dict(settings.closed_loop.state_tolerances)
        kept = {name: tol for name, tol in coarse.items() if name not in named}
        if kept:
            said = stated["state_tolerances"]
            why = (f"{said.why}; " if said.why else "") + (
                f"the states not named keep the proposed {COARSE_TOLERANCE:g} on lengths and velocities, "
                f"1 degree on angles ({depth_name} {k})")
            out = out.with_changes({"state_tolerances": {**kept, **named}}, origin=said.origin, why=why)
    return out
