"""The proof sketch: a LaTeX document that walks through the stability argument.

:func:`proof_sketch` arranges what the analysis computed (the model, the brackets and
growth vector, weights and privileged coordinates with their verified orders, the
homogeneous approximation and identity (2), the residual with certified constants of
(4) in the style of (11)-(13), Proposition 3.1 with the actuation matrix ``D``, the stage
cost (7) and the conclusion of Theorem 3.5) into ``templates/proof.tex.j2``;
:func:`write_proof` writes it and optionally compiles it with ``pdflatex``.  For a model
with drift (the boat) the document follows the paper's Section 4 instead (no brackets,
the homogeneity parameters found by the search).

The mathematics is only arranged here: every formula comes from the analysis objects
(through ``sympy.latex``) and every constant from :mod:`designer.certificate`.

Examples
--------
>>> from designer import analyze, load_model
>>> tex = proof_sketch(analyze(load_model("diffdrive")))
>>> tex.startswith("\\\\documentclass")
True
"""

from __future__ import annotations

import re
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any, Mapping

import numpy as np
import sympy as sp

from ..certificate import ResidualCertificate, analysis_certificate, format_constant, format_lower
from ..control._fallbacks import CONTINUATIONS
from ..errors import LatexError, LatexNotFound
from ._latex import (
    LINE_WIDTH,
    _alpha_power,
    _dilated_latex,
    _dot,
    _frame_label,
    _plain_tuple,
    _rows,
    _tex,
    _tuple,
    _vector,
    _visible_length,
    sketch_letter,
    tex_escape,
    tex_listing,
    tex_name,
)
from ._templating import load_template
from .report import rise_text

__all__ = ["INSTALL_HINT", "LatexError", "LatexNotFound", "ProofFiles", "proof_sketch", "write_proof", "TEX_PACKAGES"]

TEMPLATE = "proof.tex.j2"

#: Debian/Ubuntu packages that provide what the document and its tests need.
TEX_PACKAGES = ("texlive-latex-base", "texlive-latex-recommended", "poppler-utils")
"""``pdflatex`` and the packages the document uses (``geometry``, ``amsmath``, ``booktabs``,
``listings``); ``poppler-utils`` gives ``pdftotext``, which the tests use to read the PDF."""

INSTALL_HINT = f"apt-get install {' '.join(TEX_PACKAGES[:2])}"
"""How to get ``pdflatex`` on Debian or Ubuntu (``sudo`` where needed)."""

PDFLATEX_TIMEOUT = 180
"""Seconds allowed for one pdflatex run."""

"""About how many visible characters of a formula go on one displayed line."""


@dataclass(frozen=True)
class ProofFiles:
    """What :func:`write_proof` produced.

    Attributes
    ----------
    tex: the LaTeX source.
    pdf: the compiled PDF, or ``None`` when not compiled.
    log: pdflatex's log file of the last run, or ``None``.
    warnings: the ``LaTeX Warning`` lines of that log (empty for a clean run).
    """

    tex: Path
    pdf: Path | None = None
    log: Path | None = None
    warnings: tuple[str, ...] = ()


def _sketch_letters(model) -> str | None:
    """The sentence that says which names of the model :func:`sketch_letter` sets apart, or ``None``."""
    act = model.actuation
    names = [*model.states, *model.inputs, *(p for p, _ in model.parameters), *(act.inputs if act else ())]
    pairs = [(sketch_letter(n), sp.latex(sp.Symbol(n))) for n in dict.fromkeys(str(n) for n in names)]
    pairs = [(sans, plain) for sans, plain in pairs if sans is not None]
    if not pairs:
        return None
    listed = ", ".join(f"${sans}$" for sans, _ in pairs)
    own = ", ".join(f"${plain}$" for _, plain in pairs)
    noun, be = ("name", "is") if len(pairs) == 1 else ("names", "are")
    return f"The model's {noun} {listed} {be} set in sans serif, apart from this sketch's own {own}."


