"""Write a standalone controller module (needs only casadi and numpy).

:func:`write_controller_module` renders ``templates/controller.py.j2``: the
generated file defines ``class Controller`` with ``step(x) -> u`` and
``last_value``, built from the same CasADi functions as
:class:`designer.control.controller.MPCController` (serialised, so the dynamics and the
cost are translated once, by :mod:`designer.control._casadi`) and the same solver
options; ``python FILE.py`` simulates a short closed loop from the paper's start
pose and prints the final state.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Mapping

import casadi as ca
import numpy as np
import sympy as sp

from ..control.controller import ControllerSettings, build_controller
from ..errors import SettingsError
from ..model._model import Model
from ._templating import load_template

__all__ = ["write_controller_module", "render_controller_module"]

def _pylit(value: object) -> str:
    """A Python literal for numbers, strings, booleans, lists, tuples, dicts and arrays."""
    if isinstance(value, np.ndarray):
        return _pylit(value.tolist())
    if isinstance(value, (bool, np.bool_)):
        return repr(bool(value))
    if isinstance(value, (int, np.integer)):
        return repr(int(value))
    if isinstance(value, (float, np.floating)):
        v = float(value)
        if math.isnan(v):
            return 'float("nan")'
        if math.isinf(v):
            return "INF" if v > 0 else "-INF"
        return repr(v)
    if isinstance(value, str) or value is None:
        return repr(value)
    if isinstance(value, (list, tuple)):
        inner = ", ".join(_pylit(v) for v in value)
        return f"[{inner}]"
    if isinstance(value, dict):
        inner = ", ".join(f"{_pylit(k)}: {_pylit(v)}" for k, v in value.items())
        return "{" + inner + "}"
    raise TypeError(f"cannot write {type(value).__name__} as a Python literal")


def render_controller_module(
    model: Model,
    cost_expr: object,
    settings: ControllerSettings | None = None,
    *,
    demo_duration: float = 5.0,
    start: Mapping[str, float] | None = None,
) -> str:
    """The source of the standalone controller module (see :func:`write_controller_module`)."""
    import jinja2

    from .. import __version__
    from ..paper.scenarios import default_start

    start = dict(start) if start is not None else default_start(model)
    names = [v.name for v in model.states]
    unknown = sorted(set(start) - set(names))
    if unknown:
        raise SettingsError(f"the start names {unknown}, which are not states; the states are {names}.")

    ctrl = build_controller(model, cost_expr, settings)
    s = ctrl.settings
    # The module needs no compiler: a design with jit=True is written with the SX NLP instead.
    expand = s.expanded or s.jit
    cold_options = {**ctrl.solver_options(False), "expand": expand}
    warm_options = {**ctrl.solver_options(True), "expand": expand}
    env = jinja2.Environment(keep_trailing_newline=True, trim_blocks=True, lstrip_blocks=True, autoescape=False)
    env.filters["pylit"] = _pylit
    template = env.from_string(load_template("controller.py.j2"))
    return template.render(
        name=model.name,
        version=__version__,
        casadi_version=ca.__version__,
        state_names=[v.name for v in model.states],
        input_names=[v.name for v in model.inputs],
        dynamics=[f"{v.name} = {sp.sstr(e)}" for v, e in zip(model.states, model.f)],
        cost=sp.sstr(ctrl.cost),
        dt=s.dt,
        N=s.horizon,
        integrator=f"{s.integrator} ({s.steps} steps)" if s.integrator != "cvodes" else "cvodes",
        solver=s.solver,
        setpoint=ctrl.setpoint,
        u_lb=ctrl.u_lb,
        u_ub=ctrl.u_ub,
        x_lb=ctrl.x_lb,
        x_ub=ctrl.x_ub,
        expand=expand,
        warm_start=s.warm_start,
        objective_scale=s.objective_scale,
        cold_options=cold_options,
        warm_options=warm_options,
        f_serialized=ctrl.f.serialize(),
        F_serialized=ctrl.F.serialize(),
        demo_duration=float(demo_duration),
        start={k: float(v) for k, v in start.items()},
    )


def write_controller_module(
    model: Model,
    cost_expr: object,
    settings: ControllerSettings | None = None,
    path: str | Path = "controller.py",
    *,
    demo_duration: float = 5.0,
    start: Mapping[str, float] | None = None,
) -> Path:
    """Write a standalone Python module with the MPC controller for ``model``.

    Parameters
    ----------
    model, cost_expr, settings:
        As for :func:`designer.control.controller.build_controller` (validated the same way).
    path:
        The ``.py`` file to write (folders are created).
    demo_duration:
        Seconds simulated by ``python FILE.py`` (overridable with ``--duration``).
    start:
        Start state of that demonstration, ``{state name: value}`` (others 0); default
        the paper's ``x = -1.5, y = 0.75`` (``x1``, ``x2`` for numbered states).

    Returns
    -------
    The path written.  The module defines ``Controller`` (``step(x) -> u``,
    ``last_value``, ``last_plan``, ``reset()``), ``simulate(x0, duration)`` and
    ``start_pose()``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = render_controller_module(model, cost_expr, settings, demo_duration=demo_duration, start=start)
    path.write_text(text, encoding="utf-8")
    return path
