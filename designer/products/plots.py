"""Figures of closed-loop runs (never calls ``plt.show()``).

* :func:`plot_values`: optimal value function over time on a log axis, several
  vehicles in one figure (the paper's Figure 1);
* :func:`plot_path`: the path in the plane with the vehicle's pose drawn at intervals;
* :func:`plot_result`: states, inputs and value over time;
* :func:`save_figure`: write a figure as PNG.

Matplotlib is imported lazily and switched to the Agg backend when no display is
available, so the functions work on servers and in tests.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import TYPE_CHECKING, Mapping

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

# The runs plotted here ("SimulationResult" in the annotations) are read by their attributes
# only: designer.control.simulation imports this module for the result's ``plot`` methods,
# so this module does not import it back.

__all__ = ["plot_horizon_search", "plot_values", "plot_path", "plot_result", "save_figure"]


def _pyplot():
    import matplotlib

    if not os.environ.get("DISPLAY") and not os.environ.get("MPLBACKEND"):
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_values(results: Mapping[str, "SimulationResult"], *, floor: float = 1e-300) -> "Figure":
    """Value function ``V(x(t))`` over time, one line per run (Figure 1 of the paper).

    Parameters
    ----------
    results: label -> result.
    floor: values below it (zero or negative round-off) are drawn at ``floor``.
    """
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for label, res in results.items():
        V = np.maximum(np.asarray(res.V, float), floor)
        ax.semilogy(res.t[: V.size], V, label=str(label) + _horizon_text(res))
        if res.first_accuracy_time is not None:
            stays = res.pose_settling_time()  # the report's "passing through" where it is later
            passing = "" if stays is not None and stays <= res.first_accuracy_time else " (passing through)"
            ax.axvline(res.first_accuracy_time, ls=":", lw=0.8, color=ax.lines[-1].get_color(),
                       label=f"first sub-mm, sub-degree pose, t = {res.first_accuracy_time:.2f} s{passing}")
        if res.settling_time is not None:
            ax.axvline(res.settling_time, ls="--", lw=0.8, color=ax.lines[-1].get_color(),
                       label=f"parked from t = {res.settling_time:.2f} s")
    ax.set_xlabel("time t in s")
    ax.set_ylabel("optimal value V")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize="small")
    fig.tight_layout()
    return fig


def _horizon_text(res: "SimulationResult") -> str:
    """``", dt = 0.2 s, N = 30 (T = 6 s)"``: the sampling and horizon the run was solved with,
    from its metadata (empty for a run without them)."""
    settings = (getattr(res, "metadata", None) or {}).get("settings") or {}
    dt, N = settings.get("dt"), settings.get("horizon")
    if not isinstance(dt, (int, float)) or not isinstance(N, int):
        return ""
    return f", dt = {dt:g} s, N = {N} (T = {N * dt:g} s)"


def plot_live_values(times, values) -> "Figure":
    """The value function of a run so far (the form's live plot).  A bare ``Figure``, not
    pyplot's: no backend keeps it, so an interrupt while it is drawn leaves no figure that the
    inline backend would show after the cell."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6, 2.4))
    ax = fig.subplots()
    ax.semilogy(times, np.maximum(values, np.finfo(float).tiny))
    ax.set_xlabel("time t in s")
    ax.set_ylabel("value V")
    ax.set_title("running ...")
    ax.grid(True, alpha=0.3)
    return fig


def _pose_indices(res) -> tuple[int, int, int | None] | None:
    """Indices of the declared position and heading (:attr:`SimulationResult.pose`), or ``None``."""
    names = list(res.state_names)
    x, y, heading = res.pose
    if x is None or y is None:
        return None
    return names.index(x), names.index(y), names.index(heading) if heading else None


def _poses_along(x: np.ndarray, y: np.ndarray, count: int) -> list[int]:
    """``count`` sample indices evenly spaced along the distance travelled (in time where the
    vehicle does not travel): spaced in time, the poses after arriving piled up on the setpoint."""
    travelled = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))])
    if not travelled.size or travelled[-1] <= 0:
        return sorted(set(np.linspace(0, x.size - 1, count).astype(int).tolist()))
    marks = np.linspace(0.0, travelled[-1], count)
    return sorted(set(np.searchsorted(travelled, marks).clip(0, x.size - 1).tolist()))


