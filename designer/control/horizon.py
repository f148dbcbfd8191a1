"""A horizon shown to work: the decrease of the optimal value along closed loops.

The paper leaves the minimal horizon open (Section 6: "there is no generalizable estimate
of the minimum prediction horizon").  Relaxed dynamic programming (Grüne and Pannek,
*Nonlinear Model Predictive Control*, ch. 6; theory note, Section 12) gives a computable
certificate along a closed loop: where

    a_k = (V(x_k) - V(x_{k+1})) / l_k > 0,   l_k = integral of the stage cost (7) over step k,

at every step, the optimal value is a Lyapunov function along that run.  With ``tau = 0``
the dilation maps solutions of the homogeneous approximation to solutions and the cost is
homogeneous of degree ``d``, so ``a`` is constant along dilation orbits: closed loops of the
approximation from its homogeneous unit sphere ``sum |x_i|^(d/r_i) = 1`` cover a whole
neighbourhood of the setpoint; closed loops of the true system from a small sphere, and
from the user's start, check what the approximation leaves out.

:func:`horizon_search` tries horizons ``N`` from short to long and returns, per horizon,
the smallest ``a`` over all samples and whether the user's closed loop parked.  The closed
loops of one horizon are independent: they run in parallel on Dask's distributed scheduler
(:func:`designer.control.horizon.horizon_search` with ``scheduler``), or in this process
(``scheduler=None``), with the same numbers either way.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Sequence

import numpy as np
import sympy as sp

from ..errors import SettingsError
from .settings import PLANT_TOLERANCE

__all__ = ["HorizonTrial", "HorizonSearch", "LoopTask", "horizon_search", "run_loop", "sphere_points"]

#: Steps of a closed loop from a sphere point (the decrease is read along these).
SPHERE_STEPS = 30
#: Values below this fraction of ``V(0)`` are at the solver's accuracy: their decrease is not read.
VALUE_FLOOR = 1e-10


@dataclass(frozen=True)
class LoopTask:
    """One closed loop of a search, as plain data (it travels to a Dask worker).

    Attributes
    ----------
    kind: ``"approximation"`` (the homogeneous approximation from its unit sphere),
        ``"sphere"`` (the true system from a small sphere) or ``"start"`` (the user's start).
    model: the system simulated and controlled (a :class:`~designer.model.Model` with drift).
    cost: the stage cost (7) in its states and inputs.
    settings: the controller settings (the horizon under test).
    start: absolute start state, one value per state.
    duration: simulated seconds.
    tolerances: settling tolerances (``"start"`` loops), ``((name, tol), ...)``.
    plant_tolerance: the simulated plant's absolute tolerance (``"start"`` loops: the design's).
    """

    kind: str
    model: Any
    cost: Any
    settings: Any
    start: tuple[float, ...]
    duration: float
    tolerances: tuple[tuple[str, float], ...] = ()
    plant_tolerance: float = PLANT_TOLERANCE


@dataclass(frozen=True)
class LoopResult:
    """What one closed loop of a search showed.

    Attributes
    ----------
    kind, start: as in the task.
    min_decrease: ``min_k a_k`` over the steps whose value is above the floor (``None``
        when no step was read).
    steps, failed_steps: steps run and solves that did not converge.
    failed_read_steps: those of them at steps whose value is above the floor, where the
        decrease is read (below it, at the solver's accuracy, a failed solve is no evidence
        against the horizon: ``designer design`` counts those after settling apart too).
    value_ratio: ``V(last) / V(0)``.
    settled, settling_time: for ``"start"`` loops, whether the run parked and when.
    """

    kind: str
    start: tuple[float, ...]
    min_decrease: float | None
    steps: int
    failed_steps: int
    value_ratio: float | None
    settled: bool | None = None
    settling_time: float | None = None
    failed_read_steps: int = 0

    def to_dict(self) -> dict:
        out = {k: getattr(self, k) for k in self.__dataclass_fields__}
        # the approximation's loops start in its own coordinates, the others in the model's states
        out["start_in"] = "the approximation's privileged coordinates" if self.kind == "approximation" else "states"
        return out


def decrease_ratios(V: np.ndarray, stage: np.ndarray) -> np.ndarray:
    """``a_k = (V_k - V_{k+1}) / l_k`` for the steps with ``V_k`` above the value floor.

    >>> decrease_ratios(np.array([4.0, 2.0, 1.0]), np.array([2.0, 1.0, 0.5]))
    array([1., 1.])
    """
    V = np.asarray(V, float)
    stage = np.asarray(stage, float)
    if V.size < 2:
        return np.empty(0)
    l = stage[: V.size - 1]
    keep = (V[:-1] > VALUE_FLOOR * V[0]) & (l > 0)
    return (V[:-1][keep] - V[1:][keep]) / l[keep]


def run_loop(task: LoopTask) -> LoopResult:
    """Run one closed loop of a search and read its decrease (a Dask task: pure, no I/O)."""
    from .controller import build_controller
    from .simulation import simulate

    ctrl = build_controller(task.model, task.cost, task.settings)
    res = simulate(
        ctrl, np.asarray(task.start, float), task.duration, progress=False,
        tolerances=task.tolerances or None, substeps=10, plant_tolerance=task.plant_tolerance,
    )
    if res.interrupted:  # Ctrl-C: a part of a loop is no evidence; the search stops (horizon_search)
        raise KeyboardInterrupt
    stage = np.array([float(ctrl.F(x, u)[1]) for x, u in zip(res.x[:-1], res.u)])
    a = decrease_ratios(res.V, stage)
    read = res.V > VALUE_FLOOR * res.V[0] if res.V.size else np.zeros(0, bool)
    return LoopResult(
        kind=task.kind,
        start=task.start,
        min_decrease=float(a.min()) if a.size else None,
        steps=int(res.u.shape[0]),
        failed_steps=res.failures,
        failed_read_steps=int(np.sum(~res.success & read)),
        value_ratio=float(res.V[-1] / res.V[0]) if res.V.size and res.V[0] > 0 else None,
        settled=res.settled if task.kind == "start" else None,
        settling_time=res.settling_time if task.kind == "start" else None,
    )


def sphere_points(r: Sequence[object], d: object, count: int, *, radius: float = 1.0, seed: int = 0) -> np.ndarray:
    """``count`` points on the homogeneous sphere ``sum |x_i|^(d/r_i) = radius^d``.

    Random directions (seeded, so that a search is repeatable) are moved onto the sphere
    along their dilation orbit ``x_i -> lambda^(r_i) x_i``.

    >>> p = sphere_points([1, 2, 1], 4, 3)
    >>> np.allclose((np.abs(p) ** (4 / np.array([1, 2, 1]))).sum(axis=1), 1)
    True
    """
    r = np.array([float(x) for x in r])
    d = float(d)
    rng = np.random.default_rng(seed)
    w = rng.standard_normal((count, r.size))
    level = (np.abs(w) ** (d / r)).sum(axis=1)
    lam = radius * level ** (-1.0 / d)
    return (lam[:, None] ** r[None, :]) * w


class _Stopped(KeyboardInterrupt):
    """A Ctrl-C during one horizon's closed loops, with the loops that had finished."""

    def __init__(self, loops: tuple) -> None:
        super().__init__()
        self.loops = loops


