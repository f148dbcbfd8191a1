"""Write a standalone controller module (needs only casadi and numpy) that a user can read and edit.

:func:`write_controller_module` renders ``templates/controller.py.j2``: the generated file
writes the design's MPC as plain Python and CasADi code, from the design's
:class:`designer.control.controller.MPCController` (the controller is built once per design):

* ``dynamics(x, u)``: the model's right-hand side ``f(x, u)`` (the second-order extension (5),
  or a model with drift such as the boat (16)), one line per state, states as ``x[0], x[1], ...``;
* ``cost_terms(x, u)`` and ``stage_cost(x, u)``: the stage cost (7) as
  ``sum_i COST_WEIGHTS[i] * term_i ** COST_EXPONENTS[i]``;
* the transcription of (6) as the library makes it (multiple shooting, RK4 with ``STEPS``
  sub-steps integrating dynamics and cost together, the stage-by-stage layout, the same
  solver options and warm start);
* the settings as constants at the top: ``DT``, ``N``, ``STEPS``, the parameters ``P``, the
  cost weights and exponents, the bounds, ``TOLERANCE``, ... one per field of
  :class:`~designer.control.settings.ControllerSettings`.  The interval map, the NLP and the
  solver options are built from them, so an edited constant changes the controller
  consistently.

``Controller.step(x)`` documents the state it takes and the input it returns; for a
second-order extension ``kinematic_commands(x, u)`` turns that input (e.g. accelerations) into
the velocity commands of the kinematic model after one interval.  ``python FILE.py`` simulates
a short closed loop from the design's start and prints the final state.

The SymPy expressions are translated by :func:`python_casadi`, a printer with the whitelist of
:mod:`designer.control._casadi` (``sin cos tan exp log sqrt atan atan2 sinh cosh tanh Abs``,
powers, numbers); states, inputs and parameters become ``x[i]``, ``u[j]`` and ``P["name"]``
(a ``repr()`` literal).  Every other string that reaches the module (the model's name, the
names of states and inputs) is written either as a ``repr()`` literal or as docstring or
comment text with backslashes, quotes and unprintable characters escaped (:func:`_doc_text`):
a hostile name is documented, never run.  ``step(x)`` validates the state (``ValueError``) and
raises ``SolveFailed`` for a solve that did not converge unless called with
``allow_failure=True``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Mapping, Sequence

import casadi as ca
import numpy as np
import sympy as sp

from ..control import _restarts, _scaling
from ..control._centred import setpoint_shift
from ..control._fallbacks import CONTINUATIONS, PLAN_SLACK, VALUE_STEP_TOLERANCE
from ..control._solver_status import AT_TOLERANCE, TINY_STEP_ACCURACY
from ..control.controller import PAST_BOUND, MPCController
from ._text import powers_of_ten
from ..control.settings import PLANT_RELATIVE_TOLERANCE, PLANT_TOLERANCE, ControllerSettings
from ..errors import ModelError, SettingsError
from ._templating import load_template

__all__ = ["write_controller_module", "render_controller_module", "python_casadi", "SETTINGS_IN_MODULE"]

#: Characters of a name shown in the module's docstrings (the constant ``NAME`` holds it whole).
DOC_NAME_LIMIT = 200

#: Where each field of :class:`ControllerSettings` is in the generated module (a constant, or
#: what it became).  A new field must be added here and to the template: the test of the
#: generated module fails until it is.
SETTINGS_IN_MODULE = {
    "dt": "DT",
    "horizon": "N",
    "input_bounds": "U_LB, U_UB",
    "state_bounds": "X_LB, X_UB (merged with the model's bounds)",
    "integrator": "INTEGRATOR",
    "steps": "STEPS",
    "cost_rule": "COST_RULE",
    "solver": "SOLVER",
    "tolerance": "TOLERANCE",
    "max_iterations": "MAX_ITERATIONS",
    "cold_max_iterations": "COLD_MAX_ITERATIONS",
    "mu_strategy": "MU_STRATEGY",
    "objective_scale": "OBJECTIVE_SCALE",
    "variable_scaling": "VARIABLE_SCALING",
    "expand": "EXPAND",
    "warm_start": "WARM_START",
    "warm_mu_init": "WARM_MU_INIT",
    "jit": "JIT",
    "time_limit": "TIME_LIMIT",
    "solver_options": "SOLVER_OPTIONS",
    "restarts": "RESTARTS",
    "restart_decrease": "RESTART_DECREASE",
    "fallbacks": "FALLBACKS",
    "terminal_rest": "TERMINAL_REST",
}

#: SymPy function -> the CasADi function the generated code calls (one argument); the
#: whitelist of :mod:`designer.control._casadi`, with ``sqrt`` (a power) and ``atan2``.
_FUNCTIONS = {
    sp.sin: "ca.sin",
    sp.cos: "ca.cos",
    sp.tan: "ca.tan",
    sp.exp: "ca.exp",
    sp.log: "ca.log",
    sp.atan: "ca.atan",
    sp.sinh: "ca.sinh",
    sp.cosh: "ca.cosh",
    sp.tanh: "ca.tanh",
    sp.Abs: "ca.fabs",
}

# Python's precedences, as far as the printer needs them.
_ADD, _MUL, _NEG, _POW, _ATOM = 10, 20, 30, 40, 50


class _Emitted(str):
    """Text already made safe for its place in the generated module (a literal, code from
    :func:`python_casadi`, or docstring text).

    The template's ``finalize`` passes these through and escapes every other string as
    docstring text, so a value that reaches the module without a filter cannot become code.
    """


def _doc_text(value: object, limit: int | None = None) -> _Emitted:
    """``value`` as text inside the module's non-raw ``\"\"\"`` docstrings (and its comments).

    A model name is any string, and a docstring is code's neighbour: a ``\"\"\"`` in the
    name would end the docstring and run the rest on import.  Every backslash is doubled and
    every double quote escaped (so no triple quote can form, nor a quote touch the closing
    one), and characters that are not printable (newlines, NUL, lone surrogates, U+2028) are
    written as their escape sequence, shown as text in ``__doc__``; a comment so never ends
    before its line does.  ``limit`` shortens a very long value for reading; the full name
    stays in the constant ``NAME``.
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


