"""Write a standalone controller module (needs only casadi and numpy).

:func:`write_controller_module` renders ``templates/controller.py.j2``: the
generated file defines ``class Controller`` with ``step(x) -> u`` and
``last_value``, built from the CasADi functions of the design's
:class:`designer.control.controller.MPCController` (serialised: the controller is built
once per design) and the same solver options; ``python FILE.py`` simulates a short
closed loop from the design's start and prints the final state.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Mapping

import casadi as ca
import numpy as np
import sympy as sp

from ..control.controller import MPCController
from ..errors import SettingsError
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
    controller: MPCController,
    *,
    demo_duration: float = 5.0,
    start: Mapping[str, float] | None = None,
) -> str:
    """The source of the standalone controller module (see :func:`write_controller_module`)."""
    import jinja2

    from .. import __version__

    ctrl = controller
    model = ctrl.model
    names = [v.name for v in model.states]
    start = dict(start) if start is not None else {}
    unknown = sorted(set(start) - set(names))
    if unknown:
        raise SettingsError(f"the start names {unknown}, which are not states; the states are {names}.")
    # one meaning of a start: unlisted states at the setpoint
    start = {nm: float(start.get(nm, p)) for nm, p in zip(names, ctrl.setpoint)}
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
        state_names=names,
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
        start=start,
    )


def write_controller_module(
    controller: MPCController,
    path: str | Path = "controller.py",
    *,
    demo_duration: float = 5.0,
    start: Mapping[str, float] | None = None,
) -> Path:
    """Write a standalone Python module with the MPC controller ``controller``.

    Parameters
    ----------
    controller:
        The :class:`~designer.control.controller.MPCController` of a design
        (:attr:`designer.Design.controller`): the module holds its dynamics, cost,
        bounds and solver options.
    path:
        The ``.py`` file to write (folders are created).
    demo_duration:
        Seconds simulated by ``python FILE.py`` (overridable with ``--duration``).
    start:
        Start state of that demonstration, ``{state name: value}`` in absolute values;
        states not named start at the setpoint.

    Returns
    -------
    The path written.  The module defines ``Controller`` (``step(x) -> u``,
    ``last_value``, ``last_plan``, ``reset()``), ``simulate(x0, duration)`` and
    ``start_pose()``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = render_controller_module(controller, demo_duration=demo_duration, start=start)
    path.write_text(text, encoding="utf-8")
    return path
