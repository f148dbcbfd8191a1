"""Human-readable text report of an analysis (the CLI's default output).

It reads the same dictionary as ``--json`` so that both outputs always agree and
driftless and drift analyses share one printer.
"""

from __future__ import annotations

import math

from ..control._fallbacks import CONTINUATIONS
from ..control.settings import PLANT_RELATIVE_TOLERANCE
from ._text import powers_of_ten

__all__ = ["format_closed_loop", "format_design_report", "format_report"]

def _vec(xs) -> str:
    return "(" + ", ".join(str(x) for x in xs) + ")"


#: The report's own symbols, with what they are there: a model's parameter ``tau`` printed
#: beside "homogeneity ... tau = 0" reads as the same thing (a new-user trial).
REPORT_SYMBOLS = {
    "tau": "the homogeneity degree", "R": "the residual", "alpha": "the dilation", "eta": "the exponent of (4)",
    "rho": "the box of (4)", "M": "the constant of (4)", "d": "the cost's degree", "l": "the stage cost",
}


def format_report(doc: dict) -> str:
    """Format the dictionary of :meth:`Analysis.to_dict` as a text report."""
    out: list[str] = []
    add = out.append
    add(f"Model: {doc['name']} ({doc['kind']})")
    add(f"  states  q = {_vec(doc['states'])}")
    add(f"  inputs  v = {_vec(doc['inputs'])}")
    if doc.get("parameters"):
        add("  parameters: " + ", ".join(f"{k} = {v}" for k, v in doc["parameters"].items()))
    add("  setpoint p: " + ", ".join(f"{k} = {v}" for k, v in doc["setpoint"].items()))
    shared = [name for name in (*doc["states"], *doc["inputs"], *doc.get("parameters", {})) if name in REPORT_SYMBOLS]
    if shared:
        add("  note: " + ", ".join(f"{name} ({REPORT_SYMBOLS[name]})" for name in dict.fromkeys(shared))
            + (" is also this report's own; in the model's expressions it is the model's" if len(set(shared)) == 1
               else " are also this report's own; in the model's expressions they are the model's"))
    if "growth_vector" in doc:
        add("")
        add("Lie algebra at p")
        add(f"  growth vector          {_vec(doc['growth_vector'])}")
        add(f"  degree of nonholonomy  {doc['degree_of_nonholonomy']}")
        add(f"  point is               {'regular' if doc['regular'] else 'SINGULAR (growth vector jumps nearby)'}")
        add(f"  adapted frame          {', '.join(doc['frame'])}")
        add("")
        add("Privileged coordinates (order verified = weight)")
        defined = [f"{z} = {e}" for z, e in zip(doc["privileged_symbols"], doc["privileged_coordinates"])]
        width = max(map(len, defined), default=0)
        for text, w, o in zip(defined, doc["weights"], doc["orders"]):
            add(f"  {text:<{width}}    w = {w}, ord_p = {o}")
    add("")
    add("Homogeneous approximation h")
    names = doc.get("privileged_symbols", doc["states"])
    moved = [(k, v) for k, v in doc["setpoint"].items() if str(v).strip() not in ("0", "0.0")]
    if "privileged_symbols" not in doc and moved:
        # a model with drift is approximated in its deviations, named as its states (a trial read
        # the cost's x**4 of a disk parked at x = 1 as the position itself)
        add("  in the deviations from p, named as the states ("
            + ", ".join(f"{k} for {k} - ({v})" if any(c in str(v) for c in "+-*/ ") else f"{k} for {k} - {v}"
                        for k, v in moved)
            + "), as are R, the box of (4) and the stage cost's first line")
    for z, h in zip(names, doc["approximation"]):
        add(f"  d{z}/dt = {h}")
    hom = doc["homogeneity"]
    add(f"  homogeneity (Definition 2.1): r = {_vec(hom['r'])}, s = {_vec(hom['s'])}, tau = {hom['tau']}")
    res = doc["residual"]
    add("")
    add("Residual R = f - h (condition (4))")
    for z, c, o in zip(names, res["components"], res["orders"]):
        add(f"  R[{z}] = {c}" + ("" if o is None else f"    lowest power of alpha: {o}"))
    add(f"  eta = {res['eta']}" if res["eta"] is not None
        else "  eta: any (R = 0, so (4) holds for every eta > 0, with M = 0)")
    cert = res.get("certificate")
    if cert:
        add(f"  certified (interval arithmetic): rho = {cert['rho_exact']}, eta = {cert['eta']}, M = {cert['M']:.4g}, "
            f"M_i = {_vec('0' if m is None else f'{m:.4g}' for m in cert['components'])}"
            + (f", {cert['seconds']:.2f} s" if cert.get("seconds") is not None else ""))
        if cert.get("stopped"):
            add(f"  refinement stopped: {cert['stopped']}")
    if "candidates" in doc and doc["candidates"]:
        add("")
        add("Candidates (best first)")
        for c in doc["candidates"]:
            add(f"  r = {_vec(c['r'])}, s = {_vec(c['s'])}, tau = {c['tau']}, d = {c['d']}")
    cost = doc["stage_cost"]
    add("")
    add(f"Stage cost (7), d = {cost['d']}")
    add("  l = " + powers_of_ten(cost['expression']))
    if cost["in_states"] != cost["expression"]:
        add("    = " + powers_of_ten(cost['in_states']) + "   (in the model's states)")
    ext = doc.get("extension")
    if ext:
        add("")
        add("Second-order extension (5), Proposition 3.1")
        add(f"  states x = {_vec(ext['states'])}, inputs u = {_vec(ext['inputs'])}")
        add(f"  hbar = {_vec(ext['approximation'])}")
        add(f"  rbar = {_vec(ext['r'])}, sbar = {_vec(ext['s'])}, tau = {ext['tau']}")
        add(f"  stage cost, d = {ext['stage_cost']['d']}:")
        add("  l = " + powers_of_ten(ext['stage_cost']['expression']))
        if ext["stage_cost"]["in_states"] != ext["stage_cost"]["expression"]:
            add("    = " + powers_of_ten(ext['stage_cost']['in_states']) + "   (in the model's states)")
    return "\n".join(out)


