"""Write the MPC (6) as C: CasADi-generated solver and functions, a controller, a demo, a Makefile.

:func:`write_c_controller` writes into a folder (``designer controller MODEL --language c
--out DIR``)::

    mpc_casadi.c/.h  CasADi code generation of the NLP solver of (6) and of the functions the
                     controller needs: the cost of a plan, the interval map F (for the warm
                     start's shift), the dynamics and the stage cost (7) (to check a state), one
                     fine RK4 step of the plant (for the demo)
    mpc_casadi_warm.c/.h  the solver of the warm-started solves, when their options differ
    mpc_stages.c     with ``jit`` and Ipopt: the compiled stage functions of the NLP's derivatives
    mpc.c/.h         the controller: ``mpc_step(ctl, x, u, &info)``, the same steps as
                     :meth:`designer.control.controller.MPCController.solve` (state check, shifted
                     warm start, objective scale, failed steps following the shifted plan)
    mpc_demo.c       the paper's closed loop without Python (plant simulated in C), or, with
                     ``--solve``, the input for each state read from stdin
    Makefile         ``make -C DIR`` builds ``mpc_demo`` and ``libmpc.so`` with gcc

Written again into the same folder, it removes the optional files of the earlier generation
that the new one does not make (``mpc_stages.c`` after turning ``jit`` off, ...), but only
those the folder's manifest lists as designer's.

The NLP is the controller's own: its transcription and its solver options
(:meth:`~designer.control.controller.MPCController.solver_options`), the cold and the warm ones.
With ``jit`` and Ipopt it is the controller's NLP itself, whose derivatives call compiled stage
functions (``mpc_stages.c`` is their code).  Otherwise it is the controller built again with
``expand=False, jit=False`` (:func:`_mx_controller`), whose NLP is one mapped call of the RK4
interval map: the generated code holds the interval map and its derivatives once, instead of the
``N`` inlined copies of the expanded NLP (4.5 MB of C for the differential drive at ``N = 20``,
minutes of gcc).  The problem, the solver and its options are the same, so the inputs are the
Python controller's (``tests/test_c_controller.py`` checks 1e-6; measured, bit for bit with
``jit`` and to about 1e-15 without).

Solvers: CasADi 3.8 generates all three of ``ControllerSettings.solver``.
``sqpmethod`` (with ``qrqp``) is plain C; ``ipopt`` and ``fatrop`` generate the calls of their C
interfaces, which the Makefile links against the libraries of the ``casadi`` wheel (found at
generation time; ``make CASADI_DIR=...`` elsewhere).  A solver CasADi cannot generate would be
replaced by ``sqpmethod`` with the exact Hessian (:data:`FALLBACK_SOLVER`), said in the notes.
The generated ``sqpmethod`` returns no status, so the controller checks its KKT residuals
against the tolerances itself (the criterion CasADi's ``sqpmethod`` uses for ``success``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import casadi as ca
import numpy as np

from ..control._scaling import axis_cost
from ..control._transcription import rk4
from ..control.controller import PAST_BOUND, MPCController
from ..control.simulation import default_accuracy, default_tolerances
from ..errors import SettingsError
from ._files import OutputFolder, marker_line
from ._templating import load_template

__all__ = ["FALLBACK_SOLVER", "GENERATED_SOLVERS", "CControllerFiles", "C_FILES", "write_c_controller"]

#: Solvers whose ``nlpsol`` CasADi 3.8 turns into C.
GENERATED_SOLVERS = ("ipopt", "fatrop", "sqpmethod")
#: What replaces a solver CasADi cannot generate: SQP with the exact Hessian and qrqp, plain C.
FALLBACK_SOLVER = "sqpmethod"
#: The files :func:`write_c_controller` writes; ``mpc_casadi_warm.c/.h`` only when the warm solves
#: take other options than the first, ``mpc_stages.c`` only for the NLP of compiled stages.
C_FILES = ("mpc_casadi.c", "mpc_casadi.h", "mpc_casadi_warm.c", "mpc_casadi_warm.h", "mpc_stages.c",
           "mpc.h", "mpc.c", "mpc_demo.c", "Makefile")
STAGES_FILE = "mpc_stages.c"
WARM_FILES = ("mpc_casadi_warm.c", "mpc_casadi_warm.h")
#: Libraries of the casadi wheel each solver's generated code calls.
_LIBRARIES = {"ipopt": ("ipopt",), "fatrop": ("fatrop", "blasfeo"), "sqpmethod": ()}
#: Points of the demo's plant per sampling interval, each reached by 10 RK4 steps (as
#: :func:`designer.control.simulation.simulate` with ``plant="rk4"``, ``substeps=100``).
PLANT_SUBSTEPS = 100
_PLANT_RK4 = 10


@dataclass(frozen=True)
class CControllerFiles:
    """What :func:`write_c_controller` wrote.

    Attributes
    ----------
    folder: the output folder.
    files: the files written, in the order of :data:`C_FILES` (the optional ones when needed).
    solver: the NLP solver of the generated code.
    casadi_dir: the casadi installation the Makefile links against (``None``: not needed).
    notes: what the C controller does differently from the design (a replaced solver).
    removed: optional files of an earlier generation into the same folder that this one does
        not make (e.g. ``mpc_stages.c``), removed; only files designer wrote there.
    """

    folder: Path
    files: tuple[Path, ...]
    solver: str
    casadi_dir: Path | None
    notes: tuple[str, ...] = ()
    removed: tuple[str, ...] = ()


# -- C text -------------------------------------------------------------------------------
class _C(str):
    """Text already made safe for its place in the C sources (a literal or comment text)."""


def _c_string(value: object) -> _C:
    """``value`` as a C string literal: printable ASCII as it is (quote and backslash escaped),
    everything else as octal escapes of its UTF-8 bytes (no hex escape to swallow a digit)."""
    out = []
    for byte in str(value).encode("utf-8", "backslashreplace"):
        ch = chr(byte)
        if ch in '"\\':
            out.append("\\" + ch)
        elif 32 <= byte < 127 and ch != "?":  # '?' escaped: no trigraph
            out.append(ch)
        else:
            out.append(f"\\{byte:03o}")
    return _C('"' + "".join(out) + '"')


def _c_comment(value: object, limit: int = 200) -> _C:
    """``value`` as text inside a ``/* */`` comment: ASCII, no ``*/``, no line breaks."""
    text = str(value)
    if len(text) > limit:
        text = f"{text[:limit]}... ({len(text)} characters)"
    text = text.encode("ascii", "backslashreplace").decode("ascii")
    text = "".join(ch if 32 <= ord(ch) < 127 else f"\\x{ord(ch):02x}" for ch in text)
    return _C(text.replace("*/", "* /").replace("/*", "/ *"))


def _c_double(value: float) -> _C:
    v = float(value)
    if math.isnan(v):
        raise SettingsError("a NaN reached the C controller's constants; this is a bug, please report it.")
    if math.isinf(v):
        return _C("INFINITY" if v > 0 else "-INFINITY")
    return _C(repr(v))


def _c_array(values: Sequence[float]) -> _C:
    return _C("{" + ", ".join(_c_double(v) for v in values) + "}")


def _finalize(value: object) -> object:
    """Every ``{{ ... }}`` of the C templates: emitted text as it is, numbers, else comment text."""
    if isinstance(value, _C) or isinstance(value, (bool, int)):
        return value
    if isinstance(value, float):
        return _c_double(value)
    return _c_comment(value)


def _render(name: str, context: Mapping[str, object]) -> str:
    import jinja2

    env = jinja2.Environment(keep_trailing_newline=True, trim_blocks=True, lstrip_blocks=True,
                             undefined=jinja2.StrictUndefined, finalize=_finalize, autoescape=False)
    env.filters.update(cstr=_c_string, comment=_c_comment, cdouble=_c_double, carray=_c_array)
    return env.from_string(load_template(name)).render(**context)


# -- the CasADi functions -----------------------------------------------------------------
def _c_solver(controller: MPCController) -> tuple[str, tuple[str, ...]]:
    solver = controller.settings.solver
    if solver in GENERATED_SOLVERS:
        return solver, ()
    return FALLBACK_SOLVER, (
        f"CasADi cannot generate C for the solver {solver!r}; the C controller solves the same NLP with "
        f"{FALLBACK_SOLVER} (exact Hessian, qrqp), which converges to the same solution.",
    )


def _check_generable(controller: MPCController) -> None:
    s = controller.settings
    if s.integrator != "rk4":
        raise SettingsError(
            f"the C controller needs the RK4 interval map; integrator {s.integrator!r} calls a numerical "
            "integrator CasADi cannot generate as C. Use --integrator rk4 (integrator='rk4')."
        )


def _mx_controller(controller: MPCController, solver: str) -> MPCController:
    """The controller's NLP in MX form: the same transcription, one mapped call of F."""
    s = controller.settings
    if not s.expanded and not s.jit and s.solver == solver:
        return controller
    return MPCController(controller.model, controller.cost, s.replace(expand=False, jit=False, solver=solver))


