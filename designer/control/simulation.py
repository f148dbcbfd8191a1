"""Closed-loop simulation of an :class:`~designer.control.controller.MPCController`.

At each sampling instant the controller solves (6) for the measured state and its
first input is held for one interval; the plant (the controller's own model) is
integrated accurately over that interval (CVODES at tight tolerances, or fine
RK4), with the state recorded on a fine grid inside the interval.  Two times are read
off that fine grid:

* the paper's figure (Section 5): the *first* time the pose is reached to a given
  accuracy (by default 1 mm on the declared position and 1 degree on the heading);
* the *settling time*: from when on every state of the controlled system stays within
  its tolerance of the setpoint until the end (by default 1 mm for lengths, 1 degree for
  angles, and a speed by what it moves: 1 mm/s, 1 degree per second at unit rate;
  :func:`default_tolerances`).  A run that never settles
  did not park.

The result is a frozen :class:`SimulationResult` of NumPy arrays with
``save``/``load`` (``.npz`` plus JSON metadata, and a CSV of the samples) and
``plot`` methods returning Matplotlib figures.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Mapping, Sequence

import casadi as ca
import numpy as np

from ._transcription import rk4
from ._sigint import _SigintWatch
from ._tolerances import ANGLE_TOLERANCE, LENGTH_TOLERANCE, default_accuracy, default_tolerances
from ._fallbacks import CONTINUED, KEPT_SHIFT_STATUS, REST_STATUS, VALUE_STEP_TOLERANCE, bound_margin
from .controller import MPCController
from .settings import PLANT_RELATIVE_TOLERANCE, PLANT_TOLERANCE
from ..errors import DomainError, SettingsError

__all__ = [
    "ANGLE_TOLERANCE", "LENGTH_TOLERANCE", "STALL_FALL", "VALUE_RISE_TOLERANCE", "VALUE_STEP_TOLERANCE",
    "SimulationResult", "default_accuracy", "default_tolerances", "first_accuracy_time", "settling_time",
    "simulate", "stalled_since", "value_increase", "value_rises",
]


#: Largest rise of the value function between two steps, relative to V(0), still read as
#: falling: a rise below that is round-off at the level the value has fallen to.
VALUE_RISE_TOLERANCE = 1e-9
#: A run that did not park has stalled where its value fell by less than this over its last
#: quarter or more (an off-axle trailer held 0.17 m off for 50 s of 60): running longer won't help.
STALL_FALL = 1e-3
#: Decimals the sampling instants ``k dt`` are rounded to (a picosecond: far below any dt).
TIME_DECIMALS = 12


def stalled_since(t: np.ndarray, V: np.ndarray) -> float | None:
    """The earliest sampling time from which the value fell by less than :data:`STALL_FALL`
    to the end, when that is a quarter of the run or more (else ``None``).

    >>> stalled_since(np.arange(9.0), np.array([9.0, 5, 2, 1, 1, 1, 1, 1]))
    3.0
    """
    V = np.asarray(V, dtype=float)
    if V.size < 4 or not V[-1] > 0:
        return None
    moved = np.nonzero(V[-1] < (1 - STALL_FALL) * V)[0]  # samples from which it still fell enough
    k = int(moved[-1]) + 1 if moved.size else 0
    return float(t[k]) if V.size - k >= max(4, V.size / 4) else None


@dataclass(frozen=True)
class SimulationResult:
    """A closed-loop run.

    Attributes
    ----------
    t: sampling instants, shape ``(K + 1,)``.
    x: states at the sampling instants, ``(K + 1, n)``.
    u: applied inputs, ``(K, m)``.
    V: optimal value of (6) at each sampling instant, ``(K,)``.
    iterations: solver iterations per step, ``(K,)``.
    solve_time: solver wall time per step (s), ``(K,)``.
    success: whether each solve converged, ``(K,)``; a failed step applied the
        previous plan shifted by one interval.
    status: solver return status per step.
    fine_t, fine_x: the plant's trajectory on the fine grid inside the intervals.
    first_accuracy_time: first time on the fine grid with every watched state within
        its tolerance of the setpoint (``None`` if never reached): the paper's figure.
    accuracy: the watched states and their tolerances.
    settling_time: from this time on the fine grid every state stays within its tolerance
        (``tolerances``) until the end of the run; ``None``: the run did not settle.
    tolerances: every state with its tolerance for :attr:`settling_time`.
    pose: position and heading names (``(x, y, heading)``, entries ``None`` where the model
        declares none), for the path plot.
    state_names, input_names: variable names.
    setpoint: numeric setpoint.
    wall_time: wall time of the whole run (s).
    interrupted: the run was stopped early (KeyboardInterrupt); arrays are partial.
    metadata: model name, settings and other descriptive data (JSON-able).
    restarts: alternative initial guesses solved per step (settings ``restarts``), ``(K,)``.
    restarted: whether a step applied the plan of one of them, ``(K,)``.
    velocities: the states driven by the inputs alone (the second-order extension's ``v``),
        plotted apart from the configuration.
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    V: np.ndarray
    iterations: np.ndarray
    solve_time: np.ndarray
    success: np.ndarray
    status: tuple[str, ...]
    fine_t: np.ndarray
    fine_x: np.ndarray
    first_accuracy_time: float | None
    accuracy: tuple[tuple[str, float], ...]
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    setpoint: np.ndarray
    wall_time: float
    interrupted: bool = False
    metadata: Mapping[str, object] = field(default_factory=dict)
    settling_time: float | None = None
    tolerances: tuple[tuple[str, float], ...] = ()
    pose: tuple[str | None, str | None, str | None] = (None, None, None)
    restarts: np.ndarray | None = None
    restarted: np.ndarray | None = None
    velocities: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        # runs saved before restarts existed, and results built by hand, had none
        K = self.u.shape[0]
        if self.restarts is None:
            object.__setattr__(self, "restarts", np.zeros(K, dtype=int))
        if self.restarted is None:
            object.__setattr__(self, "restarted", np.zeros(K, dtype=bool))

    @property
    def dt(self) -> float | None:
        """The sampling time (the spacing of :attr:`t`)."""
        return float(self.t[1] - self.t[0]) if self.t.size > 1 else None

    def tolerance_groups(self) -> dict[float, list[str]]:
        """The watched states by tolerance, ``{0.01: ["x", "y"], 0.0175: ["phi"]}``, in state order."""
        groups: dict[float, list[str]] = {}
        for name, tol in self.tolerances:
            groups.setdefault(tol, []).append(name)
        return groups

    @property
    def settled(self) -> bool:
        """Whether every state stayed within its tolerance from :attr:`settling_time` on, for one
        sampling interval at least (inside only for the last 0.15 s of a 1 s step is not parked)."""
        return self.settling_time is not None and bool(self.t[-1] - self.settling_time >= (self.dt or 0) * (1 - 1e-9))

    def pose_settling_time(self) -> float | None:
        """From when on the watched pose (:attr:`accuracy`) stays inside its tolerance to the end:
        where that is after :attr:`first_accuracy_time`, the pose first passed through."""
        idx = [self.state_names.index(name) for name, _ in self.accuracy]
        return settling_time(self.fine_t, self.fine_x, idx, [tol for _, tol in self.accuracy], self.setpoint)

    def out_of_tolerance(self) -> dict[str, tuple[float, float]]:
        """The states outside their tolerance at the end: ``{name: (|deviation|, tolerance)}``."""
        if not self.x.size:
            return {}
        names = list(self.state_names)
        dev = np.abs(self.x[-1] - self.setpoint)
        return {nm: (float(dev[names.index(nm)]), tol) for nm, tol in self.tolerances if dev[names.index(nm)] >= tol}

    def value_increase(self) -> tuple[float | None, int | None]:
        """The largest one-step rise of the value relative to ``V(0)``, and its step
        (:func:`value_increase` of :attr:`V`)."""
        return value_increase(self.V)

    def value_rises(self, after_settling: bool = False) -> tuple[int, float | None, int | None]:
        """The steps at which the value rose (:func:`value_rises` of :attr:`V`) until the run
        settled (all of them if it did not), or with ``after_settling`` those after it."""
        later = self.t[1:self.V.size]
        if self.settling_time is None:
            until = np.ones(later.size, bool)
        else:
            until = later <= self.settling_time
        return value_rises(self.V, where=~until if after_settling else until)

    def value_climb_after_settling(self) -> float | None:
        """``V`` at the end over its lowest after the run settled: the net climb that single
        steps, each small, add up to (a wheel-speed robot: 67 rises of at most 2.5 times, and
        8e7 times from its lowest to its end); ``None`` where it did not settle."""
        if self.settling_time is None or not self.V.size:
            return None
        after = self.V[self.t[:self.V.size] >= self.settling_time]
        low = float(np.min(after)) if after.size else 0.0
        return float(after[-1] / low) if low > 0 else None

    @property
    def value_falls(self) -> bool:
        """The value fell at every step until the run settled: no step ends above ``1 +``
        ``VALUE_STEP_TOLERANCE`` times the value before it (relaxed dynamic programming,
        step by step).  Once every state stays inside its tolerance the rises are reported
        apart (``value_rises(after_settling=True)``): the chained form of 4 states rises by up
        to 20 % there, at 10^-70 of ``V(0)``.
        The paper's looser sense, no rise above :data:`VALUE_RISE_TOLERANCE` ``V(0)``, is
        :meth:`value_increase`."""
        return self.value_rises()[0] == 0

    # -- summaries ------------------------------------------------------------
    @property
    def failures(self) -> int:
        """Number of steps whose solve did not converge."""
        return int(np.count_nonzero(~self.success))

    @property
    def failures_after_settling(self) -> int:
        """Failed solves from states after the run settled (0 if it did not): in the end game,
        at the solver's accuracy, where the applied fallback plan no longer matters for parking."""
        if self.settling_time is None:
            return 0
        return int(np.count_nonzero(~self.success & (self.t[:self.success.size] >= self.settling_time)))

    def summary(self) -> dict[str, object]:
        """Numbers that describe the run (JSON-able)."""
        st = self.solve_time
        rises, rise_factor, rise_step = self.value_rises()
        return {
            "steps": int(self.u.shape[0]),
            "duration": float(self.t[-1] - self.t[0]) if self.t.size else 0.0,
            "first_accuracy_time": self.first_accuracy_time,
            "pose_settling_time": self.pose_settling_time(),  # from when on the pose alone stays inside
            "settled": self.settled,
            "settling_time": self.settling_time,
            "out_of_tolerance": {k: {"deviation": d, "tolerance": tol} for k, (d, tol) in self.out_of_tolerance().items()},
            "value_increase_max": self.value_increase()[0],
            "value_falls": rises == 0,  # value_falls, from the rises counted above
            "value_rise_steps": rises,
            "value_rise_factor_max": rise_factor,
            "value_rise_time": None if rise_step is None else float(self.t[rise_step + 1]),
            "value_rise_steps_after_settling": self.value_rises(after_settling=True)[0],
            "value_climb_after_settling": self.value_climb_after_settling(),
            "value_stalled_since": None if self.settled else stalled_since(self.t, self.V),
            "final_value": float(self.V[-1]) if self.V.size else None,
            "final_state": dict(zip(self.state_names, map(float, self.x[-1]))) if self.x.size else {},
            "wall_time": self.wall_time,
            "solve_time_median": float(np.median(st)) if st.size else None,
            "solve_time_max": float(np.max(st)) if st.size else None,
            # the first solve runs from rest, before the plant waits for an input: real time
            # is a property of the steps after it
            "first_solve_time": float(st[0]) if st.size else None,
            "step_time_max": float(np.max(st[1:])) if st.size > 1 else None,
            "steps_over_dt": int(np.count_nonzero(st[1:] > self.dt)) if st.size > 1 and self.dt else 0,
            "iterations_median": float(np.median(self.iterations)) if st.size else None,
            "iterations_max": int(np.max(self.iterations)) if st.size else None,
            "failed_steps": self.failures,
            "failed_steps_after_settling": self.failures_after_settling,
            "restart_steps": int(np.count_nonzero(self.restarts)),
            "restart_solves": int(np.sum(self.restarts)),
            "restarted_steps": int(np.count_nonzero(self.restarted)),
            "shift_kept_steps": sum(1 for st_ in self.status if st_ == KEPT_SHIFT_STATUS),
            "rest_steps": sum(1 for st_ in self.status if st_ == REST_STATUS),
            "continued_steps": sum(1 for st_ in self.status if CONTINUED in st_),
            "interrupted": self.interrupted,
        }

    def __repr__(self) -> str:
        # one line at the end of a notebook cell: the arrays are the attributes (a trial's repr was 50 KB)
        return f"<SimulationResult of {self.metadata.get('model', '?')}: {self}>"

    def __str__(self) -> str:
        s = self.summary()
        t = s["first_accuracy_time"]
        acc = "not reached" if t is None else f"{t:.3f} s"
        settle = "did not settle" if s["settling_time"] is None else f"settled at {s['settling_time']:.3f} s"
        if not s["steps"]:
            return f"closed loop: no step, wall {s['wall_time']:.1f} s" + (" (interrupted)" if s["interrupted"] else "")
        return (
            f"closed loop: {s['steps']} steps over {s['duration']:.2f} s, {settle}, first accuracy {acc}, final value "
            f"{s['final_value']:.3e}, wall {s['wall_time']:.1f} s, solve median {s['solve_time_median'] * 1e3:.1f} ms "
            f"max {s['solve_time_max'] * 1e3:.1f} ms, failed steps {s['failed_steps']}"
            + (" (interrupted)" if s["interrupted"] else "")
        )

    # -- persistence ----------------------------------------------------------------
    _ARRAYS = ("t", "x", "u", "V", "iterations", "solve_time", "success", "fine_t", "fine_x", "setpoint",
               "restarts", "restarted")

    def save(self, path: str | Path) -> Path:
        """Write ``path`` (``.npz`` arrays + JSON metadata) and a CSV of the samples beside it.

        Returns the path of the ``.npz`` file.
        """
        path = Path(path).with_suffix(".npz")
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = {
            "status": list(self.status),
            "first_accuracy_time": self.first_accuracy_time,
            "accuracy": [list(a) for a in self.accuracy],
            "settling_time": self.settling_time,
            "tolerances": [list(a) for a in self.tolerances],
            "pose": list(self.pose),
            "velocities": list(self.velocities),
            "state_names": list(self.state_names),
            "input_names": list(self.input_names),
            "wall_time": self.wall_time,
            "interrupted": self.interrupted,
            "metadata": dict(self.metadata),
            "summary": self.summary(),
        }
        np.savez_compressed(path, **{k: getattr(self, k) for k in self._ARRAYS}, meta=np.array(json.dumps(meta)))
        self.to_csv(path.with_suffix(".csv"))
        return path

    def to_csv(self, path: str | Path) -> Path:
        """One row per sampling instant: t, states, inputs applied from t, V, iterations, solve time, success."""
        path = Path(path)
        K = self.u.shape[0]
        cols = ["t", *self.state_names, *self.input_names, "V", "iterations", "solve_time", "success"]
        nan_m = np.full((1, len(self.input_names)), np.nan)
        table = np.column_stack(
            [
                self.t,
                self.x,
                np.vstack([self.u, nan_m]),
                np.append(self.V, np.nan),
                np.append(self.iterations, -1),
                np.append(self.solve_time, np.nan),
                np.append(self.success.astype(int), -1),
            ]
        )[: K + 1]
        np.savetxt(path, table, delimiter=",", header=",".join(cols), comments="", fmt="%.17g")
        return path

    @classmethod
    def load(cls, path: str | Path) -> "SimulationResult":
        """Read a result written by :meth:`save`."""
        with np.load(Path(path).with_suffix(".npz"), allow_pickle=False) as data:
            arrays = {k: data[k] for k in cls._ARRAYS if k in data}
            meta = json.loads(str(data["meta"]))
        return cls(
            **arrays,
            status=tuple(meta["status"]),
            first_accuracy_time=meta["first_accuracy_time"],
            accuracy=tuple((str(a), float(b)) for a, b in meta["accuracy"]),
            state_names=tuple(meta["state_names"]),
            input_names=tuple(meta["input_names"]),
            wall_time=float(meta["wall_time"]),
            interrupted=bool(meta["interrupted"]),
            metadata=meta["metadata"],
            settling_time=meta.get("settling_time"),
            tolerances=tuple((str(a), float(b)) for a, b in meta.get("tolerances", ())),
            pose=tuple(meta.get("pose", (None, None, None))),
            velocities=tuple(meta.get("velocities", ())),
        )

    # -- plots ------------------------------------------------------------------------
    def plot(self):
        """States, inputs and value function over time (a Matplotlib figure)."""
        from ..products.plots import plot_result

        return plot_result(self)

    def plot_value(self):
        """The optimal value over time on a log axis."""
        from ..products.plots import plot_values

        return plot_values({self.metadata.get("model", "run"): self})

    def plot_path(self, **kwargs):
        """The path in the plane with the pose drawn at intervals."""
        from ..products.plots import plot_path

        return plot_path(self, **kwargs)


#: Largest memory the arrays of one closed loop may take, bytes (the fine grid dominates).
MAX_RUN_BYTES = 2 * 1024**3


def _check_memory(steps: int, substeps: int, n: int, duration: float, dt: float) -> None:
    """Refuse a run whose arrays would not fit, before allocating them (``--duration 1e12``)."""
    need = 8 * (steps * substeps + 1) * (n + 1) + 8 * steps * (n + 8)
    if need > MAX_RUN_BYTES:
        raise SettingsError(
            f"a closed loop of {duration:g} s at dt = {dt:g} s is {steps:.3g} steps, whose recorded trajectory "
            f"would take {need / 1024**3:.3g} GiB (the limit is {MAX_RUN_BYTES / 1024**3:g} GiB); "
            "give a shorter --duration or a larger --dt."
        )


def value_increase(V: np.ndarray) -> tuple[float | None, int | None]:
    """The largest one-step rise of the value function, relative to ``V(0)``.

    Figure 1 of the paper shows the optimal value of (6) falling along the closed loop
    until it reaches the order of the solver's accuracy.

    Returns
    -------
    rise, k
        ``max_k (V[k+1] - V[k]) / V[0]`` (negative when the value falls at every step) and
        the step ``k`` where it occurs; ``(None, None)`` for fewer than two values.

    Examples
    --------
    >>> import numpy as np
    >>> value_increase(np.array([4.0, 2.0, 2.5, 1.0]))
    (0.125, 1)
    """
    V = np.asarray(V, dtype=float)
    if V.size < 2:
        return None, None
    rise = np.diff(V) / V[0] if V[0] > 0 else np.diff(V)  # a run that starts at the setpoint: V = 0
    k = int(np.argmax(rise))
    return float(rise[k]), k


def bounds_left_between_samples(fine_x: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                                names: Sequence[str]) -> dict[str, list[float]]:
    """Per state whose plant trajectory left its bounds, ``[lowest, highest, lower, upper]``:
    the controller enforces the bounds at the samples only, and between them the plant may
    overshoot (a bicycle steering ``delta`` in ``[-0.3, 0.6]`` reached -0.356 and 0.612).
    Excursions within the slack of a rolled-out plan (``designer.control._fallbacks.bound_margin``)
    are not counted.

    >>> import numpy as np
    >>> bounds_left_between_samples(np.array([[0.0, 0.5], [0.1, 0.7]]), np.array([-1, -0.6]), np.array([1, 0.6]), "ab")
    {'b': [0.5, 0.7, -0.6, 0.6]}
    """
    out = {}
    if not fine_x.size:
        return out
    low, high = np.min(fine_x, axis=0), np.max(fine_x, axis=0)
    for i, name in enumerate(names):
        lo, hi = float(lower[i]), float(upper[i])
        if low[i] < lo - bound_margin(lo) or high[i] > hi + bound_margin(hi):
            out[name] = [float(low[i]), float(high[i]), lo, hi]
    return out


def value_rises(
    V: np.ndarray, tolerance: float = VALUE_STEP_TOLERANCE, where: np.ndarray | None = None
) -> tuple[int, float | None, int | None]:
    """The steps at which the value rose against the value before it.

    Returns
    -------
    count, factor, k
        How many ``k`` have ``V[k+1] > (1 + tolerance) V[k]`` (among those where ``where[k]``
        is true, all by default), the largest ratio ``V[k+1] / V[k]`` among them and its
        ``k``; ``(0, None, None)`` where there is none.

    Examples
    --------
    >>> import numpy as np
    >>> value_rises(np.array([1e40, 1e20, 1e24, 1e10, 1e10 * (1 + 1e-9)]))
    (1, 10000.0, 1)
    """
    V = np.asarray(V, dtype=float)
    if V.size < 2:
        return 0, None, None
    before, after = V[:-1], V[1:]
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(before > 0, after / before, np.where(after > before, np.inf, 1.0))
    risen = ratio > 1 + tolerance
    if where is not None:
        risen &= np.asarray(where, bool)
    up = np.nonzero(risen)[0]
    if not up.size:
        return 0, None, None
    k = int(up[np.argmax(ratio[up])])
    return int(up.size), float(ratio[k]), k


def first_accuracy_time(
    t: np.ndarray, x: np.ndarray, indices: Sequence[int], tolerances: Sequence[float], setpoint: np.ndarray
) -> float | None:
    """The first ``t[i]`` with ``|x[i, j] - setpoint[j]| < tol_j`` for every watched ``j``."""
    if not len(indices):
        return None
    dev = np.abs(x[:, indices] - setpoint[list(indices)])
    ok = np.all(dev < np.asarray(tolerances), axis=1)
    hit = np.flatnonzero(ok)
    return float(t[hit[0]]) if hit.size else None


def settling_time(
    t: np.ndarray, x: np.ndarray, indices: Sequence[int], tolerances: Sequence[float], setpoint: np.ndarray
) -> float | None:
    """The first ``t[i]`` from which on ``|x[j] - setpoint[j]| < tol_j`` for every watched
    ``j`` until the end; ``None`` when the last sample is outside.

    >>> import numpy as np
    >>> t = np.arange(5.0)
    >>> x = np.array([[1.0], [0.0], [0.5], [0.01], [0.0]])
    >>> settling_time(t, x, [0], [0.1], np.zeros(1))
    3.0
    """
    if not len(indices) or not len(t):
        return None
    dev = np.abs(x[:, indices] - setpoint[list(indices)])
    bad = np.flatnonzero(~np.all(dev < np.asarray(tolerances), axis=1))
    if not bad.size:
        return float(t[0])
    return None if bad[-1] == len(t) - 1 else float(t[bad[-1] + 1])


def _plant(controller: MPCController, plant: str, substeps: int, abstol: float = PLANT_TOLERANCE) -> ca.Function:
    """``P(d, u) -> deviations on the fine grid`` (``n x substeps``, excluding the start) from the
    deviation ``d`` of the state from the setpoint; ``abstol``: CVODES' absolute tolerance (its
    relative one is ``PLANT_RELATIVE_TOLERANCE``).

    The plant integrates the deviations (the model moved to its setpoint, ``controller.f_dev``):
    the relative tolerance then bounds the error by the deviation, not by the setpoint's size
    (2e-13 a step at ``x = 2``, where an AGV parked at (2, 1) rose after settling at 13 steps, at
    none moved to the origin), and a deviation below the spacing of the doubles at the setpoint
    (2.2e-16 at ``y = -1``) is not rounded to it."""
    n, m, dt = controller.n, controller.m, controller.settings.dt
    x = ca.SX.sym("x", n)
    u = ca.SX.sym("u", m)
    ode = controller.f_dev(x, u)
    grid = [dt * (k + 1) / substeps for k in range(substeps)]
    if plant == "cvodes":
        I = ca.integrator(
            "plant", "cvodes", {"x": x, "p": u, "ode": ode}, 0.0, grid,
            # SUNDIALS' own warnings (a step size underflowing as the plant leaves its domain) would go
            # to stderr unasked; the failure itself is reported with the run
            {"abstol": abstol, "reltol": PLANT_RELATIVE_TOLERANCE, "max_num_steps": 1_000_000, "disable_internal_warnings": True},
        )
        xs, us = ca.MX.sym("x", n), ca.MX.sym("u", m)
        return ca.Function("P", [xs, us], [I(x0=xs, p=us)["xf"]])
    if plant == "rk4":
        f = ca.Function("f", [x, u], [ode])
        cols, xk = [], x
        for _ in range(substeps):
            xk, _ = rk4(f, xk, u, dt / substeps / 10, 10)
            cols.append(xk)
        return ca.Function("P", [x, u], [ca.horzcat(*cols)])
    raise SettingsError(f"unknown plant integrator {plant!r}; use 'cvodes' or 'rk4'.")


def _start_vector(controller: MPCController, x0: object) -> np.ndarray:
    names = [s.name for s in controller.model.states]
    if isinstance(x0, Mapping):
        unknown = sorted(set(x0) - set(names))
        if unknown:
            raise SettingsError(f"the start names {unknown}, which are not states; the states are {names}.")
        # one meaning of a start everywhere: absolute values, unlisted states at the setpoint
        return np.array([float(x0[nm]) if nm in x0 else float(p) for nm, p in zip(names, controller.setpoint)])
    return np.asarray(x0, dtype=float).ravel()


def _watched(names: Sequence[str], given: object, default, what: str) -> tuple[tuple[str, float], ...]:
    """``given`` (``{state: tolerance}`` or pairs) checked against the states, over ``default``."""
    if given is None:
        return tuple(default)
    items = tuple((str(k), float(v)) for k, v in (given.items() if isinstance(given, Mapping) else given))
    for nm, tol in items:
        if nm not in names:
            from ..model._parsing import did_you_mean

            raise SettingsError(f"{what} watches {nm!r}, which is not a state{did_you_mean(nm, names)}; the states "
                                f"are {', '.join(names)}.")
        if not (tol > 0 and math.isfinite(tol)):
            raise SettingsError(f"the {what} tolerance of {nm!r} must be a positive number, got {tol}.")
    return items


def _tolerances(model, given: object) -> tuple[tuple[str, float], ...]:
    """Every state's tolerance: the defaults by kind, with ``given`` replacing some."""
    names = [s.name for s in model.states]
    changes = dict(_watched(names, given, (), "settling"))
    return tuple((nm, changes.get(nm, tol)) for nm, tol in default_tolerances(model))


def simulate(
    controller: MPCController,
    x0: Sequence[float] | Mapping[str, float],
    duration: float,
    *,
    plant: str = "cvodes",
    substeps: int = 100,
    plant_tolerance: float = PLANT_TOLERANCE,
    accuracy: Mapping[str, float] | Sequence[tuple[str, float]] | None = None,
    tolerances: Mapping[str, float] | Sequence[tuple[str, float]] | None = None,
    stop_at_accuracy: bool = False,
    progress: bool = True,
    metadata: Mapping[str, object] | None = None,
    on_step: Callable[[int, float, np.ndarray, float], None] | None = None,
) -> SimulationResult:
    """Run the closed loop from ``x0`` for ``duration`` seconds.

    The loop carries the state's deviation from the setpoint: the plant integrates it (the model
    moved to its setpoint, ``controller.f_dev``) and each step is solved from it
    (``controller.solve(x, deviation=d)``); the states recorded are ``setpoint + d``.

    Parameters
    ----------
    controller:
        The MPC controller (its model is also the plant).
    x0:
        Start state, as a vector or as ``{state name: value}`` (absolute values; states
        not named start at the setpoint).
    duration:
        Simulated time; ``round(duration / dt)`` steps.
    plant:
        ``"cvodes"`` (default) or ``"rk4"`` (10 RK4 steps per fine-grid point).
    plant_tolerance:
        CVODES' absolute tolerance (relative: 1e-13), below the deepest coordinates near the
        setpoint (else the plant's error, not the controller, moves the value there).
    substeps:
        Points of the fine grid per interval (100 gives a resolution of ``dt / 100``).
    accuracy:
        ``{state name: tolerance}`` watched for :attr:`SimulationResult.first_accuracy_time`;
        default :func:`default_accuracy` (the paper's 1 mm on the declared position, 1 degree
        on the heading).
    tolerances:
        ``{state name: tolerance}`` replacing the defaults of :func:`default_tolerances` for
        :attr:`SimulationResult.settling_time` (every state is watched).
    stop_at_accuracy:
        Stop as soon as the accuracy is reached.
    progress:
        Show a tqdm progress bar.
    metadata:
        Extra JSON-able data stored in the result.
    on_step:
        Called after every step as ``on_step(step, t, x, V)`` (steps done, time, state,
        optimal value of that step), e.g. to redraw a live plot.

    Ctrl-C stops the run and returns the partial result (``interrupted=True``), also when it
    comes inside a solve (which CasADi's Ipopt interface would otherwise turn into a failed step).
    """
    from tqdm.auto import tqdm

    dt = controller.settings.dt
    if not (duration > 0 and math.isfinite(duration)):
        raise SettingsError(f"the duration must be a positive number of seconds, got {duration!r}.")
    if int(substeps) != substeps or substeps < 1:
        raise SettingsError(f"substeps must be a positive integer, got {substeps!r}.")
    x = controller.check_state(_start_vector(controller, x0))
    names = [s.name for s in controller.model.states]
    acc = _watched(names, accuracy, default_accuracy(controller.model), "the accuracy")
    tol_all = _tolerances(controller.model, tolerances)
    watch = [names.index(nm) for nm, _ in acc]
    tols = [tol for _, tol in acc]
    sp_ = controller.setpoint
    P = _plant(controller, plant, int(substeps), float(plant_tolerance))

    K = max(1, int(round(duration / dt)))
    _check_memory(K, int(substeps), controller.n, duration, dt)
    n, m = controller.n, controller.m
    # the sampling instants are the decimals k dt: rounded, the times reported (a settling time in
    # JSON, 22.23 rather than 22.230000000000004) read as they were meant
    t = np.round(dt * np.arange(K + 1), TIME_DECIMALS)
    X = np.empty((K + 1, n))
    U = np.empty((K, m))
    V = np.empty(K)
    its = np.empty(K, dtype=int)
    st = np.empty(K)
    ok = np.empty(K, dtype=bool)
    restarts = np.zeros(K, dtype=int)
    restarted = np.zeros(K, dtype=bool)
    status: list[str] = []
    fine_t = np.empty(K * substeps + 1)
    fine_x = np.empty((K * substeps + 1, n))
    X[0] = x
    D = x - sp_  # the state the loop carries: its deviation from the setpoint (the plant integrates it)
    fine_t[0], fine_x[0] = 0.0, x
    first = first_accuracy_time(t[:1], X[:1], watch, tols, sp_)
    done = 0
    interrupted = False
    plant_failure = None
    start = time.perf_counter()
    bar = tqdm(total=K, disable=not progress, desc=controller.model.name, unit="step", leave=False)
    # Ctrl-C: a CasADi call (a solve, the plant) may swallow the KeyboardInterrupt; the watch
    # still ends the loop after that step, and the partial run is returned
    sigint = _SigintWatch().__enter__()
    try:
        for k in range(K):
            try:
                sol = controller.solve(X[k], deviation=D)
            except DomainError as exc:  # the start was checked: a measured state the controller refuses
                # (far past a bound, or outside the model's domain) ends the run, which is kept
                plant_failure = f"the controller cannot solve from the state measured at t = {t[k]:g} s: {exc}"
                break
            U[k], V[k], its[k], st[k], ok[k] = sol.u, sol.value, sol.iterations, sol.solve_time, sol.success
            restarts[k], restarted[k] = sol.restarts, sol.restarted
            status.append(sol.status)
            try:
                ds = np.array(P(D, sol.u)).T  # substeps x n deviations
                xs = sp_ + ds
            except RuntimeError as exc:
                if sigint.caught:  # CasADi reporting the Ctrl-C, not the plant failing
                    raise KeyboardInterrupt from None
                # the plant left the model's domain inside an interval (e.g. a steering angle past
                # pi/2 between two samples): the run stops there and says so; it did not park
                detail = next((ln for ln in str(exc).strip().splitlines() if "returned" in ln or "failed" in ln),
                              str(exc).strip().splitlines()[-1])
                plant_failure = (
                    f"the plant integration failed in the interval from t = {t[k]:g} s: the plant left the model's "
                    f"domain between two samples ({detail.strip()[-120:]})"
                )
                break
            rows = slice(k * substeps + 1, (k + 1) * substeps + 1)
            fine_t[rows] = np.round(t[k] + dt * np.arange(1, substeps + 1) / substeps, TIME_DECIMALS)
            fine_x[rows] = xs
            X[k + 1], D = xs[-1], ds[-1]
            done = k + 1
            if first is None:
                first = first_accuracy_time(fine_t[rows], fine_x[rows], watch, tols, sp_)
            bar.update(1)
            if on_step is not None:
                on_step(done, float(t[done]), X[done].copy(), float(V[k]))
            if not sol.success:
                bar.set_postfix(failed=int(np.count_nonzero(~ok[:done])))
            if sigint.caught:  # swallowed by a CasADi call of this step
                raise KeyboardInterrupt
            if stop_at_accuracy and first is not None:
                break
    except KeyboardInterrupt:
        interrupted = True
    except SystemError:
        # a Ctrl-C that lands while CasADi converts a result to numpy surfaces as "DM.__array__
        # returned a result with an exception set": still the user's interrupt, not a failure
        if not sigint.caught:
            raise
        interrupted = True
    finally:
        sigint.__exit__(None, None, None)
        bar.close()
    wall = time.perf_counter() - start
    meta = {
        "model": controller.model.name,
        "cost": str(controller.cost),
        "settings": _settings_json(controller),
        "plant": plant,
        "substeps": int(substeps),
        **({"plant_tolerance": float(plant_tolerance)} if plant == "cvodes" else {}),
        "x0": X[0].tolist(),
        "planned_duration": K * dt,  # what was asked for; the run may end earlier (Ctrl-C, the plant)
        # every bound the controller enforces (the model file's, the settings', proposed ones; None: none that
        # side), which the plots draw
        "bounds": {nm: [float(lo) if lo > -np.inf else None, float(hi) if hi < np.inf else None]
                   for nm, lo, hi in zip([*names, *(u.name for u in controller.model.inputs)],
                                         [*controller.x_lb, *controller.u_lb], [*controller.x_ub, *controller.u_ub])
                   if lo > -np.inf or hi < np.inf},
    }
    meta.update(metadata or {})
    if plant_failure is not None:
        meta["plant_failure"] = plant_failure
    nf = done * substeps + 1
    settle = settling_time(
        fine_t[:nf], fine_x[:nf], [names.index(nm) for nm, _ in tol_all], [tol for _, tol in tol_all], sp_
    )
    if interrupted and settle is not None:  # inside from then until the Ctrl-C: said, not judged parked
        meta["inside_until_interrupted"] = settle
    outside = bounds_left_between_samples(fine_x[:nf], controller.x_lb, controller.x_ub, names)
    if outside:
        meta["bounds_left_between_samples"] = outside
    pose = controller.model.pose
    return SimulationResult(
        t=t[: done + 1],
        x=X[: done + 1],
        u=U[:done],
        V=V[:done],
        iterations=its[:done],
        solve_time=st[:done],
        success=ok[:done],
        restarts=restarts[:done],
        restarted=restarted[:done],
        status=tuple(status[:done]),
        fine_t=fine_t[:nf],
        fine_x=fine_x[:nf],
        first_accuracy_time=first,
        accuracy=acc,
        state_names=tuple(names),
        input_names=tuple(s.name for s in controller.model.inputs),
        setpoint=sp_.copy(),
        wall_time=wall,
        interrupted=interrupted,
        metadata=meta,
        settling_time=None if interrupted or plant_failure else settle,
        tolerances=tol_all,
        pose=(*(pose.position if pose and pose.position else (None, None)), pose.heading if pose else None),
        velocities=() if controller.brake is None else tuple(names[k] for k in controller.brake.states),
    )


def _settings_json(controller: MPCController) -> dict[str, object]:
    from dataclasses import asdict

    out = {}
    for k, v in asdict(controller.settings).items():
        try:
            json.dumps(v)
            out[k] = v
        except TypeError:
            out[k] = repr(v)
    return out