#: The settings shown in a design report, in this order (the others are in analysis.json).
_REPORTED = (
    "dt", "horizon", "input_bounds", "state_bounds", "cost_weights", "sizes", "solver", "solver_options", "integrator",
    "steps", "tolerance", "max_iterations", "cold_max_iterations", "objective_scale", "variable_scaling", "warm_start",
    "restarts", "fallbacks", "terminal_rest", "jit", "start", "duration", "state_tolerances", "plant_tolerance",
)


_NAME_WIDTH = max(map(len, _REPORTED))


def format_design_report(d) -> str:
    """The report of a :class:`~designer.Design`: the analysis, the certified constants
    of (4), the controller's settings with where each came from, and the design's notes."""
    from ..certificate import format_constant

    lines = [format_report(d.analysis.to_dict(d.certificate))]
    c = d.certificate
    if c is not None:
        box = "|x|, |u|" if d.analysis.model.kind == "drift" else "|z|, |v|"
        lines.append(f"\nResidual bound (4): |R_i| <= M alpha^(r_i + tau + eta) on {box} <= rho")
        lines.append(f"  rho = {c.rho}, eta = {c.eta}, M = {format_constant(c.M)}")
    lines.append(format_design_settings(d))
    return "\n".join(lines)


def format_design_settings(d, title: str = "Settings") -> str:
    """The settings part of :func:`format_design_report`: the controller's, the cost's and the
    closed loop's settings with where each came from, then the design's notes (``designer
    design`` prints it again, titled for the last run, after a rerun)."""
    lines: list[str] = []
    s = d.settings
    values = {
        **{k: getattr(s.controller, k) for k in ("dt", "horizon", "solver", "integrator", "tolerance", "max_iterations",
                                                 "cold_max_iterations", "objective_scale", "warm_start", "restarts",
                                                 "jit")},
        "variable_scaling": "dilation, every variable divided by its size at the measured state"
        if s.controller.variable_scaling == "dilation"
        else (None if s.origin("variable_scaling").origin == "default" else s.controller.variable_scaling),
        "fallbacks": ("the lowest of the solve, the shifted plan, a failed solve's iterate and standing still, "
                      "each rolled out" if s.controller.compares_plans else "no, the solve's plan (the shifted plan "
                      "after a failure)") if s.origin("fallbacks").origin != "default" or s.controller.restarts else None,
        "terminal_rest": "v(T) = 0, every plan ends with the speeds at rest" if s.controller.terminal_rest
        else (None if s.origin("terminal_rest").origin == "default" else "no"),
        # the integrator's sub-steps (RK4) or finite elements (collocation); CVODES chooses its own
        "steps": {"rk4": f"{s.controller.steps} RK4 steps per interval",
                  "collocation": f"{s.controller.steps} finite elements per interval"}.get(s.controller.integrator),
        "input_bounds": _bounds(s.controller.input_bounds),
        "state_bounds": _bounds(s.controller.state_bounds),
        "cost_weights": s.analysis.cost_weights,
        "sizes": s.analysis.sizes,
        "start": ", ".join(f"{k} = {v:g}" for k, v in d.start),
        "duration": f"{s.closed_loop.duration:g} s",
        "state_tolerances": ", ".join(f"{k} = {v:g}" for k, v in s.closed_loop.state_tolerances) or None,
        "plant_tolerance": f"{s.closed_loop.plant_tolerance:g} absolute (CVODES, relative {PLANT_RELATIVE_TOLERANCE:g})",
        # "none" when someone cleared them (a change of solver), nothing when nobody stated any
        "solver_options": ", ".join(f"{k} = {v!r}" for k, v in s.controller.solver_options)
        or (None if s.origin("solver_options").origin == "default" else "none"),
    }
    model_bounds = [
        (sym.name, (float(d.control_model.numeric(i.start)), float(d.control_model.numeric(i.end))))
        for sym, i in d.control_model.state_bounds
    ]
    if model_bounds:  # what the controller enforces: the model's bounds, the settings' winning
        merged = dict(model_bounds) | dict(s.controller.state_bounds)
        values["state_bounds"] = _bounds(sorted(merged.items()))
        kept = [name for name, _ in model_bounds if name not in dict(s.controller.state_bounds)]
        if kept and s.controller.state_bounds:  # not the settings' own: say where they come from
            values["state_bounds"] += f" ({', '.join(kept)}: the model's [bounds])"
    lines.append(f"\n{title}: controller (6), cost (7), closed loop, for {d.control_model.name}")
    reasons: list[tuple[str, str]] = []
    for name in _REPORTED:
        value = values[name]
        o = s.origin(name)
        if name == "state_bounds" and o.origin == "default" and model_bounds:
            o = type(o)(name, "model file", "[bounds]")
        if value is None or (value == "" and o.origin == "default"):
            continue
        if isinstance(value, tuple):
            value = powers_of_ten("(" + ", ".join(str(v) for v in value) + ")")
        tag = o.origin
        if o.why and o.origin not in ("default",):
            if (o.origin, o.why) not in reasons:
                reasons.append((o.origin, o.why))
            tag += f" {reasons.index((o.origin, o.why)) + 1}"
        lines.append(f"  {name:<{_NAME_WIDTH}} {value!s:<40} [{tag}]")
    for k, (origin, why) in enumerate(reasons, 1):
        lines.append(f"  [{origin} {k}] {why}")
    for note in d.notes:
        lines.append(f"\nNote: {note}")
    return "\n".join(lines)


