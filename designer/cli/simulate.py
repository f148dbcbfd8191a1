"""``designer simulate MODEL``: the closed loop of the designed MPC, run again where a proposed
horizon or duration is why it did not park (:func:`designer.run_until_parked`, as ``designer design``).

Exit code 0 when the run parked (every state inside its tolerance from some time to the
end), 3 when it ran but did not park, 130 when interrupted (the partial run is saved).
"""

from __future__ import annotations

import argparse
import json
import sys

from ._common import (
    add_closed_loop_arguments,
    add_controller_arguments,
    add_force_argument,
    add_model_argument,
    add_rerun_arguments,
    make_design,
    rerun_counts,
    say_rerunning,
)

#: Exit code of a run that did not meet its goal (the closed loop did not park).
NOT_PARKED = 3
INTERRUPTED = 130
#: What `simulate --out DIR` writes.
FILES = ("result.npz", "result.csv", "states.png", "path.png", "value.png")


def add_parser(sub) -> None:
    p = sub.add_parser(
        "simulate",
        help="simulate the closed loop of the designed MPC",
        description="Design the controller for MODEL (library name or TOML file), simulate the closed loop and "
        "print whether it parked (every state inside its tolerance until the end), the paper's first time of "
        "sub-mm, sub-degree accuracy, the final value and solver times.  As in `designer design`, a run that "
        "stalled under a proposed horizon, or was still converging at the end of a proposed duration, is run "
        "again (--retries, --longer-runs).  Exit code 3 when it did not park.",
    )
    add_model_argument(p)
    p.add_argument("--out", default=None, metavar="DIR", help="write result.npz/.csv and PNG plots to DIR")
    add_force_argument(p)
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    add_rerun_arguments(p)
    add_controller_arguments(p)
    add_closed_loop_arguments(p)
    p.set_defaults(func=run)


def exit_code(result) -> int:
    """0 parked, 3 did not park, 130 interrupted."""
    if result.interrupted:
        return INTERRUPTED
    return 0 if result.settled else NOT_PARKED


def run(args: argparse.Namespace) -> int:
    from dataclasses import asdict

    from .._design import rerun_notes, run_until_parked
    from ..products._files import OutputFolder
    from ..products.report import format_closed_loop

    # a bad --out is refused before any work
    out = OutputFolder(args.out, force=args.force, writes=FILES) if args.out else None
    retries, longer_runs = rerun_counts(args)
    d = make_design(args, certify=False, quiet=args.json)
    d, res, reruns = run_until_parked(d, progress=not (args.no_progress or args.json), retries=retries,
                                      longer_runs=longer_runs, on_rerun=say_rerunning)
    notes = [*d.notes, *rerun_notes(d, res, reruns, retries)]
    steps = res.u.shape[0]
    written = []
    if out is not None:
        written += [p.name for p in out.save_result(res, "result.npz") if p is not None]
        if steps:  # a run stopped before its first step has nothing to draw
            written.append(out.save_figure(res.plot(), "states.png").name)
            written.append(out.save_figure(res.plot_path(), "path.png").name)
            written.append(out.save_figure(res.plot_value(), "value.png").name)
    if args.json:
        c = d.settings.controller
        # the settings the run had (after reruns, not the first proposal's) and the runs before it
        summary = {**res.summary(), "run_settings": {"horizon": c.horizon, "dt": c.dt, "duration": d.duration},
                   "reruns": [asdict(r) for r in reruns], "notes": notes}
        json.dump(summary, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        for note in notes:
            print(f"note: {note}", file=sys.stderr)
        if steps:
            print(res)
            print(format_closed_loop(res))
        else:
            print("closed loop: stopped before its first step")
        print("final state: " + ", ".join(f"{k} = {v:.3e}" for k, v in res.summary()["final_state"].items()))
        if written:
            print(f"wrote {args.out}/" + ", ".join(written))
    if res.interrupted:
        print("designer: interrupted; the partial run is kept" + (f" in {args.out}" if args.out else ""), file=sys.stderr)
    return exit_code(res)
