"""Closed-loop speed of the paper's scenarios: wall time, per-step solve time, options.

Run (from the repository root, on a quiet machine)::

    nice python benchmarks/closed_loop.py                      # all vehicles, 5 s closed loops
    nice python benchmarks/closed_loop.py --vehicle diffdrive --duration 40
    nice python benchmarks/closed_loop.py --vehicle car --duration 2 --only options
    nice python benchmarks/closed_loop.py --vehicle car --only first-solve
    nice python benchmarks/closed_loop.py --vehicle car --only profile --steps 20
    nice python benchmarks/closed_loop.py --vehicle car --only profile --solver fatrop

For each vehicle it prints

* the per-step solve time (median, max) and iterations against the sampling time
  ``dt`` at a fixed prediction horizon ``T = N dt`` (the paper's ``T``), and
* the effect of the options: solver (ipopt / fatrop), compiled interval map (jit),
  SX expansion, warm start (none / primal / primal-dual) and objective scaling, each
  changed alone from the scenario's settings.

Every row is a fresh controller and a closed loop from the paper's start pose.

``--only first-solve`` measures instead the first solve from rest (the paper's start, cold
guess) of a ``jit`` scenario with Ipopt, twice: with the NLP's derivatives assembled from
the compiled stage functions (``designer/control/_stages.py``, what the controller does) and
with Ipopt's derivatives of the mapped compiled interval map (the NLP without the stage
functions), the same problem otherwise.  It prints CPU and wall time, iterations and the
optimal value of each (several runs with ``--repeat``, the fastest CPU time kept).

``--only profile`` runs the first ``--steps`` steps of the closed loop (the controller's own
interval map as the plant) and splits each solve's time per iteration into the NLP's function
evaluations (CasADi's ``stats()``: ``t_proc_nlp_f``, ``nlp_g``, ``nlp_grad_f``, ``nlp_jac_g``,
``nlp_hess_l``, with their call counts) and the solver's own work (the rest: Ipopt with MUMPS,
or fatrop's Riccati recursion, ``compute_sd_time``), as CPU time, so that a loaded machine
distorts it less.  ``--solver`` and ``--solver-option KEY=VALUE`` change the scenario's settings
as on the command line of ``designer``.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time

import casadi as ca

from designer.errors import DesignerError
from designer import design, design_settings, load_model
from designer.control.controller import MPCController
from designer.paper import SCENARIOS


def options(base) -> dict[str, dict]:
    """One change at a time from the scenario's settings ``base``."""
    out = {
        "scenario settings": {},
        "solver=fatrop": {"solver": "fatrop"},
        f"jit={not base.jit}": {"jit": not base.jit},
        "warm_start=none": {"warm_start": "none"},
        "warm_start=primal": {"warm_start": "primal", "warm_mu_init": None},
        "warm_start=primal-dual": {"warm_start": "primal-dual"},
        "objective_scale=1": {"objective_scale": 1.0},
        "objective_scale=value": {"objective_scale": "value"},
    }
    if not base.jit:
        out["expand=False (MX)"] = {"expand": False}
    return out


def run(name: str, duration: float, **changes) -> dict:
    t0 = time.perf_counter()
    d = design(load_model(SCENARIOS[name].name), {**changes, "duration": duration, "certify": False})
    res = d.simulate(progress=False)
    s = res.summary()
    s["wall_total"] = time.perf_counter() - t0
    return s


