"""Analysis times of the symbolic pipeline (run by hand: ``python benchmarks/symbolic.py``).

Prints, per model, the wall time of ``analyze`` (Lie brackets -> stage cost) and of each
stage, the growth vector and the degree of nonholonomy.  The targets of the
symbolic-pipeline issue: the car with 3 trailers at a regular point under 10 s, and the
3-trailer system with every trailer perpendicular to the one before (Laumond's singular
pose) under 60 s on a 2-core machine.

The certificate of (4) is timed separately (its own column): targets 10 s for the car,
20 s for the car with one trailer (these were timing assertions of the unit tests once).
Issue 14's cases: the chained form with 20 states, the car with 5 trailers, the degree-8
perpendicular trailers, a generic system with 12 states and 3 inputs (``generic_entries``,
benchmarks/models/generic-12x3.toml), and the car with two trailers at generic float angles;
for the car with 5 trailers (30 s), the perpendicular trailers (20 s) and the generic system
(60 s) the target is the analysis and the certificate together (columns ``total/s``, the
certified ``M`` over the largest value the certificate attained, and why its refinement stopped).

Options: ``--repeat K`` (best of K runs, default 1), ``--only NAME`` (substring filter).
"""

from __future__ import annotations

import argparse
import platform
import random
import sys
import time
from fractions import Fraction
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import sympy as sp  # noqa: E402

from designer import analyze, load_model, model_from_strings  # noqa: E402


def unicycle_with_trailers(n: int) -> object:
    """The standard n-trailer system at the pose with each trailer perpendicular to the previous one."""
    th = [f"theta{i}" for i in range(n + 1)]
    G = [["cos(theta0)", "0"], ["sin(theta0)", "0"], ["0", "1"]]
    for i in range(1, n + 1):
        chain = "*".join(f"cos({th[j - 1]} - {th[j]})" for j in range(1, i)) or "1"
        G.append([f"{chain}*sin({th[i - 1]} - {th[i]})", "0"])
    setpoint = {th[i]: ("pi/2" if i % 2 else "0") for i in range(1, n + 1)}
    return model_from_strings(f"{n}-trailer, perpendicular", ["x", "y", *th], ["v", "w"], G=G, setpoint=setpoint)


def chained_form(n: int) -> object:
    """The chained form with ``n`` states: ``x1' = v1, x2' = v2, x_k' = x_(k-1) v1`` (k >= 3)."""
    xs = [f"x{i}" for i in range(1, n + 1)]
    G = [["1", "0"], ["0", "1"], *[[xs[k - 1], "0"] for k in range(2, n)]]
    return model_from_strings(f"chained form, n = {n}", xs, ["v1", "v2"], G=G)


def generic_entries(n: int, m: int, seed: int = 14) -> list[list[str]]:
    """The matrix ``G`` of a reproducible "generic" driftless system: ``n`` states, ``m`` inputs.

    ``X_i = d/dx_i + ...`` for ``i <= m``, and every entry gets three terms with random rational
    coefficients (numerators in [-9, 9], denominators in [1, 5]) drawn from ``x_a``, ``x_a x_b``,
    ``sin(x_a)``, ``1 - cos(x_a)``, ``x_a cos(x_b)``, ``sin(x_a + x_b)`` over all the states.  No
    structure relates the entries, so at the origin the brackets grow as in the free Lie algebra
    until they span: for (12, 3) the growth vector is (3, 6, 12), for (6, 3) it is (3, 6).  Both
    are checked by plain symbolic brackets in tests/test_symbolic_generic.py.
    """
    rng = random.Random(seed)
    xs = [f"x{i}" for i in range(1, n + 1)]

    def term() -> str:
        a, b = rng.sample(xs, 2)
        return (a, f"{a}*{b}", f"sin({a})", f"(1 - cos({a}))", f"{a}*cos({b})", f"sin({a} + {b})")[rng.randrange(6)]

    G = []
    for k in range(n):
        row = []
        for i in range(m):
            text = "1" if k == i else ""
            for _ in range(3):
                c = Fraction(rng.choice([j for j in range(-9, 10) if j]), rng.randint(1, 5))
                sign = "-" if c < 0 else ("+" if text else "")
                mag = "" if abs(c) == 1 else f"{abs(c)}*"
                text += f" {sign} {mag}{term()}" if text else f"{sign}{mag}{term()}"
            row.append(text.strip())
        G.append(row)
    return G


