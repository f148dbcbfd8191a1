"""``designer horizon MODEL``: search the shortest prediction horizon that is shown to work.

For each horizon ``N`` tried (shortest first) the closed loops of the homogeneous
approximation from its unit sphere, of the true system from a small sphere and from the
design's start run (in parallel on Dask: a ``LocalCluster`` by default, ``--scheduler
ADDRESS`` for an existing cluster, ``--serial`` for none), and the smallest decrease ratio
``a = (V(x) - V(x+)) / l`` is read along them (:mod:`designer.control.horizon`).

Exit code 0 when a stabilizing horizon was found, 3 when none up to the longest tried
(every closed loop is kept in the JSON), 130 when interrupted (what ran is saved).
"""

from __future__ import annotations

import argparse
import json
import math
import sys

from ..errors import SettingsError
from ._common import (
    add_closed_loop_arguments,
    add_controller_arguments,
    add_force_argument,
    add_model_argument,
    make_design,
    parse_count,
)

DEFAULT_HORIZONS = "10,20,40,80,160"


def add_parser(sub) -> None:
    p = sub.add_parser(
        "horizon",
        help="search the shortest stabilizing prediction horizon (decrease of the value along closed loops)",
        description=__doc__.split("\n\n")[1],
    )
    add_model_argument(p)
    add_search_arguments(p)
    p.add_argument("--out", default=None, metavar="DIR", help="write horizon.json and horizon.png to DIR")
    add_force_argument(p)
    p.add_argument("--json", action="store_true", help="print the search as JSON")
    add_controller_arguments(p)
    add_closed_loop_arguments(p)
    p.set_defaults(func=run)


def add_search_arguments(p: argparse.ArgumentParser) -> None:
    """The options of a horizon search (``designer horizon``, ``designer design --find-horizon``)."""
    g = p.add_argument_group("horizon search")
    g.add_argument("--horizons", default=DEFAULT_HORIZONS,
                   help=f"numbers of intervals N to try, increasing (default {DEFAULT_HORIZONS})")
    g.add_argument("--samples", default="4", help="sphere points per kind (approximation, true system); default 4")
    g.add_argument("--radius", default="0.1", help="radius of the true system's homogeneous sphere (default 0.1)")
    g.add_argument("--seed", default="0", help="seed of the sphere points (default 0)")
    g.add_argument("--all", action="store_true", help="try every horizon, not only up to the first stabilizing one")
    x = g.add_mutually_exclusive_group()
    x.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="address of an existing Dask scheduler, e.g. tcp://127.0.0.1:8786 (default: a LocalCluster)")
    x.add_argument("--serial", action="store_true", help="run the closed loops in this process, without Dask")
    g.add_argument("--workers", default="2", help="worker processes of the LocalCluster (default 2)")


def search_horizon(args: argparse.Namespace, d, *, quiet: bool = False):
    """Run the search the options describe for design ``d``, with a progress bar."""
    from tqdm.auto import tqdm

    from ..control.horizon import horizon_search
    from ..model import parse_number

    horizons = parse_horizons(args.horizons)
    samples = parse_count(args.samples, "--samples", "sphere points per kind")
    seed = parse_count(args.seed, "--seed", "the seed of the sphere points", minimum=0)
    workers = parse_count(args.workers, "--workers", "worker processes of the LocalCluster")
    radius = parse_number(args.radius, where="--radius")
    if not (math.isfinite(radius) and radius > 0):
        raise SettingsError(f"--radius must be a positive number (the true system's sphere), got {args.radius!r}.")
    if d.duration < d.settings.controller.dt:
        raise SettingsError(f"the closed loop of {d.duration:g} s is shorter than one sampling interval "
                            f"({d.settings.controller.dt:g} s); give a longer --duration.")
    scheduler = None if args.serial else (args.scheduler or "local")
    bar = tqdm(total=len(horizons) * (2 * samples + 1), desc="horizon search", unit="loop",
               disable=quiet or args.no_progress, file=sys.stderr, leave=False)

    def progress(done: int, total: int, label: str) -> None:
        bar.update(1)
        bar.set_postfix_str(label)

    try:
        return horizon_search(d, horizons, samples=samples, radius=radius, seed=seed,
                              scheduler=scheduler, workers=workers, stop_at_first=not args.all,
                              progress=progress)
    finally:
        bar.close()


def parse_horizons(text: str) -> list[int]:
    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise SettingsError(f"--horizons: expected whole numbers separated by commas, e.g. {DEFAULT_HORIZONS}; got {text!r}.") from None
    if not values or any(v < 1 for v in values) or sorted(set(values)) != values:
        raise SettingsError(f"--horizons: give positive numbers of intervals in increasing order, got {text!r}.")
    return values


#: A smallest decrease ratio this close to 0 is said to be a stall, not a rounding error.
STILL = 1e-6


def format_search(search, duration: float | None = None) -> str:
    lines = [f"horizon search for {search.model}:",
             f"  {'N':>5} {'T/s':>8} {'min a':>10}  parked  failed  stabilizing"]
    for t in search.trials:
        a = "n/a" if t.min_decrease is None else f"{t.min_decrease:.3g}"
        parked = {True: "yes", False: "no", None: "-"}[t.parked]
        lines.append(f"  {t.horizon:5d} {t.time:8.3g} {a:>10}  {parked:6s}  {t.failed_read_steps:6d}  "
                     f"{'yes' if t.stabilizing else 'no'}"
                     + ("" if t.complete else f"  (interrupted: {len(t.loops)} closed loops finished)"))
    if any(t.min_decrease is not None and -STILL < t.min_decrease <= 0 for t in search.trials):
        # a trial read -1e-11 as "zero within rounding, yet not stabilizing"
        lines.append(f"  min a within {STILL:g} of 0: at some step the value stood still (a stall), "
                     "and relaxed dynamic programming needs a decrease, a > 0")
    if any(t.failed_read_steps for t in search.trials):
        lines.append("  failed: solves that did not converge while the value was above its floor; each one "
                     "disqualifies its horizon (its value is no optimum)")
    if search.shortest is not None or not search.interrupted:
        lines.append(search.verdict(duration))
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from ..products._files import OutputFolder

    # a bad --out is refused before any work
    out = OutputFolder(args.out, force=args.force, writes=("horizon.json", "horizon.png")) if args.out else None
    d = make_design(args, certify=False, quiet=args.json)
    search = search_horizon(args, d, quiet=args.json)
    doc = search.to_dict()
    if out is not None:
        out.write_text("horizon.json", json.dumps(doc, indent=2) + "\n")
        if search.trials:
            out.save_figure(search.plot(), "horizon.png")
    if args.json:
        json.dump(doc, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(format_search(search, duration=d.duration))
        if args.out:
            print(f"wrote {args.out}/horizon.json" + (", horizon.png" if search.trials else ""))
    if search.interrupted:
        print("designer: interrupted; the horizons tried so far are kept" + (f" in {args.out}" if args.out else ""),
              file=sys.stderr)
        return 130
    return 0 if search.shortest is not None else 3