@dataclass(frozen=True)
class HorizonTrial:
    """The closed loops of one horizon.

    Attributes
    ----------
    horizon: ``N`` (intervals); ``T = N dt`` is :attr:`time`.
    dt: sampling time.
    loops: one :class:`LoopResult` per closed loop.
    complete: every closed loop of the horizon ran; ``False`` for the one a Ctrl-C stopped
        (its finished loops are kept, and it is not called stabilizing).
    """

    horizon: int
    dt: float
    loops: tuple[LoopResult, ...]
    complete: bool = True

    @property
    def time(self) -> float:
        return self.horizon * self.dt

    @property
    def min_decrease(self) -> float | None:
        values = [lp.min_decrease for lp in self.loops if lp.min_decrease is not None]
        return min(values) if values else None

    @property
    def parked(self) -> bool | None:
        starts = [lp.settled for lp in self.loops if lp.kind == "start"]
        return all(starts) if starts else None

    @property
    def failed_read_steps(self) -> int:
        """Failed solves where the decrease is read (the value above the floor), over all loops."""
        return sum(lp.failed_read_steps for lp in self.loops)

    @property
    def stabilizing(self) -> bool:
        """Every sample's value fell by a fraction of the stage cost at every step, no solve
        failed while the value was above the floor, and the user's closed loop parked."""
        a = self.min_decrease
        return (
            self.complete and a is not None and a > 0 and self.parked is not False
            and self.failed_read_steps == 0 and len(self.loops) > 0
        )

    def to_dict(self) -> dict:
        return {
            "horizon": self.horizon,
            "time": self.time,
            "min_decrease": self.min_decrease,
            "parked": self.parked,
            "stabilizing": self.stabilizing,
            "failed_read_steps": self.failed_read_steps,
            "samples": sum(1 for lp in self.loops if lp.kind == "approximation"),  # per kind, as --samples
            "loops_run": len(self.loops),
            "complete": self.complete,
            "loops": [lp.to_dict() for lp in self.loops],
        }