def _nlp_source(controller: MPCController, solver: str) -> tuple[MPCController, list[ca.Function]]:
    """The controller whose NLP is generated, and the functions of ``mpc_stages.c``.

    With ``jit`` and Ipopt the controller's own NLP is generated: its derivatives are assembled
    from the stage functions of ``designer.control._stages``, which it calls in a compiled
    library; ``mpc_stages.c`` is the same code (``stage_functions`` and ``E``'s reverse
    derivative, under the names the NLP calls), so the C controller computes
    what the Python one does.  Otherwise the MX form of :func:`_mx_controller`.
    """
    if getattr(controller, "_structured", False) and controller.settings.solver == solver:
        from ..control._stages import library_functions

        return controller, library_functions(controller.F_dev)
    return _mx_controller(controller, solver), []


def _generated_options(ctl: MPCController, warm: bool) -> dict:
    opts = ctl.solver_options(warm)
    # the generated ipopt/fatrop solve then returns its status (0 converged, 1 failed, 2 a limit)
    opts["error_on_fail"] = True
    return opts


def _kkt_function(ctl: MPCController) -> ca.Function:
    """``kkt(w, p, lam_x, lam_g) -> (pr_inf, du_inf)``: the residuals ``sqpmethod`` tests."""
    nlp = ctl._nlp
    w, p, f, g = nlp["x"], nlp["p"], nlp["f"], nlp["g"]
    lam_x = ca.MX.sym("lam_x", w.shape[0])
    lam_g = ca.MX.sym("lam_g", g.shape[0])
    lbw, ubw = ca.DM(ctl._lbw - ctl._offset), ca.DM(ctl._ubw - ctl._offset)  # the NLP's plan: deviations
    pr = ca.mmax(ca.vertcat(ca.fmax(lbw - w, w - ubw), ca.fabs(g), 0))
    du = ca.norm_inf(ca.gradient(f, w) + ca.jtimes(g, w, lam_g, True) + lam_x)
    return ca.Function("mpc_kkt", [w, p, lam_x, lam_g], [pr, du], ["w", "p", "lam_x", "lam_g"], ["pr_inf", "du_inf"])


