"""Write a standalone controller module (needs only casadi and numpy).

:func:`write_controller_module` renders ``templates/controller.py.j2``: the
generated file defines ``class Controller`` with ``step(x) -> u`` and
``last_value``, built from the CasADi functions of the design's
:class:`designer.control.controller.MPCController` (serialised: the controller is built
once per design) and the same solver options; ``python FILE.py`` simulates a short
closed loop from the design's start and prints the final state.

Every string that reaches the module (the model's name, the names of states and inputs,
the dynamics and the cost) is written either as a ``repr()`` literal or as docstring text
with backslashes, quotes and unprintable characters escaped (:func:`_doc_text`): a hostile
name is documented, never run.  ``step(x)`` validates the state (``ValueError``) and raises
``SolveFailed`` for a solve that did not converge unless called with ``allow_failure=True``.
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

#: Characters of a name shown in the module's docstrings (the constant ``NAME`` holds it whole).
DOC_NAME_LIMIT = 200


class _Emitted(str):
    """Text already made safe for its place in the generated module (a literal or docstring text).

    The template's ``finalize`` passes these through and escapes every other string as
    docstring text, so a value that reaches the module without a filter cannot become code.
    """


def _doc_text(value: object, limit: int | None = None) -> _Emitted:
    """``value`` as text inside the module's non-raw ``\"\"\"`` docstrings.

    A model name is any string, and a docstring is code's neighbour: a ``\"\"\"`` in the
    name would end the docstring and run the rest on import.  Every backslash is doubled and
    every double quote escaped (so no triple quote can form, nor a quote touch the closing
    one), and characters that are not printable (newlines, NUL, lone surrogates, U+2028) are
    written as their escape sequence, shown as text in ``__doc__``.  ``limit`` shortens a
    very long value for reading; the full name stays in the constant ``NAME``.
    """
    text = str(value)
    if limit is not None and len(text) > limit:
        text = f"{text[:limit]}... ({len(text)} characters)"
    out = []
    for ch in text:
        if ch == "\\":
            out.append("\\\\")
        elif ch == '"':
            out.append('\\"')
        elif not ch.isprintable():
            out.append(ch.encode("unicode_escape", "backslashreplace").decode("ascii").replace("\\", "\\\\"))
        else:
            out.append(ch)
    return _Emitted("".join(out))


def _finalize(value: object) -> object:
    """Every ``{{ ... }}`` of the template: filtered text as it is, anything else as docstring text."""
    if isinstance(value, _Emitted) or isinstance(value, (bool, int, float)):
        return value
    return _doc_text(value)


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
    env = jinja2.Environment(
        keep_trailing_newline=True, trim_blocks=True, lstrip_blocks=True, autoescape=False, finalize=_finalize
    )
    env.filters["pylit"] = lambda value: _Emitted(_pylit(value))
    env.filters["doc"] = _doc_text
    template = env.from_string(load_template("controller.py.j2"))
    return template.render(
        name=model.name,
        doc_limit=DOC_NAME_LIMIT,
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
        l_serialized=ctrl.l.serialize(),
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
    force: bool = False,
) -> Path:
    """Write a standalone Python module with the MPC controller ``controller``.

    Parameters
    ----------
    controller:
        The :class:`~designer.control.controller.MPCController` of a design
        (:attr:`designer.Design.controller`): the module holds its dynamics, cost,
        bounds and solver options.
    path:
        The ``.py`` file to write (folders are created), or a checked
        :class:`designer.products._files.OutputFile`.  An existing file is replaced only
        when designer generated it (its first line is the marker comment
        ``# Generated by designer``), or with ``force``; the file is written under a
        temporary name and renamed, so it is never left half-written.
    demo_duration:
        Seconds simulated by ``python FILE.py`` (overridable with ``--duration``).
    start:
        Start state of that demonstration, ``{state name: value}`` in absolute values;
        states not named start at the setpoint.

    Returns
    -------
    The path written.  The module defines ``Controller`` (``step(x, allow_failure=False)
    -> u``, ``last_value``, ``last_status``, ``last_success``, ``last_plan``, ``reset()``),
    ``SolveFailed``, ``check_state(x)``, ``simulate(x0, duration)`` and ``start_pose()``.
    """
    from ._files import OutputFile, marker_line

    target = path if isinstance(path, OutputFile) else OutputFile(path, force=force, option="path")
    text = render_controller_module(controller, demo_duration=demo_duration, start=start)
    # the marker comment first: it tells a later run that this file may be replaced
    return target.write_text(marker_line() + "\n" + text)