def plot_path(res: "SimulationResult", *, poses: int = 12, length: float | None = None) -> "Figure":
    """The path in the plane; the pose (position and heading) is drawn ``poses`` times, evenly
    along the distance travelled."""
    plt = _pyplot()
    declared = _pose_indices(res)
    # no declared position: the first two states, so that a plot is still there to look at
    ix, iy, ith = declared or ((0, 1, None) if len(res.state_names) > 1 else (0, 0, None))
    x, y = res.fine_x[:, ix], res.fine_x[:, iy]
    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    ax.plot(x, y, lw=1.2, label="path")
    # arrows sized by the path itself: a manoeuvre of 10 um (turning on the spot) under arrows
    # of a floor's size showed only the arrows
    span = max(float(np.ptp(x)), float(np.ptp(y))) or 1e-3
    length = length if length is not None else 0.08 * span
    if ith is not None:
        for k in _poses_along(res.x[:, ix], res.x[:, iy], poses):
            px, py, th = res.x[k, ix], res.x[k, iy], res.x[k, ith]
            ax.arrow(px, py, length * math.cos(th), length * math.sin(th), width=0.12 * length,
                     length_includes_head=True, color="C1", alpha=0.8)
    ax.plot([x[0]], [y[0]], "o", color="C0", ms=6, label="start")
    ax.plot([res.setpoint[ix]], [res.setpoint[iy]], "k+", ms=12, label="setpoint")
    if ith is not None:  # the heading to park in
        ax.arrow(res.setpoint[ix], res.setpoint[iy], length * math.cos(res.setpoint[ith]),
                 length * math.sin(res.setpoint[ith]), width=0.05 * length, length_includes_head=True,
                 color="k", alpha=0.6)
    # a declared position is a length, judged in metres (the 1 mm tolerance); other states are not
    unit = " in m" if declared is not None else ""
    ax.set_xlabel(f"{res.state_names[ix]}{unit}")
    ax.set_ylabel(f"{res.state_names[iy]}{unit}")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    return fig


def _draw_bounds(ax, bounds, name: str, color) -> None:
    for b in bounds.get(name, ()):
        if b is not None:
            ax.axhline(b, color=color, ls="--", lw=0.8, alpha=0.7)


def _input_groups(res) -> list[list[int]]:
    """The inputs in one panel where their ranges are alike, else one panel each: a rover's force
    of 100 N flattened its steering input of 1 next to it (a new user's trial)."""
    m = len(res.input_names)
    if m < 2 or not res.u.shape[0]:
        return [list(range(m))]
    spans = np.array([max(float(np.ptp(res.u[:, j])), float(np.max(np.abs(res.u[:, j])))) for j in range(m)])
    positive = spans[spans > 0]
    alike = not positive.size or positive.max() <= 10 * positive.min()
    return [list(range(m))] if alike else [[j] for j in range(m)]


