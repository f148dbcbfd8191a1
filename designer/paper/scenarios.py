"""The paper's Section 5 parking experiments, on top of the one design path.

The vehicles and their settings are data: the library's model files ``diffdrive.toml``,
``car.toml`` and ``boat.toml`` state the paper's sampling time, horizon, bounds, cost
weights, start and duration in their ``[cost]``, ``[controller]`` and ``[closed_loop]``
sections, and in a ``[paper]`` section what the paper's own run does differently from the
design of the same model (the car: the design is solved faster and runs until every state
has parked, the paper's run keeps its solver and its 150 s).  A :class:`Scenario` adds only
what the paper *reports*: the homogeneity parameters it states, the cost weights it uses and
the time of first sub-millimetre, sub-degree accuracy.  :func:`run_scenario` designs the
controller with :func:`designer.design` and runs the closed loop.

>>> SCENARIOS["diffdrive"].paper_time
26.51
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Mapping

import sympy as sp

from .._design import design
from ..errors import SettingsError
from ..model import Model, load_model
from ..settings import design_settings
from ..symbolic.stage_cost import stage_cost

__all__ = ["CAR_FAST", "SCENARIOS", "Scenario", "format_row", "run_scenario"]


@dataclass(frozen=True)
class Scenario:
    """One parking experiment of the paper's Section 5.

    Attributes
    ----------
    name: the library model (its file holds the paper's settings).
    label: name used in plots.
    r, s: the paper's homogeneity parameters of the controlled system.
    cost_weights: the paper's cost weights (states then inputs), ``None`` for all ones.
    paper_time: the paper's first time of sub-mm, sub-degree accuracy, seconds.
    time_tolerance: relative difference to ``paper_time`` accepted as a reproduction.
    """

    name: str
    label: str
    r: tuple[int, ...]
    s: tuple[int, ...]
    cost_weights: tuple[object, ...] | None
    paper_time: float
    time_tolerance: float

    def paper_cost(self, model: Model) -> sp.Expr:
        """The paper's stage cost in the control model's own states (privileged for these vehicles)."""
        return stage_cost(self.r, self.s, model.states, model.inputs, cost_weights=self.cost_weights).in_states


SCENARIOS: dict[str, Scenario] = {
    "diffdrive": Scenario("diffdrive", "differential drive", (1, 2, 1, 1, 1), (1, 1), None, 26.51, 0.01),
    "boat": Scenario("boat", "boat", (1, 2, 1, 1, 2, 1), (1, 1), None, 34.06, 0.01),
    "car": Scenario(
        "car",
        "car",
        (1, 3, 2, 1, 1, 1),
        (1, 1),
        (10**12, 10**6, 10**6, 1, 1, 1, sp.Rational(1, 100), sp.Rational(1, 100)),
        125.72,
        0.02,
    ),
}

CAR_FAST: Mapping[str, Any] = {
    "warm_start": "primal-dual",
    "tolerance": 1e-10,
    "solver_options": (),
}
"""Changes to the car's paper settings (its file's ``[paper]`` section): tight "acceptable"
levels and a primal-dual warm start (Ipopt's adaptive barrier update then starts from the
small complementarity of the shifted solution; a ``warm_mu_init`` would have no effect with
it), about 6 Ipopt iterations per step instead of 49, but the car parks at 136.10 s instead
of the paper's 125.72 s (+8.3 %, measured 2026-12-17; docs/paper-results.md).  The car's
design (``designer design car``) adds the dilation's scaling to these and runs until every
state has settled."""


def run_scenario(
    scenario: Scenario | str,
    *,
    duration: float | None = None,
    progress: bool = True,
    stop_at_accuracy: bool = False,
    **setting_changes: object,
) -> dict[str, object]:
    """Run one scenario and return its numbers (and the closed loop under ``"result"``).

    Parameters
    ----------
    scenario: a :class:`Scenario` or the name of one in :data:`SCENARIOS`.
    duration: simulated seconds (default the model file's).
    progress: show a progress bar.
    stop_at_accuracy: stop once the paper's accuracy is reached.
    setting_changes: settings to change (e.g. ``solver="fatrop"``, or ``**CAR_FAST``).
    """
    if isinstance(scenario, str):
        if scenario not in SCENARIOS:
            raise SettingsError(f"unknown scenario {scenario!r}; the paper's are {', '.join(SCENARIOS)}.")
        scenario = SCENARIOS[scenario]
    changes = dict(setting_changes)
    if duration is not None:
        changes["duration"] = duration
    changes.setdefault("certify", False)  # the paper's figures need no certificate
    start = time.perf_counter()
    model = load_model(scenario.name)
    d = design(model, design_settings(model, changes, paper=True))
    control = d.control_model
    info = {
        "cost_matches_paper": sp.expand(d.cost - scenario.paper_cost(control)) == 0,
        "cost": str(d.cost),
    }
    d.controller  # built before the clock of the closed loop starts
    build = time.perf_counter() - start
    res = d.simulate(
        progress=progress,
        stop_at_accuracy=stop_at_accuracy,
        metadata={"scenario": scenario.name, "model": scenario.label, **info},
    )
    summary = res.summary()
    rise, rise_step = res.value_increase()
    t = res.first_accuracy_time
    rel = None if t is None else (t - scenario.paper_time) / scenario.paper_time
    s = d.settings.controller
    return {
        "vehicle": scenario.name,
        "first_accuracy_time": t,
        "paper_time": scenario.paper_time,
        "relative_difference": rel,
        "within_tolerance": rel is not None and abs(rel) <= scenario.time_tolerance,
        "time_tolerance": scenario.time_tolerance,
        "settling_time": res.settling_time,
        "final_value": summary["final_value"],
        "initial_value": float(res.V[0]) if res.V.size else None,
        "value_increase_max": rise,
        "value_increase_time": None if rise_step is None else float(res.t[rise_step + 1]),
        "value_falls": res.value_falls,
        "wall_time": res.wall_time + build,
        "build_time": build,
        "solve_time_median": summary["solve_time_median"],
        "solve_time_max": summary["solve_time_max"],
        "first_solve_time": summary["first_solve_time"],
        "step_time_max": summary["step_time_max"],
        "steps_over_dt": summary["steps_over_dt"],
        "dt": s.dt,
        "iterations_median": summary["iterations_median"],
        "iterations_max": summary["iterations_max"],
        "failed_steps": summary["failed_steps"],
        "steps": summary["steps"],
        "interrupted": res.interrupted,
        "solver": s.solver,
        "settings": {"dt": s.dt, "horizon": s.horizon, "integrator": s.integrator, "steps": s.steps,
                     "tolerance": s.tolerance, "warm_start": s.warm_start, "mu_strategy": s.mu_strategy,
                     "objective_scale": s.objective_scale, "expand": s.expanded, "jit": s.jit,
                     "time_limit": s.time_limit},
        **info,
        "result": res,
    }


def format_row(out: Mapping[str, object]) -> str:
    """One human-readable line per vehicle (used by ``designer paper``)."""
    t = out["first_accuracy_time"]
    rel = out["relative_difference"]
    t_txt = "not reached" if t is None else f"{t:8.2f} s"
    rel_txt = "no time" if rel is None else f"{100 * rel:+6.2f} %"
    ok = "ok" if out["within_tolerance"] else "OFF"
    rise = out.get("value_increase_max")
    rise_txt = "n/a" if rise is None else f"{rise:+.1e} V(0)"
    return (
        f"{out['vehicle']:<10} first sub-mm/sub-deg {t_txt} (paper {out['paper_time']:.2f} s, {rel_txt}, {ok})  "
        f"final V {out['final_value']:.2e}  wall {out['wall_time']:7.1f} s  "
        f"solve median {1e3 * out['solve_time_median']:7.1f} ms max {1e3 * out['solve_time_max']:7.1f} ms  "
        f"failed {out['failed_steps']}  largest rise of V {rise_txt}"
    )
