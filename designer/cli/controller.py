"""``designer controller MODEL --out FILE.py``: write a standalone controller module."""

from __future__ import annotations

import argparse

from .simulate import add_controller_arguments, control_setup


def add_parser(sub) -> None:
    p = sub.add_parser(
        "controller",
        help="write a standalone Python controller module (needs only casadi and numpy)",
        description="Design the MPC for MODEL and write it as a Python module defining class Controller "
        "with step(x) -> u; `python FILE.py` simulates a short closed loop from the paper's start x=-1.5, y=0.75.",
    )
    p.add_argument("model", metavar="MODEL", help="library name or path to a .toml model file")
    p.add_argument("--out", required=True, metavar="FILE.py", help="the module to write")
    p.add_argument("--demo-duration", type=float, default=5.0, help="seconds simulated by `python FILE.py`")
    add_controller_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..products.codegen import write_controller_module

    model, cost, settings, scenario = control_setup(args)
    start = dict(scenario.start) if scenario is not None else None
    path = write_controller_module(model, cost, settings, args.out, demo_duration=args.demo_duration, start=start)
    print(f"wrote {path} (N = {settings.horizon}, dt = {settings.dt} s, {settings.solver}); run it with: python {path}")
    return 0