def _model_context(model) -> dict:
    states = list(model.states)
    ctx: dict[str, Any] = {
        "name": tex_name(model.name),  # any string: escaped, and shortened if absurdly long
        "description": [tex_escape(line) for line in model.description.strip().splitlines() if line.strip()],
        "source": tex_escape(model.source or "given in code"),
        "states": _tuple(states),
        "inputs": _tuple(model.inputs),
        "parameters": [(_tex(p), _tex(v)) for p, v in model.parameters],
        "setpoint": ", ".join(f"{_tex(s)} = {_tex(v)}" for s, v in zip(states, model.setpoint)),
        "setpoint_is_origin": all(sp.sympify(v) == 0 for v in model.setpoint),
        "state_bounds": [
            (_tex(s), _tex(iv.start), _tex(iv.end)) for s, iv in getattr(model, "state_bounds", ()) if hasattr(iv, "start")
        ],
        "n": model.n,
        "m": model.m,
        "actuation": None,
        "sketch_letters": _sketch_letters(model),
    }
    if model.G is not None:
        ctx["G"] = _tex(model.G)
        ctx["qdot"] = _vector(_dot(s) for s in states)
        ctx["v"] = _vector(model.inputs)
        ctx["fields"] = ", \\quad ".join(f"X_{{{i + 1}}} = {_vector(X)}" for i, X in enumerate(model.vector_fields))
    else:
        ctx["f_rows"] = [r for s, fi in zip(states, model.f) for r in _rows(_dot(s), fi)]
    act = model.actuation
    if act is not None:
        ctx["actuation"] = {
            "D": r"\operatorname{diag}" + _tuple(act.D),
            "D_values": r"\operatorname{diag}" + _tuple(model.numeric(d) for d in act.D),
            "inputs": _tuple(act.inputs),
            "u": _vector(act.inputs),
            "vdot": _vector(_dot(v) for v in model.inputs),
        }
    return ctx


#: LaTeX characters of a component of identity (2) beyond which its two sides get lines of their own.
LONG_ROW = 160


def _homogeneity_rows(states, inputs, h, r, s, tau, *, name: str = "h", start: int = 0) -> list[str]:
    """Identity (2) component by component: ``h_j(Lambda x, Delta u) = alpha^(r_j + tau) h_j(x, u)``."""
    weights = dict(zip(states, r)) | dict(zip(inputs, s))
    rows = []
    for j, (hj, rj) in enumerate(zip(h, r)):
        if j < start:
            continue
        lhs = rf"{name}_{{{j + 1}}}(\Lambda_\alpha \boldsymbol x, \Delta_\alpha \boldsymbol u)"
        hj = sp.sympify(hj)
        if hj == 0:
            rows.append(f"{lhs} &= 0")
            continue
        power = _alpha_power(sp.sympify(rj) + tau)
        # a sum or a negative term times the power needs its parentheses: alpha^2 (-a - b), not alpha^2 - a - b
        factor = rf"\left({_tex(hj)}\right)" if power and (hj.is_Add or hj.could_extract_minus_sign()) else _tex(hj)
        dilated = _dilated_latex(hj, weights)
        # a long component on one line ran 218 pt past the page (a trial's towing robot): the
        # dilated form and its factored power on lines of their own
        joint = " \\\\\n  &" if len(dilated) + len(factor) > LONG_ROW else " "
        rows.append(f"{lhs} &= {dilated}{joint}= {power}\\,{factor}")
    return rows


def _domain_reason(adm) -> str:
    """Why the radius is limited, in words with LaTeX formulas."""
    sub, arg = getattr(adm, "subexpression", None), getattr(adm, "argument", None)
    kind = getattr(adm, "kind", "")
    if sub is None or arg is None:
        return tex_escape(adm.reason)
    if kind == "tan":
        return rf"${_tex(sub)}$ needs ${_tex(arg)}$ to stay between two consecutive poles of $\tan$"
    if kind == "positive":
        return rf"${_tex(sub)}$ needs ${_tex(arg)} > 0$ on the box"
    if kind == "atan2":
        return rf"${_tex(sub)}$ needs its second argument positive or its first nonzero on the box"
    return rf"${_tex(sub)}$ needs ${_tex(arg)} \neq 0$ on the box"