def _number(value: float) -> str:
    """The shortest Python literal of a float that reads back exactly: ``1e12`` (not
    ``1000000000000.0``), ``12``, ``0.01``, ``2.5``."""
    v = float(value)
    if math.isnan(v):
        return 'float("nan")'
    if math.isinf(v):
        return "INF" if v > 0 else "-INF"
    candidates = [str(int(v))] if v == int(v) and abs(v) < 2**53 else []
    candidates.append(repr(v))
    for digits in range(17):
        text = f"{v:.{digits}e}"
        if float(text) == v:
            mantissa, exponent = text.split("e")
            candidates.append(f"{mantissa.rstrip('0').rstrip('.')}e{int(exponent)}")
            break
    return min(candidates, key=len)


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


# -- SymPy -> CasADi code ----------------------------------------------------------------
def _constant(e: sp.Expr) -> tuple[str, int]:
    if e == sp.pi:
        return "ca.pi", _ATOM
    value = complex(sp.N(e, 20))
    if value.imag != 0 or not math.isfinite(value.real):
        raise ModelError(f"the constant {e} is not a finite real number.")
    text = _number(value.real)
    return text, (_NEG if text.startswith("-") else _ATOM)


def python_casadi(expr: sp.Basic, names: Mapping[sp.Symbol, str]) -> str:
    """Python source of CasADi operations computing ``expr``.

    ``names`` maps each symbol to the code standing for it (``x[0]``, ``u[1]``,
    ``P['l']``): only this code and the whitelist's function names, operators and number
    literals are written, so no text of the model becomes code.  The functions are those of
    :mod:`designer.control._casadi` (``sin cos tan exp log sqrt atan atan2 sinh cosh tanh
    Abs``); integer powers are ``**`` (CasADi's exact ``constpow``), other constant powers too.

    Raises
    ------
    ModelError
        For a symbol not in ``names`` or a function outside the whitelist.

    Examples
    --------
    >>> x, th, l = sp.symbols("x theta l")
    >>> python_casadi(x * sp.tan(th) / l, {x: "x[0]", th: "x[2]", l: "P['l']"})
    "x[0] * ca.tan(x[2]) / P['l']"
    >>> python_casadi(-(x - th / 2) ** 2 + sp.sqrt(sp.Abs(x)), {x: "x[0]", th: "x[1]"})
    'ca.sqrt(ca.fabs(x[0])) - (x[0] - x[1] / 2)**2'
    """

    def wrap(e: sp.Basic, above: int) -> str:
        text, prec = emit(e)
        return f"({text})" if prec <= above else text

    def emit(e: sp.Basic) -> tuple[str, int]:
        if e.is_Symbol:
            if e not in names:
                raise ModelError(
                    f"the expression uses {e.name!r}, which is neither a state, an input nor a "
                    "parameter with a value; declare it in the model."
                )
            return names[e], _ATOM
        if e.is_number and not e.free_symbols:
            return _constant(e)
        if isinstance(e, sp.Add):
            terms = e.as_ordered_terms()
            positive = [t for t in terms if not t.could_extract_minus_sign()]
            if positive and positive[0] is not terms[0]:  # "x - y/2", not "-y/2 + x"
                terms.remove(positive[0])
                terms.insert(0, positive[0])
            parts = [wrap(terms[0], _ADD - 1)]
            for t in terms[1:]:
                if t.could_extract_minus_sign():
                    parts.append(f"- {wrap(-t, _ADD)}")
                else:
                    parts.append(f"+ {wrap(t, _ADD - 1)}")
            return " ".join(parts), _ADD
        if isinstance(e, sp.Mul):
            if e.could_extract_minus_sign():
                # -a * b is (-a) * b, the same number as -(a * b): no parentheses needed
                text, prec = emit(-e)
                return (f"-{text}", min(prec, _NEG)) if prec >= _MUL else (f"-({text})", _NEG)
            num, den = [], []
            for factor in e.as_ordered_factors():
                if factor.is_Rational and not factor.is_Integer:  # 1/100 as "/ 100", as it reads
                    if factor.p != 1:
                        num.append(sp.Integer(factor.p))
                    den.append(sp.Integer(factor.q))
                elif isinstance(factor, sp.Pow) and factor.exp.is_number and factor.exp.is_negative:
                    den.append(factor.base ** (-factor.exp))
                else:
                    num.append(factor)
            text = " * ".join(wrap(f, _MUL - 1 if i == 0 else _NEG) for i, f in enumerate(num)) if num else "1"
            if den:
                text += f" / {wrap(sp.Mul(*den), _MUL)}"
            return text, _MUL
        if isinstance(e, sp.Pow):
            base, exponent = e.base, e.exp
            if exponent == sp.Rational(1, 2):
                return f"ca.sqrt({emit(base)[0]})", _ATOM
            if exponent.is_number and exponent.is_negative:
                return f"1 / {wrap(base ** (-exponent), _POW - 1)}", _MUL
            if exponent.is_number:
                power = _exponent(exponent)
                return f"{wrap(base, _POW)}**{power if '/' not in power else f'({power})'}", _POW
            return f"ca.power({emit(base)[0]}, {emit(exponent)[0]})", _ATOM
        if isinstance(e, sp.atan2):
            return f"ca.atan2({emit(e.args[0])[0]}, {emit(e.args[1])[0]})", _ATOM
        if isinstance(e, sp.re):  # SymPy's Abs(exp(x)) = exp(re(x)): the models' variables are real
            return emit(e.args[0])
        if isinstance(e, sp.im):
            return "0", _ATOM
        for cls, function in _FUNCTIONS.items():
            if isinstance(e, cls):
                return f"{function}({emit(e.args[0])[0]})", _ATOM
        raise ModelError(
            f"cannot translate {type(e).__name__} in {e} to CasADi; supported functions are "
            f"{', '.join(sorted([f.__name__ for f in _FUNCTIONS] + ['sqrt', 'atan2', 'pow']))}."
        )

    return emit(sp.sympify(expr))[0]


