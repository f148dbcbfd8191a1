"""``designer design MODEL --out DIR``: the main job, from a model to controller and proof.

Exit code 0 when the closed loop parked, 3 when it ran but did not park (the report says
which states stayed out and what to try), 130 when interrupted (what ran is saved).
"""

from __future__ import annotations

import argparse
import sys

from ._common import (
    add_analysis_arguments,
    add_closed_loop_arguments,
    add_controller_arguments,
    add_force_argument,
    add_model_argument,
    add_rerun_arguments,
    make_design,
    rerun_counts,
    say_rerunning,
)
from .horizon import add_search_arguments, format_search, search_horizon
from .simulate import exit_code


def add_parser(sub) -> None:
    p = sub.add_parser(
        "design",
        help="the whole design: report, certificate, generated controller, closed-loop run and plots, proof sketch",
        description="Design the MPC for MODEL (a library name, see `designer models`, or a TOML file): the "
        "analysis report and JSON, the certified residual bound (4), the generated controller module, a "
        "closed-loop run with its plots, and the LaTeX proof sketch (compiled where pdflatex is installed). "
        "Exit code 3 when the closed loop did not park.",
    )
    add_model_argument(p)
    p.add_argument("--out", required=True, metavar="DIR", help="folder for the products")
    add_force_argument(p)
    p.add_argument("--no-simulation", action="store_true", help="skip the closed-loop run")
    p.add_argument("--no-pdf", action="store_true", help="write the proof sketch as LaTeX only")
    p.add_argument("--find-horizon", action="store_true",
                   help="search the shortest stabilizing horizon first (see `designer horizon`) and design with it")
    add_rerun_arguments(p)
    add_analysis_arguments(p)
    add_controller_arguments(p)
    add_closed_loop_arguments(p)
    add_search_arguments(p)
    p.set_defaults(func=run)


def with_searched_horizon(args: argparse.Namespace, d, out=None):
    """The design with the shortest stabilizing horizon of a search, and the search as its evidence.

    Stopped with Ctrl-C, the horizons tried so far are saved in the output folder ``out``
    (``horizon.json``, ``horizon.png``) before the interrupt goes on.
    """
    from dataclasses import replace

    search = search_horizon(args, d)
    print(format_search(search, duration=d.duration))
    print()
    if search.interrupted:
        if out is not None:
            import json

            text = json.dumps(search.to_dict(), indent=2) + "\n"
            print(f"wrote {out.write_text('horizon.json', text)}")
            if search.trials:
                print(f"wrote {out.save_figure(search.plot(), 'horizon.png')}")
        raise KeyboardInterrupt
    if search.shortest is None:
        return replace(d, horizon_evidence=search)
    trial = next(t for t in search.trials if t.horizon == search.shortest)
    why = (f"the shortest horizon of the search with a > 0 at every step of {len(trial.loops)} closed loops "
           f"(smallest a = {trial.min_decrease:.3g})")
    settings = d.settings.with_changes({"horizon": search.shortest}, origin="proposed", why=why)
    return replace(d, settings=settings, horizon_evidence=search)


def run(args: argparse.Namespace) -> int:
    from .._design import DESIGN_FILES, write_design
    from ..products._files import OutputFolder
    from ..products.report import format_closed_loop, format_design_settings

    # a bad --out is refused before any work
    out = OutputFolder(args.out, force=args.force, writes=(*DESIGN_FILES, "horizon.json"))
    retries, longer_runs = rerun_counts(args)
    d = make_design(args, certify=True)
    if args.find_horizon:
        d = with_searched_horizon(args, d, out)
    print(d.report())
    print()
    files = write_design(
        d,
        out,
        simulate=not args.no_simulation,
        pdf=False if args.no_pdf else None,
        progress=not args.no_progress,
        retries=retries,
        longer_runs=longer_runs,
        on_rerun=say_rerunning,
    )
    if files.reruns:  # the report above is the first run's settings; report.txt is the last run's
        print(format_design_settings(files.design, title="Settings of the last run").lstrip("\n"))
        print()
    if files.result is not None:
        print(format_closed_loop(files.result))
        print()
    for role, path in files.files.items():
        print(f"wrote {role:12s} {path}")
    for note in files.notes:
        print(f"note: {note}", file=sys.stderr)
    if files.result is None:
        return 0
    if files.result.interrupted:
        print(f"designer: interrupted; the partial run is saved in {args.out}", file=sys.stderr)
    return exit_code(files.result)