def _residual_context(residual, cert: ResidualCertificate) -> dict:
    states, inputs = tuple(residual.states), tuple(residual.inputs)
    alpha = sp.Dummy("alpha", positive=True)  # the sketch's own, apart from a model's alpha
    dil = {v: alpha ** sp.sympify(w) * v for v, w in zip(states, residual.r)}
    dil |= {v: alpha ** sp.sympify(w) * v for v, w in zip(inputs, residual.s)}
    tau_term = "" if sp.sympify(residual.tau) == 0 else r"+ \tau "
    rows = []
    for j, (c, order, rj) in enumerate(zip(residual.components, residual.orders, residual.r)):
        c = sp.sympify(c)
        if order is None or cert.components[j] is None:
            rows.append({"j": j + 1, "zero": True})
            continue
        scaled = sp.factor_terms(c.xreplace(dil))  # the style of (11)-(13): alpha (cos(alpha^2 theta) - 1) v1
        if _visible_length(_tex(scaled)) > LINE_WIDTH:
            scaled = sp.expand(c.xreplace(dil), deep=False)  # a sum, to be cut between its terms
        R_j = f"R_{{{j + 1}}}"
        dilated = rf"{R_j}(\Lambda_\alpha \boldsymbol x, \Delta_\alpha \boldsymbol u)"
        lines = _rows(R_j, c) + _rows(dilated, scaled)
        lines.append(
            rf"|{dilated}| &\le {format_constant(cert.components[j])}\, {_alpha_power(cert.exponents[j])}"
            rf" \le M \alpha^{{{_tex(rj)} {tau_term}+ \eta}}"
        )
        rows.append(
            {
                "j": j + 1,
                "zero": False,
                "rows": lines,
                "order": _tex(order),
                "r": _tex(rj),
                "K": _tex(cert.exponents[j]),
                "Kpow": _alpha_power(cert.exponents[j]),
                "M": format_constant(cert.components[j]),
                "lower": format_lower(cert.lower[j]),
            }
        )
    adm = cert.admissible
    zeros = [f"R_{{{row['j']}}}" for row in rows if row["zero"]]
    return {
        "rows": [row for row in rows if not row["zero"]],
        "zeros": " = ".join(zeros),
        "rho": _tex(cert.rho),
        "rho_float": f"{float(cert.rho):.6g}",
        "rho_is_rational": sp.sympify(cert.rho).is_Rational,
        "eta": _tex(cert.eta),
        "M": format_constant(cert.M),
        "margin": None if residual.eta is None else _tex(residual.eta),
        "method": tex_escape(cert.method),
        "admissible_finite": adm.is_finite,
        "admissible": _tex(adm.bound) if adm.is_finite else r"\infty",
        "admissible_float": f"{float(adm.bound):.6g}" if adm.is_finite else "",
        "admissible_exact": adm.exact,
        "admissible_reason": _domain_reason(adm),
        "evaluations": cert.evaluations,
        "tau": _tex(residual.tau),
        "r": _tuple(residual.r),
        "s": _tuple(residual.s),
        "all_zero": not any(not row["zero"] for row in rows),
    }


def _cost_context(cost) -> dict:
    vars_ = list(cost.variables)
    terms = [
        {"var": _tex(v), "r": _tex(rv), "exp": _tex(e), "weight": _tex(w)}
        for v, rv, e, w in zip(vars_, cost.r, cost.exponents, cost.cost_weights)
    ]
    in_states = sp.sympify(cost.in_states)
    expression = sp.sympify(cost.expression)
    rows = _rows(r"\ell", expression)
    numbered = [row + r" \nonumber" for row in rows[:-1]] + [rows[-1] + r" \label{eq:cost}"]
    return {
        "d": _tex(cost.d),
        "terms": terms,
        "numbered_rows": numbered,
        "in_states_rows": _rows(r"\ell", in_states) if in_states != expression else [],
        "plain": tex_listing(str(expression)),
        "plain_in_states": tex_listing(str(in_states)) if in_states != expression else "",
        "variables": _tuple(vars_),
        "weights_all_one": all(sp.sympify(w) == 1 for w in cost.cost_weights),
    }


def _settings_of(settings, controller=None):
    """The settings to state: the controller's where there is one, a mapping as attributes."""
    if controller is not None:
        settings = controller.settings
    return SimpleNamespace(**settings) if isinstance(settings, Mapping) else settings