def _exponent(value: sp.Expr) -> str:
    """An exponent as code: ``12``, ``8 / 3`` for a rational (the same double as CasADi's
    ``constpow(x, float(8/3))``), or a float literal."""
    if value.is_Integer:
        return str(int(value))
    if value.is_Rational:
        return f"{value.p} / {value.q}"
    return _number(float(value))


# -- what the module is made of ------------------------------------------------------------
@dataclass(frozen=True)
class _CostTerm:
    weight: str  # the literal of c_i
    exponent: str  # the code of the exponent
    code: str  # the term as CasADi code
    text: str  # the term in the model's names (for comments)
    base: sp.Expr = sp.Integer(0)  # the term itself, for the deviation_cost_terms moved to the setpoint


def _cost_terms(cost: sp.Expr, model, names: Mapping[sp.Symbol, str]) -> list[_CostTerm]:
    """The stage cost (7) as terms ``c_i * base_i ** e_i``: the coefficient, the exponent (a
    number) and the base of each, ordered by the last variable they use (states, then inputs)."""
    variables = list(model.states) + list(model.inputs)
    index = {v: i for i, v in enumerate(variables)}
    params = model.parameter_values
    terms = []
    for term in sp.Add.make_args(sp.sympify(cost)):
        coeff, rest = term.as_independent(*variables, as_Add=False)
        weight = complex(sp.N(sp.sympify(coeff).xreplace(params), 20))
        if weight.imag != 0:
            raise ModelError(f"the stage cost's coefficient {coeff} is not real.")
        if isinstance(rest, sp.Pow) and rest.exp.is_number:
            base, exponent = rest.base, rest.exp
        else:
            base, exponent = rest, sp.Integer(1)
        order = max((index[s] for s in base.free_symbols if s in index), default=-1)
        terms.append((order, str(base), _CostTerm(_number(weight.real), _exponent(exponent),
                                                  python_casadi(base, names), sp.sstr(base), base)))
    return [t for _, _, t in sorted(terms, key=lambda item: item[:2])]


