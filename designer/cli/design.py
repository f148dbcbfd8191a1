"""``designer design MODEL --out DIR``: the main job, from a model to controller and proof."""

from __future__ import annotations

import argparse

from .simulate import add_controller_arguments


def add_parser(sub) -> None:
    p = sub.add_parser(
        "design",
        help="the whole design: report, certificate, generated controller, closed-loop run and plots, proof sketch",
        description="Design the MPC for MODEL (a library name, see `designer models`, or a TOML file): the "
        "analysis report and JSON, the certified residual bound (4), the generated controller module, a "
        "closed-loop run with its plots, and the LaTeX proof sketch (compiled where pdflatex is installed).",
    )
    p.add_argument("model", metavar="MODEL", help="library name or path to a .toml model file")
    p.add_argument("--out", required=True, metavar="DIR", help="folder for the products")
    p.add_argument("--duration", type=float, default=None, help="simulated seconds (default: the paper's run, or 20)")
    p.add_argument("--start", default=None, help="start state, e.g. 'x=-1.5,y=0.75' (default: the paper's pose)")
    p.add_argument("--setpoint", default=None, help="override the setpoint, e.g. 'phi=pi/6'")
    p.add_argument("--no-simulation", action="store_true", help="skip the closed-loop run")
    p.add_argument("--no-pdf", action="store_true", help="write the proof sketch as LaTeX only")
    p.add_argument("--rho", default=None, help="radius of the certificate's box (default: chosen)")
    p.add_argument("--eta", default=None, help="exponent eta of (4) (default: the residual's)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    add_controller_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from ..design import design, write_design
    from ..model._loading import load_model
    from ..model._parsing import parse_number
    from ..progress import STAGES, stage_progress
    from .analyze import parse_assignments
    from .simulate import controller_changes

    model = load_model(args.model)
    over = parse_assignments(args.setpoint, "--setpoint")
    if over:
        model = model.with_setpoint({k: parse_number(v, where=f"--setpoint {k}") for k, v in over.items()})
    start = None
    if args.start:
        start = {k: float(parse_number(v, where=f"--start {k}")) for k, v in parse_assignments(args.start, "--start").items()}
    if model.kind == "drift":
        from ..drift import DRIFT_STAGES as stages
    else:
        stages = STAGES
    with stage_progress(disable=args.no_progress, stages=(*stages, "certificate")) as step:
        d = design(model, start=start, duration=args.duration, rho=args.rho, eta=args.eta, progress=step)
    changes = controller_changes(args)
    if changes:
        d = replace(d, settings=replace(d.settings, **changes))
    print(d.report())
    print()
    files = write_design(
        d,
        args.out,
        simulate=not args.no_simulation,
        pdf=False if args.no_pdf else None,
        progress=not args.no_progress,
    )
    if files.summary is not None:
        t = files.summary.get("first_accuracy_time")
        print("closed loop: " + ("accuracy reached at t = %.2f s" % t if t is not None else "accuracy not reached"))
    for role, path in files.files.items():
        print(f"wrote {role:12s} {path}")
    for note in files.notes:
        print(f"note: {note}")
    return 0