def _settings_context(settings, controller=None, origins=None) -> list[tuple[str, str]] | None:
    settings = _settings_of(settings, controller)
    origins = origins or {}
    if settings is None:
        return None
    rows: list[tuple[str, str]] = []
    dt = getattr(settings, "dt", None)
    N = getattr(settings, "horizon", None)
    if dt is not None:
        rows.append(("sampling time $\\delta_t$", f"${float(dt):g}$ s"))
    if N is not None:
        rows.append(("horizon (intervals)", f"$N = {int(N)}$"))
    if dt is not None and N is not None:
        rows.append(("prediction horizon", f"$T = N \\delta_t = {float(dt) * int(N):g}$ s"))

    def bounds(pairs, whence=lambda name: "") -> str:
        items = pairs.items() if isinstance(pairs, Mapping) else pairs
        out = []
        for name, value in items:
            lo, hi = value if isinstance(value, (tuple, list)) else (-float(value), float(value))
            name = getattr(name, "name", str(name))
            out.append(f"${float(lo):g} \\le {_tex(sp.Symbol(name))} \\le {float(hi):g}${whence(name)}")
        return ", ".join(out) if out else "none"

    def told(setting: str) -> str:  # a trial's proposed speed bounds read as the user's: where each came from
        origin = origins.get(setting)
        return f" ({tex_escape(origin)})" if origin and origin != "default" else ""

    if hasattr(settings, "input_bounds"):
        rows.append(("input bounds $\\mathcal U$", bounds(settings.input_bounds, lambda name: told("input_bounds"))))
    if controller is not None:
        # what the controller enforces: the model's own bounds merged with the settings'
        enforced = [
            (s.name, (lo, hi))
            for s, lo, hi in zip(controller.model.states, controller.x_lb, controller.x_ub)
            if np.isfinite(lo) or np.isfinite(hi)
        ]
        declared = {sym.name for sym, _ in controller.model.state_bounds}
        rows.append(("state bounds",
                     bounds(enforced, lambda name: " (model)" if name in declared else told("state_bounds"))))
    elif hasattr(settings, "state_bounds"):
        rows.append(("state bounds", bounds(settings.state_bounds)))
    for attr, label in (("integrator", "integrator"), ("steps", "integrator steps per interval"), ("solver", "NLP solver")):
        if hasattr(settings, attr):
            rows.append((label, tex_escape(getattr(settings, attr))))
    if hasattr(settings, "tolerance"):
        rows.append(("solver tolerance", f"${sp.latex(sp.Float(float(settings.tolerance), 3))}$"))
    if hasattr(settings, "max_iterations"):
        cold = getattr(settings, "cold_max_iterations", None)
        limit = f"${int(settings.max_iterations)}$" + ("" if cold is None else f" (from a cold guess ${int(cold)}$)")
        rows.append(("iteration limit per solve", limit))
    options = getattr(settings, "solver_options", ())
    options = options.items() if isinstance(options, Mapping) else options
    if options:
        # an "acceptable" termination (Ipopt's acceptable_tol and kin) ends solves short of the
        # tolerance above: a reader checking the accuracy of the values must see it
        # one per row: five on one line run past the page
        rows.extend(("solver options" if i == 0 else "", f"{tex_escape(str(k))} = {_option_tex(v)}")
                    for i, (k, v) in enumerate(options))
    return rows


def _applied_rule(settings, controller=None) -> str:
    """What a step applies, as text: the solution's first input, or with ``fallbacks`` the lowest
    of the plans compared (and the restarts' and continued solves' plans)."""
    s = _settings_of(settings, controller)
    if s is None or not getattr(s, "compares_plans", False):
        return ("the first input of each solution is applied (after a failed solve, that of the previous plan "
                "shifted by one interval)")
    text = ("at each step the first input of the lowest of several plans is applied: the solution, the previous plan "
            "shifted by one interval, standing still and a failed solve's last iterate, each valued by its inputs "
            "rolled out from the measured state")
    restarts = int(getattr(s, "restarts", 0) or 0)
    if restarts:
        text += (f"; where the value did not fall by ${float(s.restart_decrease):g}$ of the stage cost, the optima of "
                 f"${restarts}$ other initial guesses are among them, and a failed solve whose every plan would raise "
                 f"the value is solved on from its last iterate (at most ${CONTINUATIONS}$ more solves)")
    return text