def plot_result(res: "SimulationResult") -> "Figure":
    """States, inputs (zero-order hold), the value function and each watched state's distance
    from the setpoint over its tolerance, over time.  The velocities of a second-order extension
    (``res.velocities``) get a panel of their own, since they are often ten times the
    configuration's scale and would flatten it; inputs of unlike scales one each.  Dashed lines:
    the bounds the controller enforced; the last panel (log scale) shows the run park, every
    line below 1 from the settling time on."""
    plt = _pyplot()
    velocities = [name for name in getattr(res, "velocities", ()) if name in res.state_names]
    if len(velocities) == len(res.state_names):  # an integrator: its velocities are its states
        velocities = []
    inputs = _input_groups(res)
    watched = [(nm, tol) for nm, tol in getattr(res, "tolerances", ()) if nm in res.state_names]
    panels = (2 if velocities else 1) + len(inputs) + 1 + bool(watched)
    fig, axes = plt.subplots(panels, 1, figsize=(7.0, 2.4 * panels), sharex=True)
    # the bounds the run's controller enforced, by state or input name: [lo, hi], None for no bound
    bounds = (getattr(res, "metadata", None) or {}).get("bounds") or {}
    groups = [[n for n in res.state_names if n not in velocities]] + ([velocities] if velocities else [])
    for ax, names, label in zip(axes, groups, ("states", "velocities") if velocities else ("states",)):
        for name in names:
            i = res.state_names.index(name)
            line, = ax.plot(res.fine_t, res.fine_x[:, i], label=name)
            if res.setpoint[i] != 0:  # where it should end: at 0 the axis shows it
                ax.axhline(res.setpoint[i], color=line.get_color(), ls=":", lw=1.0)
            _draw_bounds(ax, bounds, name, line.get_color())
        ax.set_ylabel(label)
        ax.legend(ncol=3, fontsize="small")
    first = len(groups)
    for ax, group in zip(axes[first:], inputs):
        for j in group:
            name = res.input_names[j]
            if res.u.shape[0]:
                line, = ax.step(res.t[: res.u.shape[0] + 1], np.append(res.u[:, j], res.u[-1, j]), where="post",
                                label=name, color=f"C{j}")
                _draw_bounds(ax, bounds, name, line.get_color())
        ax.set_ylabel("inputs" if len(group) > 1 else res.input_names[group[0]])
        ax.legend(fontsize="small")
    value = axes[first + len(inputs)]
    value.semilogy(res.t[: res.V.size], np.maximum(res.V, 1e-300))
    value.set_ylabel("value V")
    if watched:
        ax = axes[-1]
        index = [res.state_names.index(nm) for nm, _ in watched]
        ratios = [np.abs(res.fine_x[:, i] - res.setpoint[i]) / tol for i, (_, tol) in zip(index, watched)]
        for (nm, tol), ratio in zip(watched, ratios):
            ax.semilogy(res.fine_t, np.maximum(ratio, 1e-9), lw=1.0, label=f"{nm} ({tol:.3g})")
        ax.axhline(1.0, color="k", lw=0.9)
        if res.settling_time is not None:
            ax.axvline(res.settling_time, color="k", ls="--", lw=0.8, label=f"parked from t = {res.settling_time:.2f} s")
        # eight decades below the tolerance: the deepest coordinates fall by far more, and would flatten the rest
        top = max(10.0, 10 * float(np.nanmax([np.max(r) for r in ratios])))
        ax.set_ylim(1e-8, top)
        ax.set_ylabel("|x - setpoint| / tolerance")
        ax.legend(ncol=4, fontsize="x-small")
    axes[-1].set_xlabel("time t in s")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    return fig


def plot_horizon_search(search) -> "Figure":
    """The smallest decrease ratio ``a`` per horizon time ``T`` of a horizon search: filled
    markers where the design's closed loop parked, open ones where it did not; the shortest
    stabilizing horizon is marked."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    T = [t.time for t in search.trials]
    a = [np.nan if t.min_decrease is None else t.min_decrease for t in search.trials]
    ax.plot(T, a, "-", color="0.6", lw=1)
    for t, ai in zip(search.trials, a):
        filled = bool(t.parked)
        ax.plot([t.time], [ai], "o", ms=8, color="C2" if t.stabilizing else "C3",
                markerfacecolor=("C2" if t.stabilizing else "C3") if filled else "none")
    ax.axhline(0.0, color="k", lw=0.8)
    from matplotlib.lines import Line2D

    handles = [
        Line2D([], [], marker="o", ls="", color="C2", label="stabilizing: a > 0 everywhere, the start parked"),
        Line2D([], [], marker="o", ls="", color="C3", label="not shown to stabilize: a <= 0, a failed solve, or no parking"),
        Line2D([], [], marker="o", ls="", color="0.4", markerfacecolor="none", label="open: the start did not park"),
    ]
    if search.shortest is not None:
        T0 = search.shortest * search.trials[0].dt
        handles.append(ax.axvline(T0, color="C2", ls="--", lw=1, label=f"shortest stabilizing T = {T0:g} s"))
    ax.legend(handles=handles, loc="best", fontsize="small")
    ax.set_xscale("log")
    ax.set_xticks(T, [f"{x:g}" for x in T])
    ax.minorticks_off()
    ax.set_xlabel("prediction horizon T = N dt in s")
    ax.set_ylabel("smallest decrease ratio a")
    # two lines: a long model name pushed the formula past the figure's edge
    ax.set_title(f"{search.model}\ndecrease ratio a = (V(x) - V(x+)) / l", fontsize="medium")
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    return fig


def save_figure(fig: "Figure", path: str | Path, dpi: int = 150) -> Path:
    """Save ``fig`` as PNG at ``path`` (folders created) and close it."""
    plt = _pyplot()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path