@dataclass(frozen=True)
class HorizonSearch:
    """The result of :func:`horizon_search`.

    Attributes
    ----------
    trials: the horizons tried, shortest first.
    shortest: the shortest stabilizing horizon ``N``, or ``None`` if none was found.
    interrupted: the search was stopped (Ctrl-C); ``trials`` holds what ran.
    """

    trials: tuple[HorizonTrial, ...]
    shortest: int | None
    interrupted: bool = False
    model: str = ""
    notes: tuple[str, ...] = field(default=())

    def to_dict(self) -> dict:
        return {
            "model": self.model,
            "shortest": self.shortest,
            "shortest_time": None if self.shortest is None else self.shortest * self.trials[0].dt,
            "interrupted": self.interrupted,
            "trials": [t.to_dict() for t in self.trials],
            "notes": list(self.notes),
        }

    def verdict(self, duration: float | None = None) -> str:
        """The outcome in words: the shortest stabilizing horizon, or why there is none and what to
        try (``duration``: the run's, said with the advice of a longer one)."""
        if self.shortest is not None:
            return f"shortest stabilizing horizon: N = {self.shortest} (T = {self.shortest * self.trials[0].dt:g} s)"
        if self.interrupted:
            return "interrupted before a stabilizing horizon was found"
        decreasing = [t.horizon for t in self.trials
                      if t.min_decrease is not None and t.min_decrease > 0 and not t.failed_read_steps and t.parked is False]
        if decreasing:
            run = "" if duration is None else f", now {duration:g} s"
            return (f"no stabilizing horizon up to the longest tried; N = {decreasing[0]} lowered the value at every "
                    f"step but its closed loop did not park within the run: try a longer run (--duration{run})")
        return ("no stabilizing horizon up to the longest tried: try longer ones (--horizons) or a larger dt "
                "(a longer horizon time T = N dt)")

    def plot(self):
        """The smallest decrease ratio per horizon time, parked or not marked (a Matplotlib figure)."""
        from ..products.plots import plot_horizon_search

        return plot_horizon_search(self)


def _approximation(analysis) -> tuple[Any, sp.Expr, tuple, object]:
    """The homogeneous approximation as a model with drift, its cost, ``r`` and ``d``."""
    from ..model import Model

    ext = getattr(analysis, "extension", None)
    hp = ext.homogeneity if ext is not None else analysis.homogeneity
    cost = ext.stage_cost if ext is not None else analysis.stage_cost
    model = Model(
        name=f"{analysis.model.name} (homogeneous approximation)",
        states=tuple(hp.states),
        inputs=tuple(hp.inputs),
        parameters=analysis.model.parameters,
        f=sp.ImmutableMatrix(hp.h),
    )
    return model, cost.expression, tuple(hp.r), cost.d


def _true_points(analysis, control, points_z: np.ndarray) -> np.ndarray:
    """Points given in privileged coordinates (and velocities), as states of the true system."""
    ext = getattr(analysis, "extension", None)
    if ext is None:  # a system with drift: its states are the coordinates of the approximation
        return points_z + np.array([float(v) for v in control.setpoint])
    pc = analysis.coordinates
    q_of_z = sp.lambdify(pc.symbols, [control.numeric(e) for e in pc.q_of_z], "numpy")
    n = len(pc.symbols)
    out = []
    for z in points_z:
        q = np.array(q_of_z(*z[:n]), dtype=float)
        out.append(np.concatenate([q, z[n:]]))
    return np.array(out)


