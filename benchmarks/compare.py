"""designer's MPC against do-mpc 5.1.2 and rockit (fatrop), back to back on the same problem.

do-mpc and rockit are not dependencies of designer: install them into a virtual environment of
their own, so that the project's ``.venv`` stays as it is (casadi pinned to the main venv's
3.8.2, which pip would otherwise be free to move)::

    python3 -m venv .venv-bench && .venv-bench/bin/pip install -e . do-mpc==5.1.2 rockit-meco casadi==3.8.2

Run by hand, from the repository root, on a quiet machine (docs/benchmarks.md)::

    nice .venv-bench/bin/python benchmarks/compare.py                          # 3 scenarios, 5 s each
    nice .venv-bench/bin/python benchmarks/compare.py --vehicle diffdrive --duration 2
    nice .venv-bench/bin/python benchmarks/compare.py --duration full          # each scenario's whole run

One optimal control problem per scenario of the paper (:data:`designer.paper.SCENARIOS`), with
the settings of its model file (``design(load_model(name))``): the controller's interval map
``F(x, u) -> (x_next, cost)`` (RK4 with its sub-steps, integrating the dynamics and the stage
cost (7) together), the sum of the interval costs over ``N`` intervals of ``dt`` as the
objective of (6), the input bounds on ``u_0 ... u_{N-1}``, the state bounds on
``x_1 ... x_N`` and the start from the model file, solved by

* **designer**: ``design(...).controller.solve(x)``;
* **do-mpc**: a discrete-time do-mpc model whose next state is ``F``'s first output and whose
  ``lterm`` is ``F``'s second output (no ``mterm``, no ``rterm``), Ipopt with exactly the
  options of ``controller.solver_options(warm)``;
* **rockit**: ``ocp.set_next(x, F(x, u)[0])``, ``ocp.sum`` of ``F``'s second output,
  ``MultipleShooting`` handed to fatrop (CasADi's ``fatrop`` plugin with its stage-structure
  detection) at designer's tolerance and iteration limit.

The three closed loops run one after the other in one process and share everything but the
solver: the same plant (``F`` itself, so that the comparison is about solving, not about
integration), the same cold initial guess at the start (designer's rule: the start repeated,
inputs just off the middle of their bounds), the same warm start (the previous solution shifted
by one interval, the last state integrated on with the last input), the same objective
scaling (designer's ``objective_scale``; ``"value"`` divides by the cost of the initial guess)
and the same rule on a failed solve (the step is counted as failed and the shifted previous
plan's first input is applied).  Times per step are measured around the whole call that turns
a state into an input (wall clock and ``time.process_time``, so that a loaded machine shows as
CPU time below wall time) and separately as reported by the solver.  Each tool solves twice
from the start before its closed loop (the cold and the first warm solve), so that building the
solvers is not counted in the steps.

It also prints designer's own steps for ``car-trailer-1`` and ``car-trailer-2`` under the
settings the designer proposes for them (``design(load_model(name))``), and it checks that
the three agree on the first input from the paper's start (the same problem solved three
times); exit code 3 if they do not.
"""

from __future__ import annotations

import argparse
import math
import platform
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from closed_loop import _cpu  # noqa: E402  (the CPU's name, one helper for both scripts)

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import casadi as ca  # noqa: E402
import numpy as np  # noqa: E402
from tqdm.auto import tqdm  # noqa: E402

from designer import design, load_model  # noqa: E402
from designer.paper import SCENARIOS  # noqa: E402

INSTALL = "python3 -m venv .venv-bench && .venv-bench/bin/pip install -e . do-mpc==5.1.2 rockit-meco casadi==3.8.2"
NEW_VEHICLES = ("car-trailer-1", "car-trailer-2")
#: First inputs of two tools agree when they differ by at most this, relative to the input's
#: bound (or to 1 where it has none): all three solve one problem to a tolerance of 1e-10 or less.
AGREEMENT = 1e-4