def _extension_split(model) -> int | None:
    """``len(q)`` when ``model`` is a second-order extension (5), ``x = [q; v]`` with
    ``qdot = G(q) v`` and ``vdot = D u`` (``D`` constant and diagonal), else ``None`` (a model
    with drift such as the boat)."""
    n, m = model.n, model.m
    nq = n - m
    if nq < 1:
        return None
    f = list(model.f)
    q, v, u = set(model.states[:nq]), list(model.states[nq:]), list(model.inputs)
    for fi in f[:nq]:  # linear in v, free of u
        if fi.free_symbols & set(u):
            return None
        if any(fi.diff(vj).free_symbols & set(v) for vj in v):
            return None
        if sp.expand(fi - sum(fi.diff(vj) * vj for vj in v)) != 0:
            return None
    for j, fj in enumerate(f[nq:]):  # d/dt v_j = D_j u_j
        D = fj.diff(u[j])
        if D == 0 or D.free_symbols & (q | set(v) | set(u)) or sp.expand(fj - D * u[j]) != 0:
            return None
    return nq


def _module_settings(s: ControllerSettings) -> dict[str, str]:
    """The constants the template writes for the settings (code), one per field."""
    # A setting the module does not know yet gives the library's controller where it has its
    # default (the test of the module fails until it has a place); set, it is never dropped.
    unknown = [f.name for f in fields(s) if f.name not in SETTINGS_IN_MODULE and getattr(s, f.name) != f.default]
    if unknown:
        raise SettingsError(
            f"the controller settings {unknown} have no place in the generated module yet; leave them at "
            "their defaults to write it, or add them to designer.products.codegen.SETTINGS_IN_MODULE and "
            "templates/controller.py.j2."
        )
    scale = s.objective_scale
    return {
        "DT": _pylit(s.dt),
        "N": _pylit(s.horizon),
        "STEPS": _pylit(s.steps),
        "INTEGRATOR": _pylit(s.integrator),
        "COST_RULE": _pylit(s.cost_rule),
        "SOLVER": _pylit(s.solver),
        "TOLERANCE": _pylit(s.tolerance),
        "MAX_ITERATIONS": _pylit(s.max_iterations),
        "COLD_MAX_ITERATIONS": _pylit(s.cold_max_iterations),
        "MU_STRATEGY": _pylit(s.mu_strategy),
        "OBJECTIVE_SCALE": _pylit(scale if scale == "value" else float(scale)),
        "VARIABLE_SCALING": _pylit(s.variable_scaling),
        "EXPAND": _pylit(s.expand),
        "WARM_START": _pylit(s.warm_start),
        "WARM_MU_INIT": _pylit(s.warm_mu_init),
        "JIT": _pylit(s.jit),
        "TIME_LIMIT": _pylit(s.time_limit),
        "SOLVER_OPTIONS": _pylit(dict(s.solver_options)),
        "RESTARTS": _pylit(s.restarts),
        "RESTART_DECREASE": _pylit(s.restart_decrease),
        "FALLBACKS": _pylit(s.compares_plans),
        "TERMINAL_REST": _pylit(s.terminal_rest),
    }


