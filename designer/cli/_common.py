"""What the commands share: the model argument, the settings options, and the one way a
command turns them into a :class:`~designer.Design`.

Every command that needs an analysis or a controller calls :func:`make_design`, so that
``designer analyze``, ``simulate``, ``controller``, ``design`` and ``proof`` give the same
model the same settings, cost and controller.
"""

from __future__ import annotations

import argparse
import math
import os
import re
import sys
from typing import Any

from ..errors import SettingsError

__all__ = [
    "add_analysis_arguments",
    "add_closed_loop_arguments",
    "add_controller_arguments",
    "add_force_argument",
    "add_model_argument",
    "changes_from_args",
    "load_model_from_args",
    "make_design",
    "parse_assignments",
    "parse_max_length",
]


def add_model_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("model", metavar="MODEL", help="library name (see `designer models`) or path to a .toml model file")
    p.add_argument("--setpoint", default=None, help="override the setpoint, e.g. 'phi=pi/6,theta=0'")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--max-length", default=None, metavar="K",
                   help="longest Lie bracket the rank condition tries (an integer >= 1; default: no limit but the "
                   "time budget); the [cost] setting max_length")


def add_analysis_arguments(p: argparse.ArgumentParser) -> None:
    """The symbolic choices (Remark 3.2, (7)) and the certificate of (4)."""
    g = p.add_argument_group("analysis (defaults: the paper's; a model file may state them in [cost])")
    g.add_argument("--tau", default=None, help="degree of homogeneity (Remark 3.2), default 0")
    g.add_argument("--d", default=None, help="degree d of the stage cost (default 2 lcm(r, s))")
    g.add_argument("--d-rule", choices=("lcm", "prod"), default=None, help="rule for d when not given")
    g.add_argument("--rho", default=None, help="radius of the certificate's box |z|, |v| <= rho (default: chosen)")
    g.add_argument("--eta", default=None, help="exponent eta of (4) (default: the residual's, the largest possible)")
    g.add_argument("--budget", default=None, metavar="SECONDS",
                   help="time budget of each symbolic stage (default 300 s, or DESIGNER_BUDGET)")
    g.add_argument("--subdivisions", default=None, metavar="N",
                   help="box pieces per residual component for the certificate (default 1000): more refine its bound")


def add_controller_arguments(p: argparse.ArgumentParser) -> None:
    """How (6) is discretised and solved."""
    from ..control.settings import INTEGRATORS, SOLVERS, VARIABLE_SCALINGS, WARM_STARTS

    g = p.add_argument_group("controller (defaults: the model file's [controller], else ControllerSettings)")
    g.add_argument("--dt", default=None, help="sampling time in s")
    g.add_argument("--horizon", default=None, help="number of intervals N (with a proposed dt: T kept, dt = T / N)")
    g.add_argument("--bounds", default=None, help="input bounds, e.g. 'u1=0.2,u2=pi/5' (|u| <= b) or 'u1=-1:2'")
    g.add_argument("--state-bounds", default=None, help="state bounds, e.g. 'phi=pi/3'")
    g.add_argument("--solver", choices=SOLVERS, default=None, help="NLP solver (default ipopt)")
    g.add_argument("--integrator", choices=INTEGRATORS, default=None, help="integrator over one interval (default rk4)")
    g.add_argument("--warm-start", choices=WARM_STARTS, default=None, help="initial guess after the first solve")
    g.add_argument("--tolerance", default=None, help="solver tolerance (default 1e-13)")
    g.add_argument("--variable-scaling", choices=VARIABLE_SCALINGS, default=None,
                   help="'dilation': each solve divides the states and inputs by their sizes at the measured "
                   "state (proposed from a degree of nonholonomy of 3 on); 'none': the model's units")
    g.add_argument("--jit", action=argparse.BooleanOptionalAction, default=None,
                   help="compile the interval map and its derivatives to C (needs a C compiler); --no-jit to turn off")
    g.add_argument("--time-limit", default=None, metavar="SECONDS",
                   help="wall time a warm-started solve may take (Ipopt); a late solve is a failed step "
                   "and the shifted plan is applied")
    g.add_argument("--solver-option", action="append", default=None, metavar="KEY=VALUE", dest="solver_option",
                   help="an option of the solver, added to the model file's or replacing one of them "
                   "(repeatable; VALUE a number, true/false or text, 'quoted' to keep a number text); KEY= "
                   "removes the option KEY. A model file's options are for its solver: with --solver "
                   "another one they are not passed")


