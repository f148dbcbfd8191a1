"""``designer paper``: reproduce the paper's Section 5 (parking times and Figure 1)."""

from __future__ import annotations

import argparse
import json
import sys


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
    p.add_argument("--duration", type=float, default=None, help="simulated seconds (default per scenario)")
    p.add_argument("--solver", choices=SOLVERS, default=None, help="NLP solver (default per scenario)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from ..products.plots import plot_values, save_figure
    from ..paper import SCENARIOS, format_row, run_scenario

    names = list(SCENARIOS) if args.vehicle == "all" else [args.vehicle]
    out_dir = Path(args.out)
    rows, results = [], {}
    changes = {"solver": args.solver} if args.solver else {}
    for name in names:
        out = run_scenario(name, duration=args.duration, progress=not (args.no_progress or args.json), **changes)
        res = out.pop("result")
        res.save(out_dir / f"{name}.npz")
        results[SCENARIOS[name].label] = res
        rows.append(out)
        if not args.json:
            print(format_row(out), flush=True)
        if out["interrupted"]:  # Ctrl-C: keep what ran, skip the other vehicles
            print(f"designer: interrupted during {name}; the partial run is saved", file=sys.stderr)
            break
    figure = save_figure(plot_values(results), out_dir / "figure1.png")
    if args.json:
        json.dump({"vehicles": rows, "figure": str(figure)}, sys.stdout, indent=2, default=str)
        sys.stdout.write("\n")
    else:
        runs = ", ".join(f"{r['vehicle']}.npz" for r in rows)
        print(f"wrote {figure} and the runs ({runs}) to {out_dir}")
    if any(r["interrupted"] for r in rows):
        return 130
    # 3: ran, but a time is off the paper's or the value rose somewhere
    return 0 if all(r["within_tolerance"] and r["value_falls"] for r in rows) else 3