def _library_code(module, marker: str) -> _Emitted:
    """A library module's code from the comment ``marker`` on, as the generated module's own
    code: one source, so that the generated controller computes exactly what the library's
    does (the manoeuvre guesses of the restarts, the sizes of the dilation)."""
    import inspect

    source = inspect.getsource(module)
    return _Emitted(source[source.index(marker):].rstrip() + "\n")


def _aligned(lines: Sequence[str]) -> list[str]:
    """``line,`` padded so that the comments after a column of lines start together."""
    width = min(max((len(t) for t in lines), default=0) + 1, 60)
    return [f"{t},".ljust(width) for t in lines]


def _vector(values: Sequence[float]) -> _Emitted:
    return _Emitted("[" + ", ".join(_number(v) for v in values) + "]")


def render_controller_module(
    controller: MPCController,
    *,
    demo_duration: float = 5.0,
    start: Mapping[str, float] | None = None,
    plant_tolerance: float = PLANT_TOLERANCE,
    design_duration: float | None = None,
) -> str:
    """The source of the standalone controller module (see :func:`write_controller_module`)."""
    import jinja2

    from .. import __version__

    ctrl = controller
    model = ctrl.model
    names = [v.name for v in model.states]
    inputs = [v.name for v in model.inputs]
    start = dict(start) if start is not None else {}
    unknown = sorted(set(start) - set(names))
    if unknown:
        raise SettingsError(f"the start names {unknown}, which are not states; the states are {names}.")
    # one meaning of a start: unlisted states at the setpoint
    start = {nm: float(start.get(nm, p)) for nm, p in zip(names, ctrl.setpoint)}
    code = {s: f"x[{i}]" for i, s in enumerate(model.states)}
    code.update({u: f"u[{j}]" for j, u in enumerate(model.inputs)})
    code.update({p: f"P[{p.name!r}]" for p, _ in model.parameters})
    params = model.parameter_values
    nq = _extension_split(model)
    cost = _cost_terms(ctrl.cost, model, code)
    # the model and each cost term's base moved to the setpoint, exactly (as the library's F_dev)
    moved = setpoint_shift(model)
    deviation_dynamics = [model.f[i].xreplace(moved) for i in range(model.n)] if moved else []
    deviation_cost = [t.base.xreplace(moved) for t in cost] if moved else []
    bounds_text = {}
    for s, b in model.state_bounds:
        lo, hi = (b.start, b.end) if isinstance(b, sp.Interval) else b
        bounds_text[s.name] = f"[{sp.sstr(lo)}, {sp.sstr(hi)}]"
    bounds_text.update({nm: f"[{lo}, {hi}]" for nm, (lo, hi) in ctrl.settings.state_bounds})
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
        input_names=inputs,
        n=model.n,
        m=model.m,
        nq=nq,
        dynamics=[(_Emitted(c), sp.sstr(e)) for c, e in zip(_aligned([python_casadi(e, code) for e in model.f]), model.f)],
        cost=[replace(t, code=c) for t, c in zip(cost, _aligned([t.code for t in cost]))],
        deviation_dynamics=[(_Emitted(c), f"d/dt {nm} = {sp.sstr(e)}") for c, e, nm in zip(
            _aligned([python_casadi(e, code) for e in deviation_dynamics]), deviation_dynamics, names)],
        deviation_cost=[(_Emitted(c), sp.sstr(e)) for c, e in zip(
            _aligned([python_casadi(e, code) for e in deviation_cost]), deviation_cost)],
        cost_text=powers_of_ten(sp.sstr(ctrl.cost)),
        parameters=[(_Emitted(repr(p.name)), _Emitted(_number(float(sp.N(sp.sympify(v).xreplace(params), 20)))))
                    for p, v in model.parameters],
        settings={k: _Emitted(v) for k, v in _module_settings(ctrl.settings).items()},
        x_lb=_vector(ctrl.x_lb), x_ub=_vector(ctrl.x_ub), u_lb=_vector(ctrl.u_lb), u_ub=_vector(ctrl.u_ub),
        setpoint=_vector(ctrl.setpoint),
        bounds_text=bounds_text,
        bounded=[nm for nm, lo, hi in zip(names, ctrl.x_lb, ctrl.x_ub) if np.isfinite(lo) or np.isfinite(hi)],
        demo_duration=float(demo_duration),
        design_duration=None if design_duration is None else float(design_duration),
        start=start,
        plant_tolerance=float(plant_tolerance),
        plant_relative_tolerance=PLANT_RELATIVE_TOLERANCE,
        past_bound=PAST_BOUND,
        plan_slack=PLAN_SLACK,
        continuations=CONTINUATIONS,
        value_step_tolerance=VALUE_STEP_TOLERANCE,
        tiny_step_accuracy=TINY_STEP_ACCURACY,
        at_tolerance=AT_TOLERANCE,
        restart_code=_library_code(_restarts, "# Peak speeds"),
        scaling_code=_library_code(_scaling, "# Sizes of the dilation"),
        brake_states=_pylit(None if ctrl.brake is None else list(ctrl.brake.states)),
    )