def add_force_argument(p: argparse.ArgumentParser, *, file: bool = False) -> None:
    """``--force``: write over what is at ``--out`` although designer did not write it.

    Without it, a command writes only into a new or empty folder or one designer wrote before
    (its manifest lists the files), and replaces a single file only when designer generated it
    (:mod:`designer.products._files`).
    """
    if file:
        text = "replace --out even if designer did not write that file"
    else:
        text = "write into --out even if it holds files designer did not write (files of the same names are replaced)"
    p.add_argument("--force", action="store_true", help=text)


def add_closed_loop_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("closed loop (defaults: the model file's [closed_loop])")
    g.add_argument("--start", default=None,
                   help="start state, absolute, e.g. 'x=-1.5,y=0.75'; unlisted states start at the setpoint")
    g.add_argument("--duration", default=None,
                   help="simulated seconds (default: the file's, else proposed by the degree of nonholonomy)")
    g.add_argument("--state-tolerances", default=None,
                   help="tolerances for 'parked', e.g. 'x=0.01,phi=0.05' (default 1 mm for lengths, 1 degree for angles)")
    g.add_argument("--plant-tolerance", default=None,
                   help="absolute tolerance of the simulated plant (CVODES; default 1e-13, proposed 1e-18 from a "
                        "degree of nonholonomy of 4 on)")


def add_rerun_arguments(p: argparse.ArgumentParser) -> None:
    """``--retries`` and ``--longer-runs``: how often a closed loop that did not park because of a
    proposed horizon or duration is run again (:func:`designer.run_until_parked`)."""
    from .._design import LONGER_RUNS, STALL_RETRIES

    p.add_argument("--retries", default=str(STALL_RETRIES), metavar="K",
                   help=f"a closed loop that stalls under a proposed horizon is run again with twice the horizon "
                        f"(the same dt), at most K times (default {STALL_RETRIES}; 0: never)")
    p.add_argument("--longer-runs", default=str(LONGER_RUNS), metavar="K",
                   help=f"a closed loop that did not park within a proposed duration while its value still fell is "
                        f"run again for twice the duration, at most K times (default {LONGER_RUNS}; 0: never)")


def rerun_counts(args: argparse.Namespace) -> tuple[int, int]:
    """``(retries, longer_runs)`` of :func:`add_rerun_arguments`, checked (exit 2 for nonsense)."""
    return (parse_count(args.retries, "--retries", "reruns with twice the horizon after a stall", minimum=0),
            parse_count(args.longer_runs, "--longer-runs", "reruns for twice the duration", minimum=0))


def say_rerunning(rerun, change: dict) -> None:
    """stderr, before a closed loop runs again (``on_rerun`` of :func:`designer.run_until_parked`)."""
    option = "--retries" if rerun.stalled else "--longer-runs"
    print(f"designer: the closed loop did not park ({rerun.describe()}); running it again {rerun.announce(change)} "
          f"({option} 0 stops at the first run)", file=sys.stderr)