def _option_tex(value) -> str:
    """A solver option's value as TeX: numbers in math (1e-06 as $1.0 \\cdot 10^{-6}$), the rest as text."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return f"\\texttt{{{tex_escape(str(value))}}}"
    number = sp.Integer(value) if isinstance(value, int) else sp.Float(float(value), 3)
    return f"${sp.latex(number)}$"


def _terminal_rest(settings, controller=None) -> str | None:
    """The velocity states held at 0 at the horizon's end (``terminal_rest``), as TeX, or ``None``."""
    if not getattr(_settings_of(settings, controller), "terminal_rest", False):
        return None
    if controller is None or controller.brake is None:
        return "$\\boldsymbol v(T) = \\boldsymbol 0$"
    return ", ".join(f"${_tex(controller.model.states[k])}(T) = 0$" for k in controller.brake.states)


def _frame_value(label: str, value) -> str:
    """``Y_j(p)`` as a transposed row, or as a column where the row would not fit the line."""
    row = f"{_tuple(value)}^{{\\top}}"
    if _visible_length(_frame_label(label)) + _visible_length(row) <= LINE_WIDTH:
        return row
    return r"\begin{pmatrix}" + r" \\ ".join(_tex(v) for v in value) + r"\end{pmatrix}"


def _lie_context(analysis) -> dict:
    la = analysis.lie_algebra
    pc = analysis.coordinates
    frame = [
        f"Y_{{{j + 1}}} &= {_frame_label(label)}, & Y_{{{j + 1}}}(p) &= {_frame_value(label, value)}, & w_{{{j + 1}}} &= {w}"
        for j, (label, value, w) in enumerate(zip(la.frame_labels, la.frame_values, la.weights))
    ]
    z_rows = []
    for zj, e, w, o in zip(pc.symbols, pc.z_of_q, pc.weights, pc.orders):
        rows = _rows(_tex(zj), e)
        rows[-1] += rf" && (w = {w},\ \operatorname{{ord}}_p = {o})"
        z_rows += rows
    inverse = [r for q, e in zip(analysis.model.states, pc.q_of_z) for r in _rows(_tex(q), e)]
    identity = all(sp.sympify(e) == q for e, q in zip(pc.z_of_q, analysis.model.states))
    return {
        "growth_vector": _plain_tuple(la.growth_vector),
        "degree": la.degree_of_nonholonomy,
        "regular": la.regular,
        "generic_growth_vector": _plain_tuple(la.generic_growth_vector),
        "brackets_tried": la.brackets_tried,
        "frame_rows": frame,
        "weights": _plain_tuple(pc.weights),
        "z_rows": z_rows,
        "inverse": inverse,
        "identity": identity,
        "symbols": _tuple(pc.symbols),
    }


def _drift_context(analysis) -> dict:
    hp = analysis.homogeneity
    proposal = getattr(analysis, "proposal", None)
    chosen = getattr(proposal, "chosen", None)
    constraints = []
    for c in getattr(chosen, "constraints", ()) or ():
        eq = getattr(c, "equation", None)
        constraints.append(
            rf"{_dot(c.state)}&:\ {_tex(c.term)}\ \text{{(degree }} {_tex(c.degree)}\text{{)}}"
            + (f", & {_tex(eq)}" if eq is not None else "")
        )
    rank = getattr(chosen, "accessibility_rank", None)
    return {
        "constraints": constraints,
        "accessibility_rank": rank,
        "n": len(hp.states),
        "runners_up": len(getattr(proposal, "runners_up", ()) or ()),
    }


def _deviation(name: str, result) -> str:
    """``name - p`` in LaTeX, ``p`` the state's setpoint (written as a rational multiple of pi
    where it is one, e.g. ``theta - pi/2``), or ``name`` where the setpoint is 0."""
    value = float(result.setpoint[list(result.state_names).index(name)])
    if value == 0:
        return _tex(sp.Symbol(name))
    p = sp.nsimplify(value, [sp.pi], tolerance=1e-12, rational=False)
    if value < 0:  # y + 1, not y - -1
        return _tex(sp.Symbol(name) + sp.UnevaluatedExpr(-p))
    return _tex(sp.Symbol(name) - sp.UnevaluatedExpr(p))