def generic_toml(n: int, m: int, seed: int = 14) -> str:
    """The model file of :func:`generic_entries` (``benchmarks/models/generic-12x3.toml`` for (12, 3))."""
    G = generic_entries(n, m, seed)
    rows = "\n".join("    [" + ", ".join(f'"{e}"' for e in row) + "]," for row in G)
    states = ", ".join(f'"x{i}"' for i in range(1, n + 1))
    inputs = ", ".join(f'"v{i}"' for i in range(1, m + 1))
    ones = ", ".join("1" for _ in range(m))
    actuated = ", ".join(f'"u{i}"' for i in range(1, m + 1))
    return f'''name = "generic {n} states, {m} inputs"
description = """A "generic" driftless system with {n} states and {m} inputs, for the benchmarks of the symbolic
analysis (benchmarks/symbolic.py, issue 14: full `designer analyze --json` with the certificate under 60 s).
Written by `python benchmarks/symbolic.py --write-generic` (generic_entries({n}, {m}, seed={seed})): X_i = d/dx_i + ...,
every entry three terms with random rational coefficients, polynomial and trigonometric, over all the states.
At the origin the brackets grow as in the free Lie algebra on {m} generators until they span R^{n}."""
states = [{states}]
inputs = [{inputs}]

[kinematics]
G = [
{rows}
]

[actuation]      # second-order extension (5): unit actuator gains
D = [{ones}]
inputs = [{actuated}]
'''


MODELS = Path(__file__).resolve().parent / "models"
GENERIC = MODELS / "generic-12x3.toml"


def generic_model(n: int = 12, m: int = 3):
    """The generic (12, 3) system from its model file, after checking that the file is what
    :func:`generic_toml` writes (so the file and the generator cannot drift apart)."""
    if (n, m) == (12, 3):
        if GENERIC.read_text() != generic_toml(12, 3):
            raise SystemExit(f"{GENERIC} differs from generic_toml(12, 3): run --write-generic")
        return load_model(str(GENERIC))
    from designer.model import model_from_toml

    return model_from_toml(generic_toml(n, m))


#: Targets of the certificate stage alone, seconds.
CERTIFICATE_TARGETS = {"car": 10.0, "car-trailer-1": 20.0}

#: Issue 14: analysis and certificate together (what `designer analyze MODEL --json` computes), seconds.
TOTAL_TARGETS = {"car-trailer-5 (benchmarks/models)": 30.0, "generic 12 states, 3 inputs (benchmarks/models)": 60.0,
                 "3-trailer perpendicular (Laumond, degree 8)": 20.0}


def _why(stopped: str) -> str:
    """The reason of ``ResidualCertificate.stopped`` in a few words."""
    for key, short in (("diminishing", "diminishing returns"), ("CPU", "CPU time"), ("whole budget", "pieces spent"),
                       ("within 1.25", "within 1.25"), ("split", "pieces too small")):
        if key in stopped:
            return short
    return "converged" if not stopped else stopped[:30]


