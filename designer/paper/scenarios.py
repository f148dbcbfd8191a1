"""The paper's Section 5 parking scenarios as data, and a function to run one.

Each :class:`Scenario` records what the paper states (theory note, Section 10):
vehicle, sampling time, horizon, input bounds, extra state bounds, the cost
weights, and the reported time of first sub-millimetre, sub-degree accuracy.
:func:`run_scenario` designs the controller through the library pipeline
(``load_model`` -> ``analyze`` -> ``build_controller``), simulates the parking
manoeuvre from ``x = -1.5 m, y = 0.75 m`` and returns the numbers to compare.

>>> SCENARIOS["diffdrive"].paper_time
26.51
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Mapping

import sympy as sp

from ..control.controller import ControllerSettings, build_controller
from ..errors import SettingsError
from ..model._model import Model
from ..control.simulation import DEFAULT_ACCURACY, SimulationResult, simulate

__all__ = ["Scenario", "SCENARIOS", "control_problem", "default_start", "run_scenario", "value_increase", "format_row"]

#: Largest rise of the value function between two steps, relative to V(0), still read as falling.
VALUE_RISE_TOLERANCE = 1e-9

PAPER_START: tuple[tuple[str, float], ...] = (("x", -1.5), ("y", 0.75))


def default_start(model: Model) -> dict[str, float]:
    """The paper's start pose ``x = -1.5 m, y = 0.75 m`` in the model's own names.

    The planar position is ``(x, y)`` for the library's vehicles and ``(x1, x2)`` for
    models written in numbered states (the boat (16)); every other state starts at 0.
    An empty dict means the model has neither pair.

    >>> from designer.model._loading import load_model
    >>> default_start(load_model("diffdrive"))
    {'x': -1.5, 'y': 0.75}
    """
    names = {s.name for s in model.states}
    for a, b in (("x", "y"), ("x1", "x2")):
        if a in names and b in names:
            return {a: PAPER_START[0][1], b: PAPER_START[1][1]}
    return {}


@dataclass(frozen=True)
class Scenario:
    """One parking experiment of the paper's Section 5.

    Attributes
    ----------
    name: short name (``diffdrive``, ``car``, ``boat``), also the library model.
    label: name used in plots.
    r, s: the paper's homogeneity parameters of the controlled system.
    weights: the paper's cost weights (states then inputs), ``None`` for all ones.
    settings: the controller settings the paper states (dt, N, bounds) plus the
        numerical choices of this reproduction.
    duration: simulated time, seconds.
    paper_time: the paper's first time of sub-mm, sub-degree accuracy, seconds.
    tolerance: relative difference to ``paper_time`` accepted as a reproduction.
    start: start state by name in the control model's own states (others 0): ``x, y``
        for the differential drive and the car, ``x1, x2`` for the boat.
    accuracy: watched states and tolerances, in the same names (1 mm on the position,
        1 degree on the heading).
    """

    name: str
    label: str
    r: tuple[int, ...]
    s: tuple[int, ...]
    weights: tuple[object, ...] | None
    settings: ControllerSettings
    duration: float
    paper_time: float
    tolerance: float
    start: tuple[tuple[str, float], ...] = PAPER_START
    accuracy: tuple[tuple[str, float], ...] = DEFAULT_ACCURACY

    def paper_cost(self, model: Model) -> sp.Expr:
        """The paper's stage cost in the control model's own states (privileged for these vehicles)."""
        from ..symbolic.stage_cost import stage_cost

        return stage_cost(self.r, self.s, model.states, model.inputs, cost_weights=self.weights).in_states


IPOPT_ACCEPTABLE_DEFAULTS = {
    "acceptable_tol": 1e-6,
    "acceptable_iter": 15,
    "acceptable_dual_inf_tol": 1e10,
    "acceptable_constr_viol_tol": 1e-2,
    "acceptable_compl_inf_tol": 1e-2,
}
"""Ipopt's own defaults of its "acceptable" termination (which the controller tightens)."""