def parse_assignments(text: str | None, what: str) -> dict[str, str]:
    """``"a=1,b=pi/6"`` -> ``{"a": "1", "b": "pi/6"}`` (a name given twice is an error).

    Names come back in Unicode's NFKC form, the form in which the model's names are declared
    (as Python reads identifiers), so ``ℓ=1`` names the parameter ``l`` and ``x=1,ｘ=2`` names
    ``x`` twice.
    """
    import unicodedata

    if not text:
        return {}
    out: dict[str, str] = {}
    for part in text.split(","):
        if "=" not in part:
            raise SettingsError(f"{what}: expected NAME=VALUE pairs separated by commas, got {part!r}.")
        k, v = (s.strip() for s in part.split("=", 1))
        name = unicodedata.normalize("NFKC", k)
        if not name:
            raise SettingsError(f"{what}: {part.strip()!r} has no name; write NAME=VALUE, e.g. phi=pi/6.")
        if name in out:
            same = "" if name == k else f" (it reads as {name!r})"
            raise SettingsError(f"{what}: {k!r} is given twice{same}; give each name once.")
        out[name] = v
    return out


def _bounds(text: str | None, what: str) -> dict[str, object]:
    out: dict[str, object] = {}
    for name, value in parse_assignments(text, what).items():
        out[name] = tuple(value.split(":", 1)) if ":" in value else value
    return out


def changes_from_args(args: argparse.Namespace) -> dict[str, Any]:
    """The settings given on the command line, by their names in :data:`designer.settings.SETTING_GROUPS`."""
    from ..model import parse_number

    changes: dict[str, Any] = {}
    for name in ("tau", "d", "d_rule", "rho", "eta", "subdivisions", "dt", "horizon", "solver", "integrator",
                 "warm_start", "tolerance", "variable_scaling", "jit", "time_limit", "duration",
                 "plant_tolerance"):
        value = getattr(args, name, None)
        if value is not None:
            changes[name] = value
    for name, meaning in (("horizon", "the number of intervals N"), ("subdivisions", "box pieces per residual component")):
        if changes.get(name) is not None:
            changes[name] = parse_count(changes[name], f"--{name}", meaning)
    text = getattr(args, "max_length", None)
    if text is not None:
        changes["max_length"] = parse_max_length(text)
    if getattr(args, "bounds", None) is not None:
        changes["input_bounds"] = _bounds(args.bounds, "--bounds")
    if getattr(args, "state_bounds", None) is not None:
        changes["state_bounds"] = _bounds(args.state_bounds, "--state-bounds")
    for name, option in (("start", "--start"), ("state_tolerances", "--state-tolerances")):
        text = getattr(args, name, None)
        if text:
            changes[name] = {k: parse_number(v, where=f"{option} {k}") for k, v in parse_assignments(text, option).items()}
    return changes


def parse_count(text: str, option: str, meaning: str, minimum: int = 1, hint: str = "") -> int:
    """A whole number of at least ``minimum`` given on the command line, or one clear error.

    >>> parse_count("40", "--horizon", "the number of intervals N")
    40
    """
    value = str(text).strip()
    if not re.fullmatch(r"\+?[0-9]+", value) or int(value) < minimum:
        raise SettingsError(f"{option} must be an integer >= {minimum} ({meaning}), got {text!r}{hint}.",
                            field=option.lstrip("-").replace("-", "_"))
    return int(value)


def parse_seconds(text: str, option: str) -> float:
    """A positive, finite number of seconds given on the command line, or one clear error.

    >>> parse_seconds("2.5", "--demo-duration")
    2.5
    """
    from ..model import parse_number

    value = float(parse_number(str(text), where=option))
    if not (value > 0 and math.isfinite(value)):
        raise SettingsError(f"{option} must be a positive number of seconds, got {text!r}.")
    return value


def parse_max_length(text: str) -> int:
    """``--max-length K``: the longest Lie bracket the rank condition tries, an integer >= 1.

    >>> parse_max_length("9")
    9
    """
    return parse_count(text, "--max-length", "the longest Lie bracket the rank condition tries",
                       hint="; leave it out to search up to the time budget")