def loop_tasks(design, horizon: int, *, samples: int, radius: float, seed: int) -> list[LoopTask]:
    """The closed loops that test horizon ``N``: the approximation from its unit sphere, the
    true system from a sphere of ``radius``, and the design's start."""
    settings = replace(design.settings.controller, horizon=int(horizon))
    approx, approx_cost, r, d = _approximation(design.analysis)
    control = design.control_model
    dt = settings.dt
    steps = SPHERE_STEPS * dt
    tasks = []
    # the bounds of the inputs are not those of the approximation's scaling argument: drop them
    free = replace(settings, input_bounds=(), state_bounds=())
    for p in sphere_points(r, d, samples, seed=seed):
        tasks.append(LoopTask("approximation", approx, approx_cost, free, tuple(map(float, p)), steps))
    small = _true_points(design.analysis, control, sphere_points(r, d, samples, radius=radius, seed=seed + 1))
    for p in small:
        tasks.append(LoopTask("sphere", control, design.cost, settings, tuple(map(float, p)), steps))
    names = [s.name for s in control.states]
    start = dict(design.start)
    x0 = tuple(float(start.get(nm, float(p))) for nm, p in zip(names, control.setpoint))
    tol = design.settings.closed_loop.state_tolerances
    tasks.append(LoopTask("start", control, design.cost, settings, x0, design.duration, tol,
                          design.settings.closed_loop.plant_tolerance))
    return tasks


def horizon_search(
    design,
    horizons: Sequence[int],
    *,
    samples: int = 4,
    radius: float = 0.1,
    seed: int = 0,
    scheduler: str | None | object = None,
    workers: int = 2,
    stop_at_first: bool = True,
    progress: Callable[[int, int, str], None] | None = None,
) -> HorizonSearch:
    """Search the shortest stabilizing horizon among ``horizons`` (numbers of intervals).

    Parameters
    ----------
    design: a :class:`designer.Design` (model, cost, controller settings, start).
    horizons: the ``N`` to try, in increasing order.
    samples: sphere points per kind (approximation, true system).
    radius: radius of the true system's sphere (homogeneous norm).
    seed: seed of the sphere points (the search is repeatable).
    scheduler: ``None`` runs the loops in this process; ``"local"`` starts a Dask
        ``LocalCluster`` with ``workers`` processes; an address (``tcp://host:8786``) or a
        ``distributed.Client`` uses an existing cluster.
    stop_at_first: stop at the first stabilizing horizon.
    progress: ``progress(done, total, label)`` after each closed loop.

    Ctrl-C stops the search and returns what ran (``interrupted=True``).
    """
    horizons = [int(h) for h in horizons]
    if not horizons or any(h < 1 for h in horizons) or sorted(horizons) != horizons:
        raise SettingsError(f"horizons must be positive numbers of intervals in increasing order, got {horizons}.")
    if int(samples) != samples or samples < 1:
        raise SettingsError(f"samples must be a positive integer, got {samples!r}.")
    if not (radius > 0 and math.isfinite(radius)):
        raise SettingsError(f"the radius of the sphere must be positive, got {radius!r}.")
    total = len(horizons) * (2 * samples + 1)
    done = 0
    trials: list[HorizonTrial] = []
    shortest = None
    interrupted = False
    with _executor(scheduler, workers) as run_all:
        try:
            for N in horizons:
                tasks = loop_tasks(design, N, samples=samples, radius=radius, seed=seed)

                def tick(label: str) -> None:
                    nonlocal done
                    done += 1
                    if progress:
                        progress(done, total, label)

                try:
                    loops = run_all(tasks, lambda t: tick(f"N = {N}: {t.kind}"))
                except _Stopped as stopped:  # the loops that finished before the Ctrl-C are kept
                    if stopped.loops:
                        trials.append(HorizonTrial(N, design.settings.controller.dt, stopped.loops, complete=False))
                    raise
                trial = HorizonTrial(N, design.settings.controller.dt, tuple(loops))
                trials.append(trial)
                if trial.stabilizing and shortest is None:
                    shortest = N
                    if stop_at_first:
                        break
        except KeyboardInterrupt:
            interrupted = True
    return HorizonSearch(tuple(trials), shortest, interrupted, model=design.model.name)