SCENARIOS: dict[str, Scenario] = {
    "diffdrive": Scenario(
        name="diffdrive",
        label="differential drive",
        r=(1, 2, 1, 1, 1),
        s=(1, 1),
        weights=None,
        settings=ControllerSettings(dt=0.1, horizon=60, input_bounds={"u1": 0.2, "u2": "pi/5"}, warm_start="primal"),
        duration=40.0,
        paper_time=26.51,
        tolerance=0.01,
    ),
    "boat": Scenario(
        name="boat",
        label="boat",
        r=(1, 2, 1, 1, 2, 1),
        s=(1, 1),
        weights=None,
        settings=ControllerSettings(dt=0.1, horizon=240, input_bounds={"u1": 1.5, "u2": 0.5}, warm_start="primal", jit=True),
        duration=50.0,
        paper_time=34.06,
        tolerance=0.01,
        # the boat's states are positions x1, x2, heading x3 and their rates x4, x5, x6
        start=(("x1", -1.5), ("x2", 0.75)),
        accuracy=(("x1", 1e-3), ("x2", 1e-3), ("x3", math.pi / 180)),
    ),
    "car": Scenario(
        name="car",
        label="car",
        r=(1, 3, 2, 1, 1, 1),
        s=(1, 1),
        weights=(10**12, 10**6, 10**6, 1, 1, 1, sp.Rational(1, 100), sp.Rational(1, 100)),
        # The scaled 12th-power cost spans 30 orders of magnitude along the run: the
        # objective is scaled by the cost of each initial guess and the interval map is
        # compiled (exact Hessians at machine-code speed).  As in the paper, Ipopt runs
        # at tolerance 1e-13 from the shifted primal solution and keeps its own default
        # "acceptable" termination (most of the car's solves end there); the tighter
        # acceptable levels and the primal-dual warm start of CAR_FAST are 3 times
        # faster but park 13 % later (docs/paper-results.md).
        settings=ControllerSettings(
            dt=0.25,
            horizon=400,
            input_bounds={"u1": 5, "u2": 2.5},
            state_bounds={"phi": "pi/3"},
            warm_start="primal",
            mu_strategy="adaptive",
            objective_scale="value",
            tolerance=1e-13,
            max_iterations=500,
            jit=True,
            solver_options=IPOPT_ACCEPTABLE_DEFAULTS,
        ),
        duration=150.0,
        paper_time=125.72,
        tolerance=0.02,
    ),
}

CAR_FAST = replace(
    SCENARIOS["car"].settings, warm_start="primal-dual", warm_mu_init=1e-9, tolerance=1e-10, solver_options=()
)
"""The car with tight "acceptable" levels and a primal-dual warm start at a small barrier
parameter: about 6 Ipopt iterations per step instead of 50, 3 times faster, but the car
parks at 142 s instead of the paper's 125.72 s (docs/paper-results.md)."""


def control_problem(scenario: Scenario) -> tuple[Model, sp.Expr, dict[str, object]]:
    """The model to control and its stage cost (7), from the library pipeline.

    The vehicle is loaded from the model library and analysed
    (:func:`designer.analysis.analyze` with the scenario's weights); the controlled
    system is the analysis's control model (the second-order extension (5) for the
    differential drive and the car, the boat's own model (16)) and the cost is the
    analysis's cost (7) written in that model's states.

    Returns
    -------
    model, cost, info
        ``info["cost_matches_paper"]`` says whether the pipeline's cost equals the
        paper's (theory note, Section 8); ``info["cost"]`` is the cost as text.
    """
    from ..analysis import AnalysisSettings, analyze
    from ..model._loading import load_model

    analysis = analyze(load_model(scenario.name), AnalysisSettings(cost_weights=scenario.weights))
    control, cost = analysis.control_model, analysis.control_cost.in_states
    info: dict[str, object] = {
        "cost_matches_paper": sp.expand(cost - scenario.paper_cost(control)) == 0,
        "cost": str(cost),
    }
    return control, cost, info


def value_increase(V: "np.ndarray") -> tuple[float | None, int | None]:
    """The largest one-step rise of the value function, relative to ``V(0)``.

    Figure 1 of the paper shows the optimal value of (6) falling along the closed
    loop until it reaches the order of the solver's accuracy; the reproduction
    accepts no rise ``V(t_{k+1}) - V(t_k)`` above ``1e-9 V(0)`` anywhere in the run
    (a rise below that is round-off at the level the value has fallen to).

    Returns
    -------
    rise, k
        ``max_k (V[k+1] - V[k]) / V[0]`` (negative when the value falls at every
        step) and the step ``k`` where it occurs; ``(None, None)`` for fewer than
        two values.

    Examples
    --------
    >>> import numpy as np
    >>> value_increase(np.array([4.0, 2.0, 2.5, 1.0]))
    (0.125, 1)
    """
    import numpy as np

    V = np.asarray(V, dtype=float)
    if V.size < 2:
        return None, None
    rise = np.diff(V) / V[0]
    k = int(np.argmax(rise))
    return float(rise[k]), k


