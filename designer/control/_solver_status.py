"""A solver's return: whether it converged (:func:`converged`, Ipopt's tiny-step stops at the
tolerance included) and a refused solver option as a :class:`~designer.errors.SettingsError`."""

from __future__ import annotations

from ..errors import SettingsError
from .settings import ControllerSettings

__all__ = ["AT_TOLERANCE", "TINY_STEP", "TINY_STEP_ACCURACY", "converged"]

_IPOPT_SUCCESS = {"Solve_Succeeded", "Solved_To_Acceptable_Level"}
#: Ipopt stops with ``Search_Direction_Becomes_Too_Small`` when its step no longer changes the
#: iterate in double precision.  Where that iterate is feasible and stationary to this many times
#: the tolerance (its last primal and dual infeasibility and barrier parameter), the solve has
#: converged as far as doubles allow: a kinematic AUV's 111 such stops of 200 solves ended at
#: ``inf_pr ~ 1e-17``, ``inf_du = 1.1e-13 to 1.7e-13`` and ``mu ~ 2e-14`` against ``tol = 1e-13``,
#: and counted as failed solves (each one followed by the restarts' cold solves).
TINY_STEP_ACCURACY = 10.0
TINY_STEP = "Search_Direction_Becomes_Too_Small"
#: Appended to a tiny-step stop's status when it counts as converged.
AT_TOLERANCE = f" (converged: feasible and stationary to {TINY_STEP_ACCURACY:g} times the tolerance)"


def converged(stats: dict, tolerance: float) -> tuple[bool, str]:
    """Whether a solve converged, and its status: Ipopt's success, or a tiny-step stop
    (:data:`TINY_STEP`) whose last iterate meets :data:`TINY_STEP_ACCURACY` times ``tolerance``
    in primal and dual infeasibility and complementarity (the barrier parameter ``mu``)."""
    status = str(stats.get("return_status", "unknown"))
    if bool(stats.get("success", False)) or status in _IPOPT_SUCCESS:
        return True, status
    if status != TINY_STEP:
        return False, status
    last = [(stats.get("iterations") or {}).get(key) for key in ("inf_pr", "inf_du", "mu")]
    if all(seq and abs(float(seq[-1])) <= TINY_STEP_ACCURACY * tolerance for seq in last):
        return True, status + AT_TOLERANCE
    return False, status


def _raise_for_solver_option(exc: BaseException, settings: ControllerSettings) -> None:
    """A solver's refusal of an option (``solver_options``) as a :class:`SettingsError`.

    The solvers refuse an unknown option when they are first called, each in its own words
    (Ipopt and fatrop: "option not supported" / "No such ... option", sqpmethod: "Unknown
    option").
    """
    import re

    found = re.search(r"(?:option not supported|No such \w+ option|Unknown option):\s*'?([^\s']+)", str(exc))
    if found:
        raise SettingsError(
            f"the solver option {found.group(1)!r} is not an option of {settings.solver}; the solver options "
            f"given are {sorted(dict(settings.solver_options))}. Remove it (on the command line "
            f"--solver-option {found.group(1)}=) or give {settings.solver}'s own options; a change of solver "
            "drops the options the model file states for its own.",
            field="solver_options",
        ) from None