# -- the problem, once ----------------------------------------------------------------------
@dataclass(frozen=True)
class Problem:
    """The optimal control problem (6) of one design, as plain CasADi and NumPy data."""

    name: str
    F: ca.Function  # F(x, u) -> (x_next, interval cost), the controller's own interval map
    dt: float
    N: int
    u_lb: np.ndarray
    u_ub: np.ndarray
    x_lb: np.ndarray
    x_ub: np.ndarray
    start: np.ndarray
    scale_rule: object  # designer's objective_scale: a number or "value"
    jit: bool
    ipopt: dict  # nlpsol options of designer's warm-started solves
    ipopt_cold: dict
    fatrop: dict  # the "fatrop" block designer would pass, minus what fatrop does not know
    fatrop_dropped: tuple[str, ...]
    duration: float
    controller: object = field(repr=False)
    build: float = 0.0  # seconds to build designer's controller

    @property
    def n(self) -> int:
        return self.F.size1_in(0)

    @property
    def m(self) -> int:
        return self.F.size1_in(1)

    def cold_guess(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """designer's first guess (MPCController._cold_guess): the state repeated, inside the
        bounds, and inputs just off the middle of theirs (u = 0 is a stationary point)."""
        X = np.tile(np.clip(x, self.x_lb, self.x_ub), (self.N + 1, 1))
        X[0] = x
        lo = np.where(np.isfinite(self.u_lb), self.u_lb, -1.0)
        hi = np.where(np.isfinite(self.u_ub), self.u_ub, 1.0)
        return X, np.tile((lo + hi) / 2 + 0.01 * (hi - lo) / 2, (self.N, 1))

    def shifted(self, X: np.ndarray, U: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """designer's primal warm start (MPCController._shifted): one interval on."""
        last = np.array(self.F(X[-1], U[-1])[0]).ravel()
        Xn = np.vstack([X[1:], last[None, :]])
        Xn[1:] = np.clip(Xn[1:], self.x_lb, self.x_ub)
        Xn[0] = x
        return Xn, np.vstack([U[1:], U[-1:]])

    def value(self, X: np.ndarray, U: np.ndarray) -> float:
        """The discretised objective of (6), unscaled, of a plan."""
        return float(np.sum(np.array(self._costs(X[:-1].T, U.T))))

    @property
    def _costs(self) -> ca.Function:
        return _mapped_cost(self.F, self.N)

    def scale(self, X: np.ndarray, U: np.ndarray) -> float:
        """designer's objective scale for a solve from the guess ``(X, U)`` (MPCController._scale)."""
        if self.scale_rule != "value":
            return float(self.scale_rule)
        J0 = self.value(X, U)
        return 1.0 / J0 if J0 > 1e-300 and math.isfinite(J0) else 1.0

    def plant(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        return np.array(self.F(x, u)[0]).ravel()


_MAPPED: dict[tuple[int, int], ca.Function] = {}


def _mapped_cost(F: ca.Function, N: int) -> ca.Function:
    key = (id(F), N)
    if key not in _MAPPED:
        _MAPPED[key] = F.map(N)
    fn = _MAPPED[key]
    return lambda X, U: fn(X, U)[1]


def _flat(options: dict, prefix: str = "") -> dict:
    """``{"ipopt": {"tol": 1}}`` -> ``{"ipopt.tol": 1}`` (do-mpc adds its own dotted options)."""
    out = {}
    for k, v in options.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[prefix + k] = v
    return out


#: Options of designer's "fatrop" block that CasADi's fatrop plugin knows (fatrop has no
#: "acceptable" termination; an Ipopt option there is an error).
FATROP_OPTIONS = ("tol", "constr_viol_tol", "compl_inf_tol", "max_iter", "print_level", "mu_init",
                  "bound_push", "bound_frac", "acceptable_iter")


def problem(name: str, changes: dict | None = None) -> Problem:
    """The problem of ``design(load_model(name), changes)`` (no certificate: it is not used)."""
    d = design(load_model(name), {"certify": False, **(changes or {})})
    t0 = time.perf_counter()
    ctrl = d.controller
    build = time.perf_counter() - t0
    s = ctrl.settings
    names = [v.name for v in d.control_model.states]
    start = ctrl.setpoint.copy()
    for nm, v in d.start:
        start[names.index(nm)] = v
    # what designer itself would give fatrop (solver_options of the same settings with solver=fatrop)
    as_fatrop = _with_settings(ctrl, s.replace(solver="fatrop"))
    fo = dict(as_fatrop.solver_options(True)["fatrop"])
    dropped = tuple(sorted(k for k in fo if k not in FATROP_OPTIONS))
    fo = {k: v for k, v in fo.items() if k in FATROP_OPTIONS}
    return Problem(
        name=name, F=ctrl.F, dt=s.dt, N=s.horizon, u_lb=ctrl.u_lb, u_ub=ctrl.u_ub, x_lb=ctrl.x_lb,
        x_ub=ctrl.x_ub, start=start, scale_rule=s.objective_scale, jit=s.jit,
        ipopt=_solver_only(ctrl.solver_options(True)), ipopt_cold=_solver_only(ctrl.solver_options(False)), fatrop=fo,
        fatrop_dropped=dropped, duration=d.duration, controller=ctrl, build=build,
    )


def _solver_only(options: dict) -> dict:
    """designer's nlpsol options without the derivative functions of its own NLP (``grad_f``,
    ``jac_g``, ``hess_lag`` of the stage-assembled NLP with jit: they fit its variables only)."""
    return {k: v for k, v in options.items() if not isinstance(v, ca.Function)}


def _with_settings(ctrl, settings):
    """A shallow copy of ``ctrl`` answering ``solver_options`` for other settings (nothing is built)."""
    import copy

    other = copy.copy(ctrl)
    other.settings = settings
    return other


def compiled(F: ca.Function) -> ca.Function:
    """``F`` and its derivatives compiled to C by CasADi's JIT, as designer does with ``jit``
    (designer.control._transcription.compiled): the NLPs of do-mpc and rockit then call the
    same machine code as designer's."""
    import tempfile

    jit = {"jit": True, "compiler": "shell", "jit_cleanup": True,
           "jit_options": {"flags": ["-O2"], "directory": tempfile.gettempdir() + "/", "cleanup": True,
                           "verbose": False}}
    x, u = ca.SX.sym("x", F.size1_in(0)), ca.SX.sym("u", F.size1_in(1))
    return ca.Function(f"{F.name()}_bench_jit", [x, u], F(x, u), F.name_in(), F.name_out(),
                       {**jit, "der_options": jit})


# -- one solve, three ways -------------------------------------------------------------------
@dataclass(frozen=True)
class Step:
    u: np.ndarray
    X: np.ndarray
    U: np.ndarray
    iterations: int
    success: bool
    status: str
    solver_time: float  # wall time of the nlpsol call alone, s


class Tool:
    """``solve(x, guess)`` -> :class:`Step`; the guess is ``None`` for a cold start."""

    label = ""

    def __init__(self, P: Problem) -> None:
        self.P = P
        t0 = time.perf_counter()
        self._build()
        self.build_time = time.perf_counter() - t0

    def _build(self) -> None:
        raise NotImplementedError

    def reset(self) -> None:
        pass

    def solve(self, x: np.ndarray, guess: tuple[np.ndarray, np.ndarray] | None) -> Step:
        raise NotImplementedError


class Designer(Tool):
    """designer's own controller: it keeps its warm start itself (the same shift as ours)."""

    label = "designer"

    def _build(self) -> None:
        self.ctrl = self.P.controller

    @property
    def build_time(self) -> float:
        return self.P.build

    @build_time.setter
    def build_time(self, _: float) -> None:
        pass  # built with the design, in problem()

    def reset(self) -> None:
        self.ctrl.reset()

    def solve(self, x, guess):
        sol = self.ctrl.solve(x)
        return Step(sol.u, sol.x_pred, sol.u_pred, sol.iterations, sol.success, sol.status, sol.solve_time)


class DoMPC(Tool):
    """do-mpc 5.1.2: discrete model ``x+ = F(x, u)[0]``, ``lterm = scale * F(x, u)[1]``."""

    label = "do-mpc"

    def _build(self) -> None:
        import do_mpc

        P = self.P
        # designer's jit NLP is MX calling the compiled F; its expanded one is SX
        mx = P.jit
        model = do_mpc.model.Model("discrete", "MX" if mx else "SX")
        x = model.set_variable("_x", "x", shape=(P.n, 1))
        u = model.set_variable("_u", "u", shape=(P.m, 1))
        scale = model.set_variable("_tvp", "scale")
        F = compiled(P.F) if mx else P.F
        model.set_rhs("x", F(x, u)[0])
        model.setup()
        # do-mpc replaces the variables at setup: the objective is written in the model's own
        qf = F(model.x["x"], model.u["u"])[1]
        scale = model.tvp["scale"]
        mpc = do_mpc.controller.MPC(model)
        mpc.settings.n_horizon = P.N
        mpc.settings.t_step = P.dt
        mpc.settings.n_robust = 0
        mpc.settings.store_full_solution = False
        mpc.settings.store_lagr_multiplier = False
        mpc.settings.nlpsol_opts = _flat(P.ipopt)
        mpc.set_objective(lterm=scale * qf, mterm=ca.DM(0))
        mpc.set_rterm(u=0.0)  # no penalty on input changes: (6) has none
        mpc.bounds["lower", "_u", "u"] = P.u_lb
        mpc.bounds["upper", "_u", "u"] = P.u_ub
        mpc.bounds["lower", "_x", "x"] = P.x_lb  # do-mpc bounds x_0 too: the start lies inside
        mpc.bounds["upper", "_x", "x"] = P.x_ub
        self._tvp = mpc.get_tvp_template()
        mpc.set_tvp_fun(lambda t: self._tvp)
        mpc.setup()
        mpc.S = _Timed(mpc.S)  # do-mpc's stats have no total time without CasADi's print_time
        self.mpc = mpc
        nx, nu = (P.N + 1) * P.n, P.N * P.m
        size = mpc.opt_x_num.cat.shape[0]
        if size != nx + nu:
            raise RuntimeError(f"do-mpc's decision vector has {size} entries, expected {nx + nu} (x then u)")
        self._nx = nx

    def _set_guess(self, X: np.ndarray, U: np.ndarray) -> None:
        # opt_x is [x_0 ... x_N, u_0 ... u_{N-1}] for a discrete model without algebraic states
        self.mpc.opt_x_num.master = ca.DM(np.concatenate([X.ravel(), U.ravel()]))
        assert np.allclose(np.array(self.mpc.opt_x_num["_x", 1, 0, -1]).ravel(), X[1])

    def solve(self, x, guess):
        P = self.P
        X, U = P.cold_guess(x) if guess is None else guess
        self._set_guess(X, U)
        self.mpc.flags["set_initial_guess"] = True  # set above, through opt_x_num (do-mpc's documented way)
        self._tvp["_tvp", :] = P.scale(X, U)
        self.mpc.make_step(x.reshape(-1, 1))
        w = np.array(self.mpc.opt_x_num.cat).ravel()
        Xs, Us = w[: self._nx].reshape(P.N + 1, P.n), w[self._nx:].reshape(P.N, P.m)
        st = self.mpc.solver_stats
        return Step(Us[0].copy(), Xs, Us, int(st.get("iter_count", -1)), bool(st.get("success", False)),
                    str(st.get("return_status", "")), self.mpc.S.last)


class _Timed:
    """An ``nlpsol`` Function that remembers the wall time of its last call (``last``)."""

    def __init__(self, solver: ca.Function) -> None:
        self._solver = solver
        self.last = float("nan")

    def __call__(self, *args, **kwargs):
        t0 = time.perf_counter()
        try:
            return self._solver(*args, **kwargs)
        finally:
            self.last = time.perf_counter() - t0

    def __getattr__(self, name: str):
        return getattr(self._solver, name)


class Rockit(Tool):
    """rockit: ``set_next``, ``ocp.sum`` of the interval costs, MultipleShooting + fatrop."""

    label = "rockit+fatrop"

    def _build(self) -> None:
        from rockit import MultipleShooting, Ocp

        P = self.P
        ocp = Ocp(T=P.N * P.dt)
        x = ocp.state(P.n)
        u = ocp.control(P.m)
        xf, qf = (compiled(P.F) if P.jit else P.F)(x, u)
        ocp.set_next(x, xf)
        scale = ocp.parameter()
        x0 = ocp.parameter(P.n)
        ocp.add_objective(scale * ocp.sum(qf))
        ocp.subject_to(ocp.at_t0(x) == x0)
        for i in range(P.m):
            if np.isfinite(P.u_lb[i]) or np.isfinite(P.u_ub[i]):
                ocp.subject_to(P.u_lb[i] <= (u[i] <= P.u_ub[i]))
        for i in range(P.n):
            if np.isfinite(P.x_lb[i]) or np.isfinite(P.x_ub[i]):
                ocp.subject_to(P.x_lb[i] <= (x[i] <= P.x_ub[i]), include_first=False)
        ocp.set_value(x0, P.start)
        ocp.set_value(scale, 1.0)
        ocp.method(MultipleShooting(N=P.N))
        ocp.solver("fatrop", {"expand": not P.jit, "structure_detection": "auto", "fatrop": P.fatrop,
                              "print_time": False, "error_on_fail": False})
        Xs = ocp.sample(x, grid="control")[1]
        Us = ocp.sample(u, grid="control-")[1]
        self.fn = ocp.to_function("rockit_mpc", [ocp.value(x0), ocp.value(scale), Xs, Us], [Xs, Us])

    def solve(self, x, guess):
        P = self.P
        X, U = P.cold_guess(x) if guess is None else guess
        t0 = time.perf_counter()
        Xs, Us = self.fn(x, P.scale(X, U), X.T, U.T)
        elapsed = time.perf_counter() - t0
        st = self.fn.stats()
        Xs, Us = np.array(Xs).T.reshape(P.N + 1, P.n), np.array(Us).T.reshape(P.N, P.m)
        return Step(Us[0].copy(), Xs, Us, int(st.get("iter_count", -1)), bool(st.get("success", False)),
                    str(st.get("unified_return_status", st.get("return_status", ""))),
                    elapsed)


TOOLS: dict[str, Callable[[Problem], Tool]] = {"designer": Designer, "do-mpc": DoMPC, "rockit": Rockit}


# -- closed loop -----------------------------------------------------------------------------
@dataclass
class Run:
    scenario: str
    tool: str
    dt: float
    N: int
    build: float = 0.0
    first_u: np.ndarray | None = None
    first_value: float = float("nan")
    first_iterations: int = -1
    first_success: bool = False
    first_status: str = ""
    wall: list[float] = field(default_factory=list)
    cpu: list[float] = field(default_factory=list)
    solver: list[float] = field(default_factory=list)
    iterations: list[int] = field(default_factory=list)
    failed: int = 0
    statuses: set[str] = field(default_factory=set)
    values: list[float] = field(default_factory=list)
    loop_wall: float = 0.0
    loop_cpu: float = 0.0
    final_state: np.ndarray | None = None
    error: str = ""


def closed_loop(tool: Tool, steps: int, progress: bool = True) -> Run:
    """The cold and the first warm solve from the start (reported, not timed), then ``steps``
    steps of the closed loop with ``F`` as the plant."""
    P = tool.P
    run = Run(P.name, tool.label, P.dt, P.N, build=tool.build_time)
    x = P.start.copy()
    tool.reset()
    first = tool.solve(x, None)
    run.first_u, run.first_iterations = first.u, first.iterations
    run.first_success, run.first_status = first.success, first.status
    run.first_value = P.value(first.X, first.U)
    tool.solve(x, P.shifted(first.X, first.U, x) if first.success else None)  # builds the warm solver
    tool.reset()
    plan = None
    bar = tqdm(total=steps, desc=f"{P.name} {tool.label}", unit="step", leave=False, disable=not progress)
    w0, c0 = time.perf_counter(), time.process_time()
    try:
        for _ in range(steps):
            guess = None if plan is None else P.shifted(*plan, x)
            t, c = time.perf_counter(), time.process_time()
            s = tool.solve(x, guess)
            if s.success or plan is None:
                u, plan = s.u, (s.X, s.U)
            else:  # designer's rule on a failed solve: follow the shifted previous plan
                u, plan = guess[1][0], guess
            run.wall.append(time.perf_counter() - t)
            run.cpu.append(time.process_time() - c)
            run.solver.append(s.solver_time)
            run.iterations.append(s.iterations)
            run.failed += not s.success
            if not s.success:
                run.statuses.add(s.status)
            run.values.append(P.value(*plan))
            x = P.plant(x, u)
            bar.update(1)
    finally:
        run.loop_wall, run.loop_cpu = time.perf_counter() - w0, time.process_time() - c0
        run.final_state = x
        bar.close()
    return run


# -- output ----------------------------------------------------------------------------------
def _ms(values: list[float], how) -> str:
    return f"{1e3 * how(values):.0f}" if values else "-"


HEADER = ("| scenario | tool | dt / ms | N | steps | step median / ms | step max / ms | CPU median / ms "
          "| solver median / ms | iterations median (max) | failed | V first | V last | loop wall / s "
          "| loop CPU / s | build / s |")


def table_row(r: Run) -> str:
    if r.error:
        return f"| {r.scenario} | {r.tool} | {1e3 * r.dt:.0f} | {r.N} | failed: {r.error} |" + " |" * 11
    its = f"{np.median(r.iterations):.0f} ({max(r.iterations)})" if r.iterations else "-"
    failed = str(r.failed) + (f" ({', '.join(sorted(r.statuses))})" if r.statuses else "")
    last = f"{r.values[-1]:.3e}" if r.values else "-"
    return (f"| {r.scenario} | {r.tool} | {1e3 * r.dt:.0f} | {r.N} | {len(r.wall)} | {_ms(r.wall, np.median)} "
            f"| {_ms(r.wall, max)} | {_ms(r.cpu, np.median)} | {_ms(r.solver, np.median)} | {its} | {failed} "
            f"| {r.first_value:.6e} | {last} | {r.loop_wall:.1f} | {r.loop_cpu:.1f} | {r.build:.1f} |")


def agreement(runs: list[Run]) -> tuple[list[str], bool]:
    """Lines comparing each tool's first input and value with designer's; and whether all that
    converged agree (a first solve that did not converge is said, not compared)."""
    base = next((r for r in runs if r.tool == "designer" and r.first_u is not None), None)
    if base is None:
        return [], True
    P = problem_cache[base.scenario]
    ref = np.where(np.isfinite(P.u_ub), np.maximum(np.abs(P.u_lb), np.abs(P.u_ub)), 1.0)
    lines, ok = [], True
    for r in runs:
        if r is base or r.first_u is None:
            continue
        du = float(np.max(np.abs(r.first_u - base.first_u) / ref))
        dv = abs(r.first_value - base.first_value) / abs(base.first_value)
        good = du <= AGREEMENT
        converged = r.first_success and base.first_success
        if converged:
            ok &= good
            verdict = "agree" if good else "DISAGREE"
        else:
            late = [f"{q.tool} ({q.first_status})" for q in (r, base) if not q.first_success]
            verdict = f"not compared: {' and '.join(late)} did not converge"
        lines.append(f"{r.scenario}: {r.tool} vs designer, first input {np.array2string(r.first_u, precision=6)} "
                     f"vs {np.array2string(base.first_u, precision=6)}: max difference {du:.1e} of the bound, "
                     f"first value differs by {dv:.1e} (relative): {verdict}")
    return lines, ok


problem_cache: dict[str, Problem] = {}


def _versions() -> str:
    from importlib.metadata import PackageNotFoundError, version

    out = [f"python {platform.python_version()}", f"casadi {ca.__version__}"]
    for pkg in ("do-mpc", "rockit-meco"):
        try:
            out.append(f"{pkg} {version(pkg)}")
        except PackageNotFoundError:
            out.append(f"{pkg} missing")
    load = ""
    try:
        load = ", load average " + " ".join(open("/proc/loadavg", encoding="utf-8").read().split()[:3])
    except OSError:
        pass
    return ", ".join(out) + f"; {_cpu()}, {platform.machine()}{load}"


def _duration(text: str) -> float | None:
    if text == "full":
        return None
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--duration takes seconds or 'full', got {text!r}") from None
    if not (value > 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"--duration must be a positive number of seconds, got {text!r}")
    return value


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--vehicle", choices=(*SCENARIOS, "all"), default="all", help="paper scenario (default all)")
    p.add_argument("--duration", type=_duration, default=5.0,
                   help="simulated seconds of each closed loop, or 'full' for the scenario's own (default 5)")
    p.add_argument("--tools", default="designer,do-mpc,rockit",
                   help="comma-separated subset of designer,do-mpc,rockit")
    p.add_argument("--new-vehicles", choices=("yes", "no"), default="yes",
                   help=f"also time designer on {' and '.join(NEW_VEHICLES)} (default yes)")
    p.add_argument("--new-duration", type=_duration, default=5.0, help="simulated seconds for those (default 5)")
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    tools = [t.strip() for t in args.tools.split(",") if t.strip()]
    unknown = sorted(set(tools) - set(TOOLS))
    if unknown or not tools:
        p.error(f"--tools: unknown {unknown or 'empty list'}; choose from {', '.join(TOOLS)}")
    try:
        if "do-mpc" in tools:
            import do_mpc  # noqa: F401
        if "rockit" in tools:
            import rockit  # noqa: F401
    except ImportError as exc:
        print(f"error: {exc.name} is not installed in this environment; install the benchmark's own with: {INSTALL}",
              file=sys.stderr)
        return 2

    print(_versions(), flush=True)
    names = list(SCENARIOS) if args.vehicle == "all" else [args.vehicle]
    runs: list[Run] = []
    notes: list[str] = []
    ok = True
    interrupted = False
    try:
        for name in names:
            P = problem_cache[name] = problem(SCENARIOS[name].name)
            duration = P.duration if args.duration is None else args.duration
            steps = max(1, int(round(duration / P.dt)))
            print(f"\n{name}: dt = {P.dt} s, N = {P.N}, {steps} steps ({duration:g} s), start {P.start.tolist()}",
                  flush=True)
            if P.ipopt != P.ipopt_cold:
                notes.append(f"{name}: designer's cold and warm Ipopt options differ; do-mpc gets the warm ones")
            if P.fatrop_dropped:
                notes.append(f"{name}: fatrop has no {', '.join(P.fatrop_dropped)} (Ipopt options of the model file); "
                             f"rockit+fatrop runs at tol {P.fatrop.get('tol')} without them")
            these = []
            for label in tools:
                try:
                    tool = TOOLS[label](P)
                    r = closed_loop(tool, steps, progress=not args.no_progress)
                except KeyboardInterrupt:
                    raise
                except Exception as exc:  # a tool that cannot solve the problem is a result, not a crash
                    r = Run(name, TOOLS[label].label, P.dt, P.N, error=str(exc).strip().splitlines()[-1][:120])
                these.append(r)
                print(table_row(r), flush=True)
            lines, good = agreement(these)
            ok &= good
            for line in lines:
                print("  " + line)
            runs += these
        if args.new_vehicles == "yes":
            for name in NEW_VEHICLES:
                P = problem_cache[name] = problem(name, {})
                duration = P.duration if args.new_duration is None else args.new_duration
                steps = max(1, int(round(duration / P.dt)))
                print(f"\n{name} (proposed settings): dt = {P.dt:g} s, N = {P.N}, {steps} steps", flush=True)
                r = closed_loop(Designer(P), steps, progress=not args.no_progress)
                print(table_row(r), flush=True)
                runs.append(r)
    except KeyboardInterrupt:
        interrupted = True
        print("\ninterrupted: the table holds the runs that finished", file=sys.stderr)
    print("\n" + HEADER)
    print("|" + "---|" * HEADER.count(" | ") + "---|")
    for r in runs:
        print(table_row(r))
    for note in notes:
        print("note: " + note)
    if interrupted:
        return 130
    if not ok:
        print("the tools disagree on the first input of the same problem", file=sys.stderr)
        return 3
    return 0


if __name__ == "__main__":
    sys.exit(main())