def cases():
    yield "car", load_model("car"), None
    for k in (1, 2, 3):
        yield f"car-trailer-{k}", load_model(f"car-trailer-{k}"), 10.0 if k == 3 else None
    for n in range(4, 9):
        yield f"chained-{n}", load_model(f"chained-{n}"), None
    yield "chained form n = 20", chained_form(20), 10.0
    yield "car-trailer-5 (benchmarks/models)", load_model(str(MODELS / "car-trailer-5.toml")), 30.0
    # issue 14: analysis and certificate together under 60 s
    yield "generic 12 states, 3 inputs (benchmarks/models)", generic_model(12, 3), 60.0
    # issue 14: degree 8 under 20 s with the certificate (was 60 s for the analysis alone)
    yield "3-trailer perpendicular (Laumond, degree 8)", unicycle_with_trailers(3), 20.0
    perp = load_model("car-trailer-3").with_setpoint({"theta1": sp.pi / 2, "theta2": sp.pi, "theta3": 3 * sp.pi / 2})
    yield "car-trailer-3 perpendicular (with steering)", perp, 60.0
    # issue 14: generic float angles (two half-angle generators, symbolic l, d1, d2); no target yet
    generic_angles = load_model("car-trailer-2").with_setpoint({"theta0": 0.25, "theta1": 0.1, "theta2": -0.15})
    yield "car-trailer-2 at generic angles (0.25, 0.1, -0.15)", generic_angles, None


def timed_analysis(model):
    stages: list[tuple[str, float]] = []
    mark = [time.perf_counter(), None]

    def step(name: str) -> None:
        now = time.perf_counter()
        if mark[1] is not None:
            stages.append((mark[1], now - mark[0]))
        mark[:] = [now, name]

    start = time.perf_counter()
    a = analyze(model, progress=step)
    step("end")
    return a, time.perf_counter() - start, stages


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--only", default=None)
    ap.add_argument("--write-generic", action="store_true", help=f"write {GENERIC.name} and stop")
    args = ap.parse_args()
    if args.write_generic:
        GENERIC.write_text(generic_toml(12, 3))
        print(f"wrote {GENERIC}")
        return 0
    print(f"# {platform.processor() or platform.machine()}, Python {platform.python_version()}, sympy {sp.__version__}")
    print(f"{'model':46s} {'time/s':>8s} {'target':>7s} {'cert/s':>7s} {'total/s':>8s}  growth vector (degree)   "
          "slowest stage")
    ok = True
    for name, model, target in cases():
        if args.only and args.only not in name:
            continue
        best = None
        for _ in range(max(1, args.repeat)):
            a, dt, stages = timed_analysis(model)
            if best is None or dt < best[1]:
                best = (a, dt, stages)
        a, dt, stages = best
        slow = max(stages, key=lambda s: s[1])
        cert_time, total, extra = "", "", ""
        if name in CERTIFICATE_TARGETS or name in TOTAL_TARGETS:
            from designer.certificate import analysis_certificate

            start = time.perf_counter()
            cert = analysis_certificate(a, progress=False)
            seconds = time.perf_counter() - start
            cert_time = f"{seconds:.2f}"
            if name in CERTIFICATE_TARGETS:
                ok &= seconds < CERTIFICATE_TARGETS[name]
                cert_time += "" if seconds < CERTIFICATE_TARGETS[name] else "!"
            if name in TOTAL_TARGETS:
                met = dt + seconds < TOTAL_TARGETS[name]
                ok &= met
                total = f"{dt + seconds:.2f}" + ("" if met else "!")
            attained = max((x for x in cert.lower if x is not None), default=0.0)
            extra = f"  M {cert.M:.4g} / attained {attained:.4g}, {_why(cert.stopped)}" if cert.M else ""
        flag = "" if target is None else ("ok" if dt < target else "SLOW")
        ok &= flag != "SLOW"
        gv = f"{a.growth_vector} ({a.lie_algebra.degree_of_nonholonomy})"
        tgt = "" if target is None else f"<{target:.0f}"
        print(f"{name:46s} {dt:8.2f} {tgt:>7s} {cert_time:>7s} {total:>8s}  {gv:24s} {slow[0]} {slow[1]:.2f} s {flag}"
              + extra, flush=True)
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