def _bounds(pairs) -> str:
    return ", ".join(f"{k} in [{lo:g}, {hi:g}]" for k, (lo, hi) in pairs) or "none"


def _tolerance_text(tol: float, names=(), speeds=()) -> str:
    """A tolerance with the unit a reader needs: ``0.0175 rad (1 degree; ...)``, ``0.001 (m, ...)``,
    and for speeds judged by what they move (wheel speeds) their own units."""
    from ..control.simulation import ANGLE_TOLERANCE

    if tol == ANGLE_TOLERANCE:
        return f"{tol:.3g} rad (1 degree; per second for a rate)"
    if names and set(names) <= set(speeds) and round(math.log10(tol), 9) % 1:
        return f"{tol:.3g} (a speed in its own units: it moves what it moves by at most that one's tolerance a second)"
    return f"{tol:.3g} (m, or m/s for a speed)"


def rise_text(factor: float) -> str:
    """A one-step rise of the value: ``0.66 %`` below a doubling, ``a factor 7.4e+03`` above
    (the report and the proof sketch word it alike)."""
    return f"{100 * (factor - 1):.2g} %" if factor < 2 else f"a factor {factor:.3g}"


def _chatter(result, since: float) -> str:
    """``"; not at rest: its inputs chatter, u2 switching its sign at 275 of 276 steps ..."`` where
    an input flips its sign at most steps of a stall: a trial's towing robot sat still to 1.4 cm
    with its turning torque swinging between its bounds at every step, which "held short" alone
    did not tell."""
    import numpy as np

    U = result.u[int(np.searchsorted(result.t, since)):]
    if U.shape[0] < 4:
        return ""
    said = []
    for j, name in enumerate(result.input_names):
        sign = np.sign(U[:, j])
        flips = int(np.count_nonzero(sign[1:] * sign[:-1] < 0))
        # at rest an input's round-off flips its sign too: a chatter swings at a run's scale
        swings = np.median(np.abs(U[:, j])) > 0.01 * np.max(np.abs(result.u[:, j]))
        if flips > (U.shape[0] - 1) / 2 and swings:
            said.append(f"{name} switching its sign at {flips} of {U.shape[0] - 1} steps (up to |{name}| = "
                        f"{np.max(np.abs(U[:, j])):.3g})")
    return "; not at rest: its inputs chatter, " + ", ".join(said) if said else ""