def _closed_loop_context(result) -> dict | None:
    """What the closed loop run with these settings showed (the proof sketch tells it as it was)."""
    if result is None:
        return None
    s = result.summary()
    out = {k: tex_escape(f"{v:g}") for k, v in (("duration", s["duration"]),) if v is not None}
    out.update(
        settled=bool(s["settled"]),
        settling_time=None if s["settling_time"] is None else f"{s['settling_time']:.2f}",
        first_time=None if s["first_accuracy_time"] is None else f"{s['first_accuracy_time']:.2f}",
        value_falls=bool(s["value_falls"]),
        converging=bool(s["value_falls"]) and s.get("value_stalled_since") is None,
        rise_steps=int(s.get("value_rise_steps") or 0),
        rises_after=int(s.get("value_rise_steps_after_settling") or 0),
        rise=None if s.get("value_rise_factor_max") is None else tex_escape(rise_text(s["value_rise_factor_max"])),
        failed=int(s["failed_steps"]),
        steps=int(s["steps"]),
        late=int(s.get("steps_over_dt") or 0),
        slowest=None if s.get("step_time_max") is None else f"{s['step_time_max']:.3g}",
        value_steps=max(0, int(result.V.size) - 1),  # from one sample's value to the next, as report.txt counts
        interrupted=bool(s["interrupted"]),
        outside=[
            (_deviation(name, result), f"{d['deviation']:.3g}", f"{d['tolerance']:.3g}")
            for name, d in s["out_of_tolerance"].items()
        ],
        tolerances=[(f"{tol:.3g}", ", ".join(f"${_tex(sp.Symbol(n))}$" for n in names))
                    for tol, names in result.tolerance_groups().items()],
        left_bounds=[(_tex(sp.Symbol(name)), f"{lo:.4g}", f"{hi:.4g}", f"{blo:.4g}", f"{bhi:.4g}")
                     for name, (lo, hi, blo, bhi) in result.metadata.get("bounds_left_between_samples", {}).items()],
    )
    return out


def _horizon_context(search) -> dict | None:
    """The horizon evidence: per horizon tried, the smallest decrease ratio and the samples."""
    if search is None:
        return None
    rows = []
    for t in search.trials:
        a = "--" if t.min_decrease is None else f"${sp.latex(sp.Float(t.min_decrease, 3))}$"
        parked = {True: "yes", False: "no", None: "--"}[t.parked]
        rows.append((str(t.horizon), f"{t.time:g}", a, str(len(t.loops)), parked, "yes" if t.stabilizing else "no"))
    shortest = search.shortest
    return {
        "rows": rows,
        "shortest": None if shortest is None else str(shortest),
        "shortest_time": None if shortest is None else f"{shortest * search.trials[0].dt:g}",
        "interrupted": bool(search.interrupted),
    }


def _context(analysis, certificate: ResidualCertificate, controller_settings, controller=None, result=None,
             origins=None) -> dict:
    model = analysis.model
    drift = model.kind == "drift"
    hp = analysis.homogeneity
    ctx: dict[str, Any] = {
        "drift": drift,
        "model": _model_context(model),
        "residual": _residual_context(analysis.residual, certificate),
        "settings": _settings_context(controller_settings, controller, origins),
        "applied": _applied_rule(controller_settings, controller),
        "closed_loop": _closed_loop_context(result),
        "version": _version(),
        "terminal_rest": _terminal_rest(controller_settings, controller),
    }
    ctx["h_rows"] = [
        r for x, hj in zip(hp.states, hp.h) for r in _rows(_dot(x), hj)
    ]
    ctx["homogeneity"] = {
        "r": _tuple(hp.r),
        "s": _tuple(hp.s),
        "tau": _tex(hp.tau),
        "tau_zero": sp.sympify(hp.tau) == 0,
        "tau_positive": bool(sp.sympify(hp.tau) > 0),
        "rows": _homogeneity_rows(hp.states, hp.inputs, hp.h, hp.r, hp.s, hp.tau),
        "states": _tuple(hp.states),
        "inputs": _tuple(hp.inputs),
        "plain_r": _plain_tuple(hp.r),
    }
    if drift:
        ctx["drift_info"] = _drift_context(analysis)
        ctx["cost"] = _cost_context(analysis.stage_cost)
        ctx["extension"] = None
    else:
        ctx["lie"] = _lie_context(analysis)
        ext = analysis.extension
        if ext is not None:
            ehp = ext.homogeneity
            ctx["extension"] = {
                "states": _tuple(ehp.states),
                "inputs": _tuple(ehp.inputs),
                "r": _tuple(ehp.r),
                "s": _tuple(ehp.s),
                "tau": _tex(ehp.tau),
                "h_rows": [r for x, hj in zip(ehp.states, ehp.h) for r in _rows(_dot(x), hj)],
                "rows": _homogeneity_rows(
                    ehp.states, ehp.inputs, ehp.h, ehp.r, ehp.s, ehp.tau, name=r"\bar h", start=len(hp.states)
                ),
                "n_kin": len(hp.states),
                "plain_r": _plain_tuple(ehp.r),
            }
            ctx["cost"] = _cost_context(ext.stage_cost)
        else:
            ctx["extension"] = None
            ctx["cost"] = _cost_context(analysis.stage_cost)
    return ctx


