"""``designer paper``: reproduce the paper's Section 5 (parking times and Figure 1)."""

from __future__ import annotations

import argparse
import json
import sys

from ._common import add_force_argument, parse_seconds


def add_parser(sub) -> None:
    from ..control.settings import SOLVERS
    from ..paper import SCENARIOS

    p = sub.add_parser(
        "paper",
        help="reproduce Section 5 of the paper (parking times, Figure 1)",
        description="Run the paper's parking scenarios and print, per vehicle, the first time of sub-mm, "
        "sub-degree accuracy beside the paper's, the relative difference, the final value, the wall time, "
        "the per-step solve time (median, max) and the failed steps; write Figure 1 (value over time).",
    )
    p.add_argument("--vehicle", choices=(*SCENARIOS, "all"), default="all")
    p.add_argument("--json", action="store_true", help="print the numbers as JSON")
    p.add_argument("--out", default="paper-results", metavar="DIR", help="folder for figure1.png and the runs")
    add_force_argument(p)
    p.add_argument("--duration", default=None, help="simulated seconds (default per scenario)")
    p.add_argument("--solver", choices=SOLVERS, default=None, help="NLP solver (default per scenario)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..products._files import OutputFolder
    from ..products.plots import plot_values
    from ..paper import SCENARIOS, format_row, run_scenario

    names = list(SCENARIOS) if args.vehicle == "all" else [args.vehicle]
    duration = None if args.duration is None else parse_seconds(args.duration, "--duration")
    # a bad --out is refused before any run
    out_dir = OutputFolder(args.out, force=args.force, writes=("*.npz", "*.csv", "figure1.png"))
    rows, results = [], {}
    changes = {"solver": args.solver} if args.solver else {}
    stopped, name = None, names[0]
    try:
        for name in names:
            out = run_scenario(name, duration=duration, progress=not (args.no_progress or args.json), **changes)
            res = out.pop("result")
            out_dir.save_result(res, f"{name}.npz")
            if res.u.shape[0]:  # a run stopped before its first step has no curve
                results[SCENARIOS[name].label] = res
            rows.append(out)
            if not args.json:
                print(format_row(out), flush=True)
            if out["interrupted"]:  # Ctrl-C in the closed loop: keep what ran, skip the other vehicles
                stopped = name
                break
    except KeyboardInterrupt:  # Ctrl-C outside a closed loop (designing a vehicle): keep the runs done
        stopped = name
    figure = out_dir.save_figure(plot_values(results), "figure1.png") if results else None
    if args.json:
        json.dump({"vehicles": rows, "figure": str(figure)}, sys.stdout, indent=2, default=str)
        sys.stdout.write("\n")
    else:
        runs = ", ".join(f"{r['vehicle']}.npz" for r in rows)
        if rows:
            print(f"wrote {figure or 'no figure'} and the runs ({runs}) to {out_dir.path}")
    if stopped is not None:
        print(f"designer: interrupted during {stopped}; the runs so far are saved in {out_dir.path}", file=sys.stderr)
        return 130
    # 3: ran, but a time is off the paper's or the value rose somewhere
    return 0 if all(r["within_tolerance"] and r["value_falls"] for r in rows) else 3
