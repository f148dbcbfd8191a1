"""``--solver-option KEY=VALUE``: options of the NLP solver from the command line.

A value is read without ``eval``: ``true``/``false`` are booleans, an integer literal an
``int``, a decimal or exponent literal a ``float``, a value in quotes the text inside them,
anything else the text as it is (Ipopt's ``yes``, ``adaptive``).  ``KEY=`` removes the
option ``KEY``.

Each option given is tried on a one-variable problem of the chosen solver before any work,
so that a value of the wrong kind (text for Ipopt's ``tol``) is one line naming the option
and the kind it takes, instead of CasADi's assertion from deep inside the first solve.
"""

from __future__ import annotations

import contextlib
import math
import os
import re
import sys
from typing import Iterable, Mapping

from ..errors import SettingsError

__all__ = ["REMOVE", "apply_solver_options", "check_solver_options", "parse_solver_options"]

#: The value of an option that ``KEY=`` removes.
REMOVE = None

_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_.]*")
_INT = re.compile(r"[+-]?[0-9]+")
_FLOAT = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
#: CasADi's words for the kinds an option takes, in its type-mismatch messages.
_KINDS = {
    "is_double": "a number",
    "OT_DOUBLE": "a number",
    "is_int": "an integer",
    "OT_INT": "an integer",
    "is_string": "text",
    "OT_STRING": "text",
    "is_bool": "true or false",
    "OT_BOOL": "true or false",
}


def parse_value(text: str, where: str) -> object:
    """One option's value: ``bool``, ``int``, ``float`` or ``str`` (never evaluated).

    >>> [parse_value(t, "x") for t in ("5", "1e-6", "true", "yes", "'5'", "-3", ".5")]
    [5, 1e-06, True, 'yes', '5', -3, 0.5]
    """
    value = text.strip()
    if len(value) >= 2 and value[0] == value[-1] and value[0] in "'\"":
        return value[1:-1]
    if value.lower() in ("true", "false"):
        return value.lower() == "true"
    if _INT.fullmatch(value):
        return int(value)
    if _FLOAT.fullmatch(value):
        number = float(value)
        if not math.isfinite(number):
            raise SettingsError(f"{where}: {value} is too large for a floating-point number; give a finite value.",
                                field="solver_options")
        return number
    return value


def parse_solver_options(items: Iterable[str] | None) -> dict[str, object]:
    """``["print_level=5", "acceptable_tol="]`` -> ``{"print_level": 5, "acceptable_tol": REMOVE}``.

    Raises
    ------
    SettingsError
        An item without ``=``, a key that is not an option name, or a key given twice.
    """
    out: dict[str, object] = {}
    for item in items or ():
        where = f"--solver-option {item}"
        if "=" not in item:
            raise SettingsError(f"{where}: expected KEY=VALUE (e.g. print_level=5), or KEY= to remove the option KEY.",
                                field="solver_options")
        key, text = (part.strip() for part in item.split("=", 1))
        if not _KEY.fullmatch(key):
            raise SettingsError(f"{where}: {key!r} is not an option name; write KEY=VALUE, e.g. print_level=5.",
                                field="solver_options")
        if key in out:
            raise SettingsError(f"--solver-option: {key!r} is given twice; give each option once.", field="solver_options")
        out[key] = REMOVE if text == "" else parse_value(text, where)
    return out


def apply_solver_options(options: Mapping[str, object], edits: Mapping[str, object]) -> dict[str, object]:
    """``options`` with ``edits`` added or replacing theirs, and the keys of ``REMOVE`` taken out.

    Raises
    ------
    SettingsError
        A key to remove is not among ``options`` (it would do nothing: most likely a typo).
    """
    out = dict(options)
    for key, value in edits.items():
        if value is REMOVE:
            if key not in out:
                given = f"they are: {', '.join(sorted(out))}" if out else "the settings state none"
                raise SettingsError(f"--solver-option {key}=: {key!r} is not among the solver options to remove "
                                    f"({given}).", field="solver_options")
            del out[key]
        else:
            out[key] = value
    return out


def check_solver_options(solver: str, edits: Mapping[str, object], settings, where: str = "--solver-option") -> None:
    """Try each option of ``edits`` (not the removed ones) on a tiny problem of ``solver``.

    ``where`` names the options in the messages (the command line's ``--solver-option``, or a
    model file's ``solver_options``).

    A value of the wrong kind is a :class:`SettingsError` naming the option and the kind it
    takes; an option the solver does not have is the controller's own error for it
    (:func:`designer.control.controller._raise_for_solver_option`), the one the first solve
    would raise.
    """
    import casadi as ca

    from ..control._solver_status import _raise_for_solver_option

    x = ca.SX.sym("x", 2)
    nlp = {"x": x, "f": ca.sumsqr(x), "g": x[1] - x[0]}
    for key, value in edits.items():
        if value is REMOVE:
            continue
        if solver == "ipopt":
            opts = {"ipopt": {"print_level": 0, "sb": "yes", key: value}, "print_time": False}
        elif solver == "fatrop":
            opts = {"fatrop": {"print_level": 0, key: value}, "structure_detection": "none", "print_time": False}
        else:
            opts = {"print_header": False, "print_iteration": False, "print_status": False, "print_time": False,
                    "qpsol": "qrqp", "qpsol_options": {"print_iter": False, "print_header": False},
                    "error_on_fail": False, key: value}
        try:
            # options are read when the solver is made (Ipopt, sqpmethod) or first called (fatrop);
            # Ipopt prints its list of valid values for a refused one: not on this command's output
            with _quiet_stdout():
                ca.nlpsol("check", solver, nlp, opts)(x0=[1, 1], lbg=0, ubg=0)
        except RuntimeError as exc:
            _raise_for_solver_option(exc, settings.replace(solver_options={**dict(settings.solver_options), **{key: value}}))
            text = str(exc)
            if "type mismatch" not in text and "Illegal type" not in text:
                # the problem solves without the option: whatever else the solver says is about it
                lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
                detail = re.sub(r"^\.\.\./\S+:\d+:\s*", "", lines[-1]) if lines else "refused"
                raise SettingsError(f"{where} {key}={value!r}: {solver} refuses it ({detail}); see the "
                                    f"solver's documentation of {key!r} for the values it takes.",
                                    field="solver_options") from None
            kind = next((k for word, k in _KINDS.items() if f'{word}()' in text or f"to {word}" in text), "another kind")
            raise SettingsError(
                f"{where} {key}={value!r}: {solver}'s option {key!r} takes {kind}, not "
                f"{_kind_of(value)}; write e.g. {key}={_example(kind)}.",
                field="solver_options",
            ) from None


@contextlib.contextmanager
def _quiet_stdout():
    """Nothing on standard output: neither what CasADi prints through ``sys.stdout`` nor what
    a solver's C code prints to file descriptor 1."""
    import io

    sys.stdout.flush()
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        with contextlib.redirect_stdout(io.StringIO()):
            yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


def _kind_of(value: object) -> str:
    if isinstance(value, bool):
        return "true/false"
    if isinstance(value, int):
        return "an integer"
    if isinstance(value, float):
        return "a number"
    return "text"


def _example(kind: str) -> str:
    return {"a number": "1e-6", "an integer": "5", "text": "yes", "true or false": "true"}.get(kind, "VALUE")