def _remedies(result, stalled: bool) -> str:
    """What to try after a run that did not park, with this run's numbers (``stalled``: its value
    stopped falling, and a longer run is not among them)."""
    settings = result.metadata.get("settings") or {}
    N, dt = settings.get("horizon"), settings.get("dt") or result.dt
    run = result.metadata.get("planned_duration") or (float(result.t[-1] - result.t[0]) if result.t.size > 1 else 0.0)
    longer = f" (--duration {2 * run:g})" if run > 0 else " (--duration SECONDS)"
    if N:
        horizon = (f"a longer horizon time T = N dt, now {N * dt:g} s (--horizon {2 * N} --dt {dt:g} for "
                   f"{2 * N * dt:g} s; --horizon alone keeps T where dt is proposed)")
    else:
        horizon = "a longer horizon time T = N dt (--horizon N --dt DT)"
    rest = ("`designer horizon MODEL` to search for a horizon; where moving costs more than being away, larger "
            "sizes of the velocities and inputs ([cost] sizes)")
    if not stalled and result.value_falls:  # still on its way: a longer horizon changes nothing the run lacked
        return f"a longer run{longer} first: the value fell at every step, and it was still falling; else {horizon}, or {rest}"
    # a stalled run stays where it is: more of it shows nothing new
    longer = "" if stalled else f", a longer run{longer}"
    never = ""
    if stalled and result.V.size > 1 and result.V[-1] >= 0.99 * result.V[0]:
        # standing still from the start: no horizon helps a system that cannot be steered back
        never = ("; it never moved: if no horizon moves it, check that the approximation is null controllable "
                 "from this start (Theorem 3.5 assumes it, and the tool does not check it)")
    return f"{horizon}{longer}, or {rest}{never}"


