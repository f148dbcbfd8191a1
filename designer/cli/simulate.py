"""``designer simulate MODEL``: closed-loop parking manoeuvre with the designed MPC."""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace

from ..errors import SettingsError
from .analyze import parse_assignments


def add_controller_arguments(p: argparse.ArgumentParser) -> None:
    """Options shared by ``simulate`` and ``controller``: how (6) is discretised and solved."""
    from ..control.controller import INTEGRATORS, SOLVERS, WARM_STARTS

    g = p.add_argument_group("controller (defaults: the paper's values for diffdrive, car, boat)")
    g.add_argument("--dt", type=float, default=None, help="sampling time in s")
    g.add_argument("--horizon", type=int, default=None, help="number of intervals N")
    g.add_argument("--bounds", default=None, help="input bounds, e.g. 'u1=0.2,u2=pi/5' (|u| <= b) or 'u1=-1:2'")
    g.add_argument("--state-bounds", default=None, help="state bounds, e.g. 'phi=pi/3'")
    g.add_argument("--solver", choices=SOLVERS, default=None, help="NLP solver (default ipopt)")
    g.add_argument("--integrator", choices=INTEGRATORS, default=None, help="integrator over one interval (default rk4)")
    g.add_argument("--warm-start", choices=WARM_STARTS, default=None, help="initial guess after the first solve")
    g.add_argument("--tolerance", type=float, default=None, help="solver tolerance (default 1e-13)")
    g.add_argument("--jit", action="store_true", default=None,
                   help="compile the interval map and its derivatives to C (needs a C compiler)")


def _bounds(text: str | None, what: str) -> dict[str, object]:
    out: dict[str, object] = {}
    for name, value in parse_assignments(text, what).items():
        out[name] = tuple(value.split(":", 1)) if ":" in value else value
    return out


def control_setup(args: argparse.Namespace):
    """``(model, cost, settings, scenario_or_None)`` from MODEL and the controller options."""
    from ..control.controller import ControllerSettings
    from ..paper.scenarios import SCENARIOS, control_problem

    scenario = SCENARIOS.get(args.model)
    if scenario is not None:
        model, cost, _ = control_problem(scenario)
        settings = scenario.settings
    else:
        from ..analysis import analyze
        from ..model._loading import load_model

        analysis = analyze(load_model(args.model))
        model, cost = analysis.control_model, analysis.control_cost.in_states
        settings = ControllerSettings()
    return model, cost, replace(settings, **controller_changes(args)), scenario


def controller_changes(args: argparse.Namespace) -> dict[str, object]:
    """The :class:`ControllerSettings` fields given on the command line."""
    changes: dict[str, object] = {}
    for field in ("dt", "horizon", "solver", "integrator", "warm_start", "tolerance", "jit"):
        value = getattr(args, field, None)
        if value is not None:
            changes[field] = value
    if args.bounds is not None:
        changes["input_bounds"] = _bounds(args.bounds, "--bounds")
    if args.state_bounds is not None:
        changes["state_bounds"] = _bounds(args.state_bounds, "--state-bounds")
    return changes


def add_parser(sub) -> None:
    p = sub.add_parser(
        "simulate",
        help="simulate the closed loop of the designed MPC",
        description="Design the controller for MODEL (library name or TOML file), simulate the parking "
        "manoeuvre and print the first time of sub-mm, sub-degree accuracy, the final value and solver times.",
    )
    p.add_argument("model", metavar="MODEL", help="library name or path to a .toml model file")
    p.add_argument("--duration", type=float, default=None, help="simulated time in s (default 40, or the paper's run)")
    p.add_argument("--start", default=None, help="start state, e.g. 'x=-1.5,y=0.75' (default; others 0)")
    p.add_argument("--out", default=None, metavar="DIR", help="write result.npz/.csv and PNG plots to DIR")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_controller_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from ..control.controller import build_controller
    from ..model._parsing import parse_number
    from ..control.simulation import simulate

    model, cost, settings, scenario = control_setup(args)
    if args.start:
        start = {k: float(parse_number(v, where=f"--start {k}")) for k, v in parse_assignments(args.start, "--start").items()}
    elif scenario is not None:
        start = dict(scenario.start)
    else:
        from ..paper.scenarios import default_start

        start = default_start(model)
        if not start:
            raise SettingsError(
                f"the model has no states x, y (or x1, x2) for the paper's start pose; give --start, "
                f"e.g. --start {model.states[0].name}=1."
            )
    duration = args.duration if args.duration is not None else (scenario.duration if scenario else 40.0)
    controller = build_controller(model, cost, settings)
    accuracy = dict(scenario.accuracy) if scenario is not None else None
    res = simulate(controller, start, duration, accuracy=accuracy, progress=not (args.no_progress or args.json))
    if args.out:
        from ..products.plots import save_figure

        out = Path(args.out)
        res.save(out / "result.npz")
        save_figure(res.plot(), out / "states.png")
        save_figure(res.plot_path(), out / "path.png")
        save_figure(res.plot_value(), out / "value.png")
    if args.json:
        json.dump(res.summary(), sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(res)
        print("final state: " + ", ".join(f"{k} = {v:.3e}" for k, v in res.summary()["final_state"].items()))
        if args.out:
            print(f"wrote {args.out}/result.npz, result.csv, states.png, path.png, value.png")
    return 0