def _casadi_functions(
    controller: MPCController, solver: str
) -> tuple[list[ca.Function], ca.Function | None, list[ca.Function]]:
    """The functions of ``mpc_casadi.c``, the warm-start solver of ``mpc_casadi_warm.c`` (``None``:
    the warm solves take the first one's options) and the functions of ``mpc_stages.c``.

    The warm solver has a file of its own: CasADi names the callbacks of an Ipopt solve after
    its derivative functions, and two solves of the same NLP of stages in one file would define
    them twice.
    """
    ctl, stages = _nlp_source(controller, solver)
    cold, warm = _generated_options(ctl, False), _generated_options(ctl, True)
    funs = [ca.nlpsol("mpc_solve_cold", solver, ctl._nlp, cold)]
    warm_solver = ca.nlpsol("mpc_solve_warm", solver, ctl._nlp, warm) if warm != cold else None
    n, m = ctl.n, ctl.m
    x, u = ca.SX.sym("x", n), ca.SX.sym("u", m)
    w = ca.MX.sym("w", ctl._w.shape[0])
    h = ctl.settings.dt / PLANT_SUBSTEPS / _PLANT_RK4
    # in deviations from the setpoint, as the NLP (the model moved there: MPCController.F_dev), but the plant
    funs += [
        ca.Function("mpc_value", [w], [ctl._J_dev(w)], ["w"], ["J"]),
        ca.Function("mpc_interval", [x, u], list(ctl.F_dev(x, u)), ["x", "u"], ["xf", "qf"]),
        ca.Function("mpc_dynamics", [x, u], [ctl.f_dev(x, u)], ["x", "u"], ["xdot"]),
        ca.Function("mpc_stage_cost", [x, u], [ctl.l_dev(x, u)], ["x", "u"], ["l"]),
        ca.Function("mpc_plant_step", [x, u], [rk4(ctl.f, x, u, h, _PLANT_RK4)[0]], ["x", "u"], ["xf"]),
    ]
    if solver == "sqpmethod":
        funs.append(_kkt_function(ctl))
    if ctl.settings.variable_scaling == "dilation":
        funs.append(axis_cost(ctl.l_dev, np.zeros(n), n, m, name="mpc_axis_cost"))
    return funs, warm_solver, stages