def run_scenario(
    scenario: Scenario | str,
    *,
    duration: float | None = None,
    settings: ControllerSettings | None = None,
    progress: bool = True,
    stop_at_accuracy: bool = False,
    **setting_changes: object,
) -> dict[str, object]:
    """Run one scenario and return its numbers (and the :class:`SimulationResult` under ``"result"``).

    Parameters
    ----------
    scenario: a :class:`Scenario` or the name of one in :data:`SCENARIOS`.
    duration: simulated seconds (default the scenario's).
    settings: controller settings replacing the scenario's.
    progress: show a progress bar.
    stop_at_accuracy: stop once the accuracy is reached.
    setting_changes: fields of the settings to change (e.g. ``solver="fatrop"``).
    """
    if isinstance(scenario, str):
        if scenario not in SCENARIOS:
            raise SettingsError(f"unknown scenario {scenario!r}; the paper's are {', '.join(SCENARIOS)}.")
        scenario = SCENARIOS[scenario]
    s = settings if settings is not None else scenario.settings
    if setting_changes:
        s = replace(s, **setting_changes)
    start = time.perf_counter()
    model, cost, info = control_problem(scenario)
    controller = build_controller(model, cost, s)
    build = time.perf_counter() - start
    res: SimulationResult = simulate(
        controller,
        dict(scenario.start),
        duration if duration is not None else scenario.duration,
        accuracy=dict(scenario.accuracy),
        progress=progress,
        stop_at_accuracy=stop_at_accuracy,
        metadata={"scenario": scenario.name, "model": scenario.label, **info},
    )
    summary = res.summary()
    rise, rise_step = value_increase(res.V)
    t = res.first_accuracy_time
    rel = None if t is None else (t - scenario.paper_time) / scenario.paper_time
    return {
        "vehicle": scenario.name,
        "first_accuracy_time": t,
        "paper_time": scenario.paper_time,
        "relative_difference": rel,
        "within_tolerance": rel is not None and abs(rel) <= scenario.tolerance,
        "tolerance": scenario.tolerance,
        "final_value": summary["final_value"],
        "initial_value": float(res.V[0]) if res.V.size else None,
        "value_increase_max": rise,
        "value_increase_time": None if rise_step is None else float(res.t[rise_step + 1]),
        "value_falls": rise is not None and rise <= VALUE_RISE_TOLERANCE,
        "wall_time": res.wall_time + build,
        "build_time": build,
        "solve_time_median": summary["solve_time_median"],
        "solve_time_max": summary["solve_time_max"],
        "iterations_median": summary["iterations_median"],
        "iterations_max": summary["iterations_max"],
        "failed_steps": summary["failed_steps"],
        "steps": summary["steps"],
        "interrupted": res.interrupted,
        "solver": s.solver,
        "settings": {"dt": s.dt, "horizon": s.horizon, "integrator": s.integrator, "steps": s.steps,
                     "tolerance": s.tolerance, "warm_start": s.warm_start, "mu_strategy": s.mu_strategy,
                     "objective_scale": s.objective_scale, "expand": s.expanded, "jit": s.jit},
        **info,
        "result": res,
    }


def format_row(out: Mapping[str, object]) -> str:
    """One human-readable line per vehicle (used by ``designer paper``)."""
    t = out["first_accuracy_time"]
    rel = out["relative_difference"]
    t_txt = "not reached" if t is None else f"{t:8.2f} s"
    rel_txt = "" if rel is None else f"{100 * rel:+6.2f} %"
    ok = "ok" if out["within_tolerance"] else "OFF"
    rise = out.get("value_increase_max")
    rise_txt = "n/a" if rise is None else f"{rise:+.1e} V(0)"
    return (
        f"{out['vehicle']:<10} first sub-mm/sub-deg {t_txt} (paper {out['paper_time']:.2f} s, {rel_txt}, {ok})  "
        f"final V {out['final_value']:.2e}  wall {out['wall_time']:7.1f} s  "
        f"solve median {1e3 * out['solve_time_median']:7.1f} ms max {1e3 * out['solve_time_max']:7.1f} ms  "
        f"failed {out['failed_steps']}  largest rise of V {rise_txt}"
    )