def load_model_from_args(args: argparse.Namespace):
    from ..model import load_model, parse_number

    model = load_model(args.model)
    over = parse_assignments(getattr(args, "setpoint", None), "--setpoint")
    if over:
        # checked here, before any work: each value a finite real number (parse_number), then the
        # names, the model's bounds and its domain at the new setpoint (Model.with_setpoint)
        values = {k: parse_number(v, where=f"--setpoint {k}", field="setpoint", entry=k) for k, v in over.items()}
        model = model.with_setpoint(values)
    return model


def make_design(args: argparse.Namespace, *, certify: bool, quiet: bool = False, **extra: Any):
    """Model and settings from the command line -> :func:`designer.design`, with a progress bar."""
    budget = getattr(args, "budget", None)
    if budget is not None:
        budget = parse_seconds(budget, "--budget")
    previous = os.environ.get("DESIGNER_BUDGET")
    try:
        if budget is not None:  # the stages read their budget from the environment when they start
            os.environ["DESIGNER_BUDGET"] = repr(float(budget))
        return _design_from_args(args, certify, quiet, extra)
    finally:  # for this command only (main() may run again in the same process)
        if budget is not None:
            if previous is None:
                os.environ.pop("DESIGNER_BUDGET", None)
            else:
                os.environ["DESIGNER_BUDGET"] = previous


def _design_from_args(args: argparse.Namespace, certify: bool, quiet: bool, extra: dict):
    from .._design import design
    from ..progress import STAGES, stage_progress
    from ..settings import design_settings

    from ._solver_options import apply_solver_options, check_solver_options, parse_solver_options

    model = load_model_from_args(args)
    changes = changes_from_args(args)
    changes.update(extra)
    edits = parse_solver_options(getattr(args, "solver_option", None))
    settings = design_settings(model, changes, origin="command line")
    kept = settings.origin("solver_options")
    if "solver_options" not in changes and kept.origin == "command line":  # dropped with --solver
        print(f"note: {kept.why}; give {settings.controller.solver}'s own with --solver-option KEY=VALUE",
              file=sys.stderr)
    if settings.controller.solver_options and settings.origin("solver_options").from_file:
        # a model file's options, tried before any work as the command line's are
        check_solver_options(settings.controller.solver, dict(settings.controller.solver_options), settings.controller,
                             where=f"{model.source or model.name}: solver_options")
    if edits:  # before any work: an option of the wrong kind, one the solver does not have, one not there to remove
        check_solver_options(settings.controller.solver, edits, settings.controller)
        apply_solver_options({**_proposable_options(settings), **dict(settings.controller.solver_options)}, edits)
    if "certify" not in changes and settings.certificate.certify != certify:
        # what the command itself needs: `analyze` and `design` certify (4), `simulate` does not
        settings = settings.with_changes({"certify": certify}, origin="command", why=f"designer {args.command}")
    if model.kind == "drift":
        from ..drift import DRIFT_STAGES as stages
    else:
        stages = STAGES
    if settings.certificate.certify:
        stages = (*stages, "certificate")
    with stage_progress(disable=quiet or args.no_progress, stages=stages) as step:
        d = design(model, settings, progress=step)
    if edits:
        # over the design's options, after the proposal: an option given adds to those the design
        # would use (the file's, or the proposed ones) instead of replacing them all
        from dataclasses import replace

        options = apply_solver_options(d.settings.controller.solver_options, edits)
        why = "--solver-option " + " ".join(f"{k}=" if v is None else f"{k}={v!r}" for k, v in edits.items())
        d = replace(d, settings=d.settings.with_changes({"solver_options": options}, origin="command line", why=why))
    return d


def _proposable_options(settings) -> dict:
    """The solver options the proposal may still add (:func:`designer.proposal.propose_settings`):
    Ipopt's acceptable levels, when nobody stated options."""
    from ..proposal import IPOPT_ACCEPTABLE

    if not settings.proposal.propose or "solver_options" in settings.stated() or settings.controller.solver != "ipopt":
        return {}
    return dict(IPOPT_ACCEPTABLE)