def _generate_casadi(funs: Sequence[ca.Function], folder: Path, name: str = "mpc_casadi.c",
                     header: bool = True) -> None:
    cg = ca.CodeGenerator(name, {"with_header": header})
    for f in funs:
        cg.add(f)
    cg.generate(str(folder) + "/")


# -- the files ------------------------------------------------------------------------------
def _casadi_dir(solver: str) -> Path | None:
    if not _LIBRARIES[solver]:
        return None
    return Path(ca.__file__).resolve().parent


def _make_path(path: Path | None) -> _C:
    """A path as a Makefile value, or empty when make could not read it as written (a space, ``$``,
    ``#`` ...): the Makefile then asks ``python3`` where casadi is."""
    text = "" if path is None else str(path)
    return _C(text if all(ch.isascii() and (ch.isalnum() or ch in "/._+-") for ch in text) else "")


def _start_vector(controller: MPCController, start: Mapping[str, float] | Sequence[float] | None) -> np.ndarray:
    names = [s.name for s in controller.model.states]
    if start is None:
        return controller.setpoint.copy()
    if isinstance(start, Mapping):
        unknown = sorted(set(start) - set(names))
        if unknown:
            raise SettingsError(f"the demo's start names {unknown}, which are not states; the states are {names}.")
        x = np.array([float(start[nm]) if nm in start else float(p) for nm, p in zip(names, controller.setpoint)])
    else:
        x = np.asarray(start, dtype=float).ravel()
    return controller.check_state(x)


def _context(controller: MPCController, solver: str, has_warm: bool, start: np.ndarray, duration: float,
             casadi_dir: Path | None, notes: Sequence[str]) -> dict[str, object]:
    from .. import __version__

    s = controller.settings
    model = controller.model
    names = [sym.name for sym in model.states]
    accuracy = default_accuracy(model)
    tolerances = default_tolerances(model)
    scale = s.objective_scale
    lo = np.where(np.isfinite(controller.u_lb), controller.u_lb, -1.0)
    hi = np.where(np.isfinite(controller.u_ub), controller.u_ub, 1.0)
    tol_pr = tol_du = s.tolerance
    if solver == "sqpmethod":
        opts = dict(s.solver_options)
        tol_pr, tol_du = float(opts.get("tol_pr", tol_pr)), float(opts.get("tol_du", tol_du))
    return {
        "marker": _c_comment(marker_line(), limit=400),
        "version": _c_comment(__version__),
        "casadi_version": _c_comment(ca.__version__),
        "name": model.name,
        "name_c": _c_string(model.name),
        "n": controller.n,
        "m": controller.m,
        "N": controller.N,
        "dt": _c_double(s.dt),
        "solver": _c_comment(solver),
        "solver_c": _c_string(solver),
        "has_warm": int(has_warm),
        "warm_start": {"none": 0, "primal": 1, "primal-dual": 2}[s.warm_start],
        "warm_start_name": _c_comment(s.warm_start),
        "scale_by_value": int(scale == "value"),
        "scale": _c_double(1.0 if scale == "value" else float(scale)),
        "tolerance": _c_double(s.tolerance),
        "tol_pr": _c_double(tol_pr),
        "past_bound": _c_double(PAST_BOUND),
        "tol_du": _c_double(tol_du),
        "kkt": int(solver == "sqpmethod"),
        "scaled": int(s.variable_scaling == "dilation"),
        "max_iterations": int(s.max_iterations),
        "state_names": [_c_string(nm) for nm in names],
        "state_comments": [_c_comment(nm) for nm in names],
        "input_names": [_c_string(sym.name) for sym in model.inputs],
        "input_comments": [_c_comment(sym.name) for sym in model.inputs],
        "x_lb": _c_array(controller.x_lb),
        "x_ub": _c_array(controller.x_ub),
        # the last state's bounds: with terminal_rest the velocities end at 0
        "x_lb_end": _c_array(controller.end_bounds[0]),
        "x_ub_end": _c_array(controller.end_bounds[1]),
        "u_lb": _c_array(controller.u_lb),
        "u_ub": _c_array(controller.u_ub),
        "u_guess": _c_array((lo + hi) / 2 + 0.01 * (hi - lo) / 2),
        "setpoint": _c_array(controller.setpoint),
        "start": _c_array(start),
        "duration": _c_double(duration),
        "substeps": PLANT_SUBSTEPS,
        "accuracy_index": "{" + ", ".join(str(names.index(nm)) for nm, _ in accuracy) + "}",
        "accuracy_tol": _c_array([tol for _, tol in accuracy]),
        "accuracy_count": len(accuracy),
        "accuracy_c": _c_string(", ".join(f"{nm} {tol:g}" for nm, tol in accuracy) + " from the setpoint"),
        "tolerances": _c_array([dict(tolerances)[nm] for nm in names]),
        "tolerances_c": _c_string(", ".join(f"{nm} {tol:g}" for nm, tol in tolerances)),
        "tolerances_comment": _c_comment(", ".join(f"{nm} {tol:g}" for nm, tol in tolerances)),
        "casadi_dir": _make_path(casadi_dir),
        "libraries": _c_comment(" ".join(f"-l{lib}" for lib in _LIBRARIES[solver])),
        "needs_casadi": int(casadi_dir is not None),
        "notes": [_c_comment(note, limit=1000) for note in notes],
    }


