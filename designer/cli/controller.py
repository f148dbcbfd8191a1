"""``designer controller MODEL --out FILE.py``: write a standalone controller module."""

from __future__ import annotations

import argparse

from ._common import add_controller_arguments, add_force_argument, add_model_argument, make_design


def add_parser(sub) -> None:
    p = sub.add_parser(
        "controller",
        help="write a standalone Python controller module (needs only casadi and numpy)",
        description="Design the MPC for MODEL and write it as a Python module defining class Controller "
        "with step(x) -> u; `python FILE.py` simulates a short closed loop from the design's start.",
    )
    add_model_argument(p)
    p.add_argument("--out", required=True, metavar="FILE.py", help="the module to write")
    add_force_argument(p, file=True)
    p.add_argument("--demo-duration", type=float, default=5.0, help="seconds simulated by `python FILE.py`")
    add_controller_arguments(p)
    p.add_argument("--start", default=None,
                   help="start of the demonstration run, absolute, e.g. 'x=-1.5,y=0.75'; unlisted states at the setpoint")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..products._files import OutputFile
    from ..products.codegen import write_controller_module

    # a bad --out (a folder, a file designer did not write, a place that cannot be written) before any work
    target = OutputFile(args.out, force=args.force)
    d = make_design(args, certify=False)
    path = write_controller_module(d.controller, target, demo_duration=args.demo_duration, start=dict(d.start))
    s = d.settings.controller
    print(f"wrote {path} (N = {s.horizon}, dt = {s.dt} s, {s.solver}); run it with: python {path}")
    for note in d.notes:
        print(f"note: {note}")
    return 0