def _version() -> str:
    try:
        from .. import __version__

        return __version__
    except ImportError:  # pragma: no cover
        return "unknown"


# ---------------------------------------------------------------------------------------
# rendering
# ---------------------------------------------------------------------------------------
def _environment():
    import jinja2

    env = jinja2.Environment(
        block_start_string=r"\BLOCK{",
        block_end_string="}",
        variable_start_string=r"\VAR{",
        variable_end_string="}",
        comment_start_string=r"\#{",
        comment_end_string="}",
        line_comment_prefix="%#",
        trim_blocks=True,
        lstrip_blocks=True,
        autoescape=False,
        keep_trailing_newline=True,
        undefined=jinja2.StrictUndefined,
    )
    env.filters["rows"] = lambda rows: " \\\\\n  ".join(rows)
    return env


def proof_sketch(
    analysis,
    certificate: ResidualCertificate | None = None,
    controller_settings=None,
    *,
    controller=None,
    result=None,
    horizon=None,
    reruns=(),
    origins: Mapping[str, str] | None = None,
) -> str:
    """The LaTeX source of the proof sketch for one analysis.

    Parameters
    ----------
    analysis:
        :class:`designer.analysis.Analysis` (driftless) or the drift analysis
        (:class:`designer.drift.DriftAnalysis`).
    certificate:
        Constants of (4); default :func:`designer.certificate.analysis_certificate`
        with its defaults (``eta`` of the residual, ``rho = min(1, ...)``).
    controller_settings:
        Optional :class:`designer.control.controller.ControllerSettings` (or a mapping with the
        same field names) to list the MPC settings.
    controller:
        Optional :class:`designer.control.controller.MPCController`: its settings and the state
        bounds it enforces (the model's merged with the settings') are listed instead.
    result:
        Optional closed loop (:class:`designer.control.simulation.SimulationResult`) run with
        these settings: whether it parked is stated, and a run that did not park is not
        called stabilizing.
    horizon:
        Optional :class:`designer.control.horizon.HorizonSearch`: the smallest decrease ratio
        per horizon tried and the number of samples, as the evidence for the horizon used.
    reruns:
        The closed loops (:class:`designer.Rerun`) run before ``result``
        (:func:`designer.run_until_parked`): the sketch says why the horizon or the duration
        is longer than proposed.
    origins:
        ``{setting: origin}`` (``"proposed"``, ``"model file"``, ...; :meth:`DesignSettings.origin
        <designer.settings.DesignSettings.origin>`): the bounds are listed with where they came from.

    Returns
    -------
    str
        A complete LaTeX document (``pdflatex``, packages of TeX Live's
        ``latex-base``/``latex-recommended``).
    """
    if certificate is None:
        certificate = analysis_certificate(analysis)
    ctx = _context(analysis, certificate, controller_settings, controller, result, origins)
    ctx["horizon"] = _horizon_context(horizon)
    ctx["stalled"] = [tex_escape(run.describe()) for run in reruns if run.stalled]
    ctx["converging"] = [tex_escape(run.describe()) for run in reruns if not run.stalled]
    template = _environment().from_string(load_template(TEMPLATE))
    return template.render(**ctx).lstrip()  # the template's leading comment lines leave blank lines


def _slug(model) -> str:
    source = getattr(model, "source", "") or ""
    base = source.split(":", 1)[1] if source.startswith("library:") else Path(source).stem if source else model.name
    slug = re.sub(r"[^A-Za-z0-9]+", "-", base).strip("-").lower()
    return slug or "model"


def _warnings(log_text: str) -> tuple[str, ...]:
    lines = log_text.splitlines()
    out = []
    for i, line in enumerate(lines):
        if "LaTeX Warning:" in line or "Package rerunfilecheck Warning" in line:
            # warnings wrap over following lines until an empty one
            text = line
            for nxt in lines[i + 1 : i + 4]:
                if not nxt.strip():
                    break
                text += " " + nxt.strip()
            out.append(text)
    return tuple(out)