def _cpu() -> str:
    try:
        for line in open("/proc/cpuinfo", encoding="utf-8"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def row(label: str, s: dict) -> str:
    return (
        f"  {label:<26} wall {s['wall_total']:8.2f} s  solve median {1e3 * s['solve_time_median']:9.1f} ms  "
        f"max {1e3 * s['solve_time_max']:9.1f} ms  iterations median {s['iterations_median']:6.0f} "
        f"max {s['iterations_max']:5d}  failed {s['failed_steps']}  V_end {s['final_value']:.2e}"
    )


class _WithoutStageFunctions(MPCController):
    """The controller's NLP without the stage functions: with ``jit`` and Ipopt, the MX NLP of
    one mapped call of the compiled interval map, whose derivatives Ipopt takes from CasADi
    (what fatrop and sqpmethod use).  Only ``_structured`` differs from the controller."""

    @property
    def _structured(self) -> bool:
        return False

    @_structured.setter
    def _structured(self, value: bool) -> None:  # the controller sets it in __init__
        pass


def first_solve(name: str, structured: bool, repeat: int = 1) -> dict:
    """The first solve from rest of scenario ``name`` (its settings, the paper's start)."""
    d = design(load_model(SCENARIOS[name].name), {"certify": False})
    s = d.settings.controller
    if not (s.jit and s.solver == "ipopt"):
        raise SystemExit(f"{name}: the stage functions are used with jit and Ipopt only (jit = {s.jit}, {s.solver})")
    names = [v.name for v in d.control_model.states]
    kind = MPCController if structured else _WithoutStageFunctions
    t0 = time.perf_counter()
    ctl = kind(d.control_model, d.cost, s)
    x0 = ctl.setpoint.copy()
    for key, value in d.start:
        x0[names.index(key)] = value
    ctl.solve(x0)  # the solver is made (and the stage functions compiled) once, outside the timing
    build = time.perf_counter() - t0
    assert ctl._structured == structured
    best = None
    for _ in range(repeat):
        ctl.reset()
        cpu, wall = time.process_time(), time.perf_counter()
        sol = ctl.solve(x0)
        cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
        if best is None or cpu < best["cpu"]:
            best = {"cpu": cpu, "wall": wall, "iterations": sol.iterations, "value": sol.value,
                    "status": sol.status, "build": build}
    return best


_FUNCTIONS = ("nlp_f", "nlp_g", "nlp_grad_f", "nlp_jac_g", "nlp_hess_l")


def profile(name: str, steps: int, **changes) -> list[dict]:
    """Per-iteration CPU time of the first ``steps`` solves of scenario ``name``, split into the
    NLP's function evaluations and the solver's own work (module docstring)."""
    import numpy as np

    d = design(load_model(SCENARIOS[name].name), {**changes, "certify": False})
    ctl = d.controller
    names = [v.name for v in d.control_model.states]
    x = ctl.setpoint.copy()
    for key, value in d.start:
        x[names.index(key)] = value
    rows = []
    for k in range(steps):
        cpu = time.process_time()
        sol = ctl.solve(x)
        cpu = time.process_time() - cpu
        stats = ctl._solvers["warm" if k and ctl.settings.warm_start != "none" else "cold"].stats()
        its = max(1, sol.iterations)
        fun = {f: stats.get(f"t_proc_{f}", 0.0) / its for f in _FUNCTIONS}
        calls = {f: stats.get(f"n_call_{f}", 0) / its for f in _FUNCTIONS}
        rows.append({"step": k, "iterations": sol.iterations, "status": sol.status, "cpu": cpu, "wall": sol.solve_time,
                     "functions": fun, "calls": calls, "solver": cpu / its - sum(fun.values()),
                     "riccati": stats.get("fatrop", {}).get("compute_sd_time", 0.0) / its})
        x = np.array(ctl.F(x, sol.u)[0]).ravel()
    return rows


def _print_profile(rows: list[dict]) -> None:
    import numpy as np

    def med(key, sub=None):
        return float(np.median([r[key][sub] if sub else r[key] for r in rows]))

    for r in rows:
        print(f"  step {r['step']:3d}  {r['status'][:26]:<26} iterations {r['iterations']:4d}  CPU {1e3 * r['cpu']:8.1f} ms  "
              f"wall {1e3 * r['wall']:8.1f} ms  per iteration: functions {1e3 * sum(r['functions'].values()):6.2f} ms, "
              f"solver {1e3 * r['solver']:6.2f} ms", flush=True)
    print("  median per iteration (CPU ms, calls per iteration):  " + "  ".join(
        f"{f[4:]} {1e3 * med('functions', f):.2f} ({med('calls', f):.1f})" for f in _FUNCTIONS)
        + f"  solver {1e3 * med('solver'):.2f}" + (f" (fatrop's Riccati {1e3 * med('riccati'):.2f})" if med("riccati") else ""))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--vehicle", choices=(*SCENARIOS, "all"), default="all")
    p.add_argument("--duration", type=float, default=5.0, help="simulated seconds per row")
    p.add_argument("--only", choices=("dt", "options", "both", "first-solve", "profile"), default="both")
    p.add_argument("--steps", type=int, default=10, help="profile: closed-loop steps")
    p.add_argument("--solver", choices=("ipopt", "fatrop", "sqpmethod"), help="profile: another solver")
    p.add_argument("--solver-option", action="append", default=[], metavar="KEY=VALUE",
                   help="profile: a solver option (numbers are read as numbers)")
    p.add_argument("--repeat", type=int, default=3, help="first-solve: solves per variant (the fastest is shown)")
    args = p.parse_args(argv)
    print(f"casadi {ca.__version__}, python {platform.python_version()}, {platform.machine()}, {_cpu()}")
    names = list(SCENARIOS) if args.vehicle == "all" else [args.vehicle]
    if args.only == "profile":
        changes: dict = {}
        if args.solver:
            changes["solver"] = args.solver
        if args.solver_option:
            options = {}
            for item in args.solver_option:
                key, _, value = item.partition("=")
                try:
                    options[key] = int(value) if value.lstrip("-").isdigit() else float(value)
                except ValueError:
                    options[key] = value
            changes["solver_options"] = options
        for name in names:
            base = design_settings(load_model(SCENARIOS[name].name)).controller
            if "solver_options" in changes and changes.get("solver", base.solver) == base.solver:
                # the options given are added to the scenario's own (a new solver starts without them)
                changes["solver_options"] = {**dict(base.solver_options), **options}
            print(f"\n{name}: the first {args.steps} steps, {changes or 'the scenario settings'} (load {os.getloadavg()[0]:.2f})")
            _print_profile(profile(name, args.steps, **changes))
        return 0
    if args.only == "first-solve":
        names = [n for n in names if design_settings(load_model(SCENARIOS[n].name)).controller.jit]
        for name in names:
            base = design_settings(load_model(SCENARIOS[name].name)).controller
            print(f"\n{name}: first solve from rest, dt = {base.dt} s, N = {base.horizon}, jit, {base.solver}")
            for label, structured in (("stage functions", True), ("without (MX map)", False)):
                r = first_solve(name, structured, args.repeat)
                print(f"  {label:<17} CPU {r['cpu']:7.3f} s  wall {r['wall']:7.3f} s  iterations {r['iterations']:4d}  "
                      f"CPU/iteration {1e3 * r['cpu'] / r['iterations']:6.1f} ms  value {r['value']:.10e}  "
                      f"{r['status']}  (built in {r['build']:.1f} s)", flush=True)
        return 0
    for name in names:
        base = design_settings(load_model(SCENARIOS[name].name)).controller
        T = base.dt * base.horizon
        print(f"\n{name}: dt = {base.dt} s, N = {base.horizon} (T = {T:g} s), {args.duration:g} s closed loop")
        if args.only in ("dt", "both"):
            print(" per-step solve time vs dt at fixed T:")
            for factor in (2.0, 1.0, 0.5):
                dt = base.dt * factor
                try:
                    s = run(name, args.duration, dt=dt, horizon=max(1, int(round(T / dt))))
                except DesignerError as exc:
                    print(f"  dt = {dt:g}: {exc}")
                    continue
                print(row(f"dt = {dt:g} s, N = {int(round(T / dt))}", s), flush=True)
        if args.only in ("options", "both"):
            print(" options (one change at a time):")
            for label, changes in options(base).items():
                try:
                    s = run(name, args.duration, **changes)
                except (DesignerError, RuntimeError) as exc:
                    print(f"  {label:<26} failed: {str(exc).splitlines()[-1][:100]}")
                    continue
                print(row(label, s), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