def write_controller_module(
    controller: MPCController,
    path: str | Path = "controller.py",
    *,
    demo_duration: float = 5.0,
    start: Mapping[str, float] | None = None,
    plant_tolerance: float = PLANT_TOLERANCE,
    design_duration: float | None = None,
    force: bool = False,
) -> Path:
    """Write a standalone Python module with the MPC controller ``controller``.

    Parameters
    ----------
    controller:
        The :class:`~designer.control.controller.MPCController` of a design
        (:attr:`designer.Design.controller`): the module writes its dynamics, stage cost (7),
        bounds, transcription and solver options as code, its settings as constants.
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
    plant_tolerance:
        The absolute tolerance of that demonstration's plant (CVODES), the design's
        ``plant_tolerance``.
    design_duration:
        Seconds of the design's own closed loop: a shorter demonstration says that it ran a
        part of it and how to run all of it (5 s of a rolling coin's 60 s ended mid-manoeuvre,
        its value at 3e32, and looked broken to a new user).

    Returns
    -------
    The path written.  The module defines ``Controller`` (``step(x, allow_failure=False)
    -> u``, ``last_value``, ``last_status``, ``last_success``, ``last_plan``, ``reset()``),
    ``SolveFailed``, ``check_state(x)``, ``dynamics(x, u)``, ``stage_cost(x, u)``,
    ``interval_map()``, ``simulate(x0, duration)``, ``start_pose()`` and, for a second-order
    extension (5), ``kinematic_commands(x, u)``.
    """
    from ._files import OutputFile, marker_line

    target = path if isinstance(path, OutputFile) else OutputFile(path, force=force, option="path")
    text = render_controller_module(controller, demo_duration=demo_duration, start=start,
                                    plant_tolerance=plant_tolerance, design_duration=design_duration)
    # the marker comment first: it tells a later run that this file may be replaced
    return target.write_text(marker_line() + "\n" + text)