def _passing(result, s, t: float) -> str:
    """What the paper's first time means in this run: the pose may reach its tolerance at speed
    and leave it again (a rolling coin crossed x = 0 at 1 m/s), long before the run settles."""
    stays = result.pose_settling_time()
    if stays is not None and stays <= t:
        return "" if s["settled"] or result.metadata.get("inside_until_interrupted") is not None else (
            " (the pose alone, not every state)")
    if stays is None:
        later = ""
    elif result.t[-1] - stays < (result.dt or 0) * (1 - 1e-9):
        # inside for less than one interval (a run cut short): "stays" would rest on a sample or two
        later = f"; it is inside again at the end of the run, from t = {stays:.2f} s"
    else:
        later = f"; it stays inside from t = {stays:.2f} s"
    return f" (passing through: the pose left its tolerance again{later})"


def format_closed_loop(result) -> str:
    """What the closed loop showed, in plain words: parked or not, and what to try."""
    s = result.summary()
    lines = ["Closed loop"]
    t = s["first_accuracy_time"]
    if s["settled"]:
        lines.append(f"  parked: every state inside its tolerance from t = {s['settling_time']:.2f} s to the end "
                     f"({s['duration']:g} s); within "
                     + "; ".join(f"{_tolerance_text(tol, names, result.velocities)} on {', '.join(names)}"
                                 for tol, names in result.tolerance_groups().items()))
    else:
        failure = result.metadata.get("plant_failure")
        planned = result.metadata.get("planned_duration")
        of = f" of {planned:g} s" if planned and (failure or s["interrupted"]) and planned > s["duration"] else ""
        lines.append(f"  DID NOT PARK within {s['duration']:g} s{of}" + (" (interrupted)" if s["interrupted"] else "")
                     + (" (the plant failed)" if failure else ""))
        if failure:
            lines.append(f"    {failure}; bounds hold at the samples only: try a shorter sampling time (--dt), or "
                         "tighter bounds on the speeds that move a bounded state (--state-bounds)")
        for name, dev in s["out_of_tolerance"].items():
            lines.append(f"    {name}: |deviation| = {dev['deviation']:.3g} at the end (tolerance {dev['tolerance']:.3g})")
        if s["settling_time"] is not None and not s["interrupted"]:
            lines.append(f"    every state inside its tolerance from t = {s['settling_time']:.2f} s, less than one "
                         f"sampling interval ({result.dt:g} s) before the end: too short to call it parked")
        inside = result.metadata.get("inside_until_interrupted")
        if s["interrupted"] and inside is not None:
            lines.append(f"    every state inside its tolerance from t = {inside:.2f} s until the interruption "
                         "(parked means until the end of the run)")
    lines.append("  first sub-mm, sub-degree pose (the paper's figure): "
                 + ("not reached" if t is None else f"t = {t:.2f} s" + _passing(result, s, t)))
    rise = s["value_increase_max"]
    if rise is None:
        lines.append("  value function: fewer than two steps")
    elif not result.V.any():
        lines.append("  value function: 0 throughout (the run starts at the setpoint and stays there)")
    elif s["value_falls"]:
        line = "  value function fell at every step"
        later = s.get("value_rise_steps_after_settling") or 0
        if later:
            n, factor, k = result.value_rises(after_settling=True)
            line += (f" until the run settled; after it, with every state inside its tolerance, it rose at {n} "
                     f"step{'s' if n != 1 else ''} by up to {rise_text(factor)} (at {result.V[k + 1] / result.V[0]:.1e} "
                     "V(0))")
            from ..control.simulation import VALUE_STEP_TOLERANCE

            climb = s.get("value_climb_after_settling")
            if climb is not None and climb > 1 + VALUE_STEP_TOLERANCE:
                line += (f", and from its lowest after settling to its end by {rise_text(climb)} "
                         f"(to {result.V[-1] / result.V[0]:.1e} V(0))")
        lines.append(line)
    else:
        n, later = s["value_rise_steps"], s.get("value_rise_steps_after_settling") or 0
        before = (" before the run settled" + (f" (and at {later} after it)" if later else "")) if s["settled"] else ""
        line = (f"  value function ROSE at {n} of {max(0, result.V.size - 1)} steps{before}, by up to "
                f"{rise_text(s['value_rise_factor_max'])} in one step (at t = {s['value_rise_time']:.2f} s)")
        from ..control.simulation import VALUE_RISE_TOLERANCE

        if rise <= VALUE_RISE_TOLERANCE:
            line += f"; each rise below {VALUE_RISE_TOLERANCE:g} V(0)"
        lines.append(line)
    stall = s.get("value_stalled_since")
    if stall is not None:
        from ..control.simulation import STALL_FALL

        level = f" (at {result.V[-1] / result.V[0]:.1e} V(0))" if result.V[0] > 0 else ""
        lines.append(f"  stalled: from t = {stall:.2f} s to the end the value fell by less than "
                     f"{100 * STALL_FALL:g} %{level}: the loop is held short of the setpoint, in a local optimum of the "
                     f"horizon's problem, and running longer will not move it{_chatter(result, stall)}")
    later = s.get("failed_steps_after_settling") or 0
    lines.append(f"  failed solves: {s['failed_steps']} of {s['steps']}"
                 + (f" ({later} of them after the run settled)" if later else "")
                 + ("; a failed step applies the previous plan shifted by one interval (or the failed solve's iterate "
                    "rolled out), it does not stop the run" if s["failed_steps"] else "")
                 + "; solve time median "
                 f"{1e3 * (s['solve_time_median'] or 0):.1f} ms, max {1e3 * (s['solve_time_max'] or 0):.1f} ms")
    if s.get("restart_steps"):
        n = s["restart_steps"]
        lines.append(f"  restarts: at {n} step{'s' if n != 1 else ''} whose value did not fall enough, "
                     f"{s['restart_solves']} other initial guesses solved; a lower optimum found at "
                     f"{s['restarted_steps']} of {n}")
    if s.get("shift_kept_steps"):
        n = s["shift_kept_steps"]
        lines.append(f"  shifted plan kept: at {n} step{'s' if n != 1 else ''} the solve ended above the previous plan "
                     "shifted by one interval, which was applied instead")
    if s.get("rest_steps"):
        n = s["rest_steps"]
        lines.append(f"  stood still: at {n} step{'s' if n != 1 else ''} the solve ended above the plan of standing "
                     "still, which was applied instead")
    if s.get("continued_steps"):
        n = s["continued_steps"]
        lines.append(f"  continued: at {n} step{'s' if n != 1 else ''} a failed solve, whose every plan would have raised "
                     f"the value, was solved on from its last iterate (at most {CONTINUATIONS} more solves)")
    left = result.metadata.get("bounds_left_between_samples")
    if left:
        ranges = "; ".join(f"{name} from {lo:.4g} to {hi:.4g} (bounds {blo:.4g}, {bhi:.4g})"
                           for name, (lo, hi, blo, bhi) in left.items())
        lines.append(f"  between the samples, outside its bounds: {ranges}; the controller holds them at the samples "
                     "only: tighter [bounds], a shorter dt or a lower bound on the rate that moves it keep the plant inside")
    if s["step_time_max"] is not None:
        late = s["steps_over_dt"]
        verdict = "every step within dt" if not late else f"{late} step{'s' if late != 1 else ''} took longer than dt"
        used = result.metadata.get("settings", {})
        if late and used.get("jit") is False:
            # uncompiled, a solve takes 5 to 20 times as long (docs/controller.md): the first thing to change
            integrator = used.get("integrator", "rk4")
            verdict += (" (the NLP was not compiled: --jit compiles it with gcc, for the RK4 integrator only)"
                        if integrator == "rk4" else
                        f" (the NLP was not compiled: only the RK4 integrator is, and this run used {integrator})")
        lines.append(f"  real time: first solve {1e3 * s['first_solve_time']:.1f} ms (from rest), then at most "
                     f"{1e3 * s['step_time_max']:.1f} ms per step against dt = {1e3 * result.dt:.0f} ms: {verdict}")
    if not s["settled"] and not s["interrupted"] and not result.metadata.get("plant_failure"):
        lines.append("  try: " + _remedies(result, stalled=stall is not None))
    return "\n".join(lines)