def write_c_controller(
    controller: MPCController,
    out: OutputFolder | str | Path,
    *,
    start: Mapping[str, float] | Sequence[float] | None = None,
    duration: float = 20.0,
    force: bool = False,
) -> CControllerFiles:
    """Write the C controller of ``controller`` (the MPC (6) of a design) into the folder ``out``.

    Parameters
    ----------
    controller: the design's :class:`~designer.control.controller.MPCController` (``Design.controller``).
    out: the folder, or an :class:`~designer.products._files.OutputFolder` checked before.
    start: the demo's start (``{state: value}``, absolute, unlisted states at the setpoint, or a
        full state vector); default the setpoint.
    duration: seconds of the demo's closed loop (``round(duration / dt)`` steps).
    force: write into a folder holding other files too (when ``out`` is a path).

    Raises
    ------
    SettingsError
        The controller's integrator is not RK4 (CVODES and collocation cannot be generated),
        the duration is not a positive number, or the start is not a valid state.
    OutputError
        ``out`` cannot be written (:class:`~designer.products._files.OutputFolder`).
    """
    if not (isinstance(duration, (int, float)) and duration > 0 and math.isfinite(duration)):
        raise SettingsError(f"the demo's duration must be a positive number of seconds, got {duration!r}.")
    folder = out if isinstance(out, OutputFolder) else OutputFolder(out, force=force, writes=C_FILES)
    _check_generable(controller)
    x0 = _start_vector(controller, start)
    solver, notes = _c_solver(controller)
    s = controller.settings
    if s.restarts or s.compares_plans:  # said, not silently dropped
        notes = (*notes, "the C controller solves once per step and, after a failed solve, applies the previous plan "
                         "shifted by one interval; it has no restarts and no fallback plans (standing still, the "
                         "solves valued by their rolled-out inputs), which the design's Python controllers have: "
                         "its closed loop can differ from theirs")
    funs, warm_solver, stages = _casadi_functions(controller, solver)
    casadi_dir = _casadi_dir(solver)
    context = _context(controller, solver, warm_solver is not None, x0, float(duration), casadi_dir, notes)
    context["stages"] = int(bool(stages))
    templates = {"mpc.h": "c_mpc.h.j2", "mpc.c": "c_mpc.c.j2", "mpc_demo.c": "c_demo.c.j2", "Makefile": "c_Makefile.j2"}

    names = [nm for nm in C_FILES if (stages or nm != STAGES_FILE) and (warm_solver or nm not in WARM_FILES)]

    def writer(stage: Path) -> None:
        _generate_casadi(funs, stage)
        if warm_solver is not None:
            _generate_casadi([warm_solver], stage, WARM_FILES[0])
        if stages:
            _generate_casadi(stages, stage, STAGES_FILE, header=False)
        for name, template in templates.items():
            (stage / name).write_text(_render(template, context), encoding="utf-8")

    files = folder.write(names, writer)
    # an earlier generation's optional files this one does not make (only those designer wrote)
    removed = folder.remove_stale(nm for nm in C_FILES if nm not in names)
    return CControllerFiles(folder=folder.path, files=tuple(files), solver=solver, casadi_dir=casadi_dir,
                            notes=tuple(notes), removed=tuple(removed))