def _quiet_cancellations() -> None:
    """On a worker of the search's own LocalCluster: no warning per task cancelled by Ctrl-C."""
    import logging

    logging.getLogger("distributed.worker.state_machine").setLevel(logging.ERROR)


class _executor:
    """``run_all(tasks, on_done) -> results in task order``, in this process or on Dask."""

    def __init__(self, scheduler, workers: int) -> None:
        self.scheduler, self.workers = scheduler, workers
        self.client = self.cluster = None

    def __enter__(self):
        if self.scheduler is None:
            return self._serial
        try:
            from distributed import Client, LocalCluster
        except ImportError as exc:  # pragma: no cover - a dependency of the package
            raise SettingsError("the parallel search needs dask.distributed: pip install 'dask[distributed]'.") from exc
        if self.scheduler == "local":
            import signal
            import sys

            # processes, one thread each: CasADi and Ipopt hold the GIL.  Started with SIGINT
            # ignored, which they inherit (Python then installs no KeyboardInterrupt handler):
            # a Ctrl-C at the terminal reaches the whole process group, and each worker printed
            # its traceback; here it interrupts the search, which cancels their loops
            previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
            # multiprocessing's resource tracker, started here with these interpreter flags,
            # cleans up after a worker stopped inside a solve; its notice of that is not for users
            options = list(sys.warnoptions)
            sys.warnoptions.append("ignore:resource_tracker:UserWarning")
            try:
                self.cluster = LocalCluster(n_workers=self.workers, threads_per_worker=1, processes=True,
                                            dashboard_address=None)
            except RuntimeError as exc:
                # its workers are new processes that import the main script again: unguarded, the
                # script's search starts once more in each, and the nannies fail (a trial's script)
                raise SettingsError(
                    f"the search's LocalCluster could not start its worker processes ({str(exc).rstrip('.')}). They import "
                    "the main script again: call horizon_search under `if __name__ == \"__main__\":` "
                    "(docs/choosing-settings.md), or pass scheduler=None for a serial search."
                ) from None
            finally:
                signal.signal(signal.SIGINT, previous)
                sys.warnoptions[:] = options
            self.client = Client(self.cluster)
            # Ctrl-C cancels the loops still running; our own workers need not log each cancellation
            self.client.run(_quiet_cancellations)
        elif isinstance(self.scheduler, str):
            try:
                self.client = Client(self.scheduler, timeout=10)
            except OSError as exc:
                raise SettingsError(f"cannot reach the Dask scheduler at {self.scheduler}: {exc}.") from None
        else:
            self.client = self.scheduler
        return self._dask

    def __exit__(self, *exc) -> None:
        if self.cluster is not None:
            import logging

            # a worker inside a solve cannot answer the close, and is stopped: said by the
            # search's interrupted result, not by the nanny's warnings
            logging.getLogger("distributed").setLevel(logging.CRITICAL)
            self.client.close()
            self.cluster.close()
        elif self.client is not None and isinstance(self.scheduler, str):
            self.client.close()

    @staticmethod
    def _serial(tasks, on_done):
        out = []
        try:
            for t in tasks:
                out.append(run_loop(t))
                on_done(t)
        except KeyboardInterrupt:
            raise _Stopped(tuple(out)) from None
        return out

    def _dask(self, tasks, on_done):
        from distributed import as_completed

        futures = self.client.map(run_loop, tasks, pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        out: list[LoopResult | None] = [None] * len(tasks)
        try:
            for fut in as_completed(futures):
                out[index[fut.key]] = fut.result()
                on_done(tasks[index[fut.key]])
        except KeyboardInterrupt:
            self.client.cancel(futures)
            raise _Stopped(tuple(lp for lp in out if lp is not None)) from None
        return out