def _errors(log_text: str) -> str:
    lines = log_text.splitlines()
    picked = [ln for i, ln in enumerate(lines) if ln.startswith("!") or re.match(r"^\S+\.tex:\d+:", ln)]
    return "; ".join(picked[:5]) or "see the log"


def write_proof(
    analysis,
    out_dir: "str | Path | OutputFolder",
    pdf: bool = False,
    *,
    certificate: ResidualCertificate | None = None,
    controller_settings=None,
    controller=None,
    result=None,
    horizon=None,
    reruns=(),
    stem: str | None = None,
    force: bool = False,
    origins: Mapping[str, str] | None = None,
) -> ProofFiles:
    """Write the proof sketch to ``out_dir/<stem>.tex`` and, with ``pdf=True``, compile it.

    Parameters
    ----------
    analysis: the analysis (driftless or with drift).
    out_dir: directory to write into (created if missing), or a checked
        :class:`designer.products._files.OutputFolder`.  A folder holding files designer did
        not write is refused (``force`` writes anyway); see :mod:`designer.products._files`.
    pdf: run ``pdflatex -interaction=nonstopmode -halt-on-error`` twice (for references).
    certificate, controller_settings, controller, result, horizon, reruns, origins: as for :func:`proof_sketch`.
    stem: file name without extension; default ``proof-<model>``.
    force: write into a folder holding other files (files of the same names are replaced).

    Raises
    ------
    OutputError
        ``out_dir`` cannot be written, or holds files designer did not write.
    LatexNotFound
        ``pdf=True`` but ``pdflatex`` is not installed.
    LatexError
        pdflatex failed (the message quotes the first errors of the log).
    """
    from ._files import OutputFolder

    stem = stem or f"proof-{_slug(analysis.model)}"
    if isinstance(out_dir, OutputFolder):
        folder = out_dir
    else:
        folder = OutputFolder(out_dir, force=force, writes=(f"{stem}.*",), option="out_dir")
    text = proof_sketch(analysis, certificate, controller_settings, controller=controller, result=result, horizon=horizon,
                        reruns=reruns, origins=origins)
    tex_path = folder.write_text(f"{stem}.tex", text)
    if not pdf:
        return ProofFiles(tex=tex_path)
    exe = shutil.which("pdflatex")
    if exe is None:
        raise LatexNotFound(
            f"pdflatex was not found on PATH, so the proof sketch was written as LaTeX only ({tex_path}). "
            f"Install TeX Live (Debian/Ubuntu: `{INSTALL_HINT}`) and run again, or compile the .tex "
            "elsewhere with `pdflatex` (twice, for the references).",
            tex=tex_path,
        )
    log_path = folder.path / f"{stem}.log"
    # compiled in a staging folder: pdflatex's .aux and a half-written .pdf never reach the output folder
    with folder.stage() as stage:
        (stage / tex_path.name).write_text(text, encoding="utf-8")
        staged_log = stage / log_path.name
        for _ in range(2):
            try:
                run = subprocess.run(
                    [exe, "-interaction=nonstopmode", "-halt-on-error", "-file-line-error", tex_path.name],
                    cwd=stage,
                    stdin=subprocess.DEVNULL,
                    stdout=subprocess.PIPE,
                    stderr=subprocess.STDOUT,
                    timeout=PDFLATEX_TIMEOUT,
                    check=False,
                )
            except subprocess.TimeoutExpired as exc:
                raise LatexError(f"pdflatex did not finish within {PDFLATEX_TIMEOUT} s on {tex_path}.") from exc
            if run.returncode != 0:
                log_text = staged_log.read_text(encoding="latin-1") if staged_log.exists() else run.stdout.decode("latin-1")
                if staged_log.exists():  # kept, for the message points to it
                    folder.commit(staged_log)
                raise LatexError(f"pdflatex failed on {tex_path}: {_errors(log_text)} (log: {log_path}).")
        log_text = staged_log.read_text(encoding="latin-1")
        staged_pdf = stage / f"{stem}.pdf"
        pdf_path = folder.commit(staged_pdf) if staged_pdf.exists() else None
        folder.commit(staged_log)
    return ProofFiles(tex=tex_path, pdf=pdf_path, log=log_path, warnings=_warnings(log_text))
