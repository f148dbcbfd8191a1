"""Do vehicles nobody tuned park?  ``designer design MODEL`` with no tuning flags, measured.

Run by hand: ``python benchmarks/new_vehicles.py [--only NAME[,NAME...]] [--budget SECONDS]``.

For each library model and each model of ``benchmarks/models/`` (vehicles that are not in
the library) this runs what ``designer design MODEL`` runs, with the settings the model file
states and the designer proposes for the rest: the analysis, the certificate of (4), the
controller and its closed loop, run again with twice the horizon where it stalls under a
proposed one and twice as long where it was still converging (``run_until_parked``).  It prints, per model, the degree of nonholonomy, the
proposed horizon ``T = N dt``, whether the closed loop settled (every state inside its
tolerance until the end) and when, the largest deviation left, whether the value ever
rose until it settled (step by step: "NO (k)" for k steps that rose) and how often after, the failed solves, the median solve time and the wall time of the whole design.

The targets of the new-vehicles issue: degree of nonholonomy up to 3 parks to 1 mm /
1 degree on every state, degree 4 and 5 to 1 cm / 1 degree, each design within 10 minutes
on a 2-core machine, the value never rising.  ``designer design`` proposes the 1 cm of the
deeper systems itself (``designer.proposal.COARSE``), so the run here judges as it does.
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from designer import design, load_model  # noqa: E402
from designer._design import run_until_parked  # noqa: E402
from designer.proposal import depth  # noqa: E402

LIBRARY = ("unicycle", "brockett", "hovercraft", "diffdrive-dynamic", "chained-4", "car-trailer-1",
           "chained-5", "car-trailer-2")
#: The vehicles of ``benchmarks/models/`` (its other files: the cars with 4 and 5 trailers, the
#: generic system and the perpendicular trailers are the symbolic benchmarks' cases; the long
#: trailers of session 14 are documented apart).  The AGV with its cart parks only after two
#: stalls, under four times the proposed horizon; a trial's rear-steered forklift in a run twice as long.
OWN = tuple(str(ROOT / "benchmarks" / "models" / f"{name}.toml")
            for name in ("front-wheel-car", "offset-point-robot", "unicycle-trailer", "off-axle-trailer",
                         "robot-two-trailers", "skid-steer-wheels", "rolling-ball", "agv-cart", "forklift")) + tuple(
    # found by new-user trials: a turning radius of 4.6 m, a 1.5 m car with a 2 m trailer (a
    # test parks each too), and a unicycle pushed by a force on a mass of 4, parked facing north
    # and two vehicles with drift (Section 4): a ship with damping and a 3-DOF vessel; a kinematic AUV;
    # a robot towing a trailer hitched 0.4 m behind its axle, which parks after one stall
    str(ROOT / "tests" / "models" / f"{name}.toml")
    for name in ("long-car", "car-long-trailer", "north-unicycle", "damped-ship", "vessel", "auv", "hitch-unicycle"))
#: The paper's vehicles, whose files state the paper's settings (nothing is proposed for them).
PAPER = ("diffdrive", "boat", "car")

#: Wall-time target of one design, seconds.
TARGET = 600.0


def measure(spec: str, budget: float) -> dict:
    start = time.perf_counter()
    d = design(load_model(spec))  # as `designer design MODEL`: with the certificate
    k = depth(d.analysis)
    deadline = start + budget

    def stop_at_budget(step, t, x, value):
        if time.perf_counter() > deadline:
            raise KeyboardInterrupt  # the closed loop returns what ran, marked interrupted

    # as `designer design`: a stall runs again with twice the horizon, a run still converging twice as long
    d, res, reruns = run_until_parked(d, progress=False, on_step=stop_at_budget)
    wall = time.perf_counter() - start
    s = res.summary()
    worst = max(s["out_of_tolerance"].items(), key=lambda kv: kv[1]["deviation"] / kv[1]["tolerance"], default=None)
    c = d.settings.controller
    return {
        "model": Path(spec).stem if spec.endswith(".toml") else spec,
        "degree": k,
        "T": c.dt * c.horizon,
        "dt": c.dt,
        "N": c.horizon,
        "d": d.analysis.control_cost.d,
        "settled": res.settled,
        "settling_time": res.settling_time,
        "duration": d.duration,
        "worst": None if worst is None else f"{worst[0]} {worst[1]['deviation']:.2g}",
        "value_falls": res.value_falls,
        "value_rises": res.value_rises()[0],
        "rises_after": s.get("value_rise_steps_after_settling") or 0,
        "failed": s["failed_steps"],
        "median_solve": float(np.median(res.solve_time)) if res.solve_time.size else float("nan"),
        "wall": wall,
        "interrupted": res.interrupted,
        "stalled": sum(r.stalled for r in reruns),
        "longer": sum(not r.stalled for r in reruns),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--only", default=None, help="models to run: names or parts of names, separated by commas "
                                                 "(a whole name picks that model only)")
    ap.add_argument("--budget", type=float, default=TARGET, help="wall seconds per design before its run is cut")
    args = ap.parse_args()
    print(f"# {platform.processor() or platform.machine()}, Python {platform.python_version()}")
    print(f"{'model':<34} {'deg':>3} {'T/s':>5} {'d':>4} {'parked':>7} {'at/s':>7} {'worst left':>16} "
          f"{'V falls':>7} {'after':>5} {'failed':>6} {'solve/ms':>8} {'wall/s':>7}")
    ok, cut = True, False
    specs = (*LIBRARY, *OWN, *PAPER)
    names = [Path(spec).stem if spec.endswith(".toml") else spec for spec in specs]
    parts = args.only.split(",") if args.only else []
    for spec, name in zip(specs, names):
        # a part that is a model's whole name picks that model only ("car", not the cars with trailers)
        if parts and not any(part == name or (part not in names and part in name) for part in parts):
            continue
        r = measure(spec, args.budget)
        cut |= r["interrupted"]
        met = r["settled"] and r["value_falls"] and r["wall"] <= TARGET and not r["interrupted"]
        ok &= met
        at = "-" if r["settling_time"] is None else f"{r['settling_time']:.1f}"
        parked = ("yes" if r["settled"] else "no") + ("*" if r["interrupted"] else "")
        falls = "yes" if r["value_falls"] else f"NO ({r['value_rises']})"
        T = f"{r['T']:.3g}" + ("+" * r["stalled"])
        at = at + ("+" * r["longer"])
        print(f"{r['model']:<34} {r['degree']:>3} {T:>5} {str(r['d']):>4} {parked:>7} {at:>7} "
              f"{r['worst'] or '-':>16} {falls:>7} {r['rises_after']:>5} {r['failed']:>6} "
              f"{1e3 * r['median_solve']:>8.1f} {r['wall']:>7.1f}", flush=True)
    print("'after': steps whose value rose after the run settled; T+: the horizon after a run that stalled "
          "(one + per stalled run, each twice the one before); at+: parked in a run twice as long as one that "
          "was still converging")
    if cut:
        print("* the run was cut at the wall-time budget")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
