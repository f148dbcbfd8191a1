"""Time budgets for the symbolic stages.

Exact symbolic work can explode (expression swell, nested algebraic numbers), and a user
should get an error that names the stage rather than a program that hangs for an hour.
Every stage of :mod:`designer.symbolic` runs inside :func:`time_budget` (the stage
functions are decorated with :func:`symbolic_stage`), and the long loops call
:func:`check_budget`.  Past the deadline, :class:`~designer.errors.BudgetExceeded` is
raised, naming the stage, the budget and how to raise it.  The certificate of (4)
(:mod:`designer.certificate`) runs under the same budget as the stage ``"certificate"``; it is
not symbolic, and its message says "the certificate stage" and how to leave it out.

The budget is ``DESIGNER_BUDGET`` seconds (environment variable, read when a stage starts),
or :data:`DEFAULT_BUDGET`.  Each stage called on its own gets the whole budget; a stage
called inside another (``privileged_coordinates(model)`` computes the Lie brackets first)
shares the outer deadline.  A caller may set one deadline for several stages::

    with time_budget("analysis", 600):
        analyze(model)

A single SymPy call (one ``simplify``) never reaches a :func:`check_budget`; in the main
thread an interval timer (``SIGALRM``) therefore interrupts the stage at its deadline as
well, unless another part of the program already uses that signal.

Examples
--------
>>> with time_budget("demo", 10):
...     check_budget()  # well within the budget: nothing happens
>>> remaining() is None  # no stage running
True
"""

from __future__ import annotations

import contextlib
import functools
import math
import os
import signal
import threading
import time
from contextvars import ContextVar
from dataclasses import dataclass, replace
from typing import Callable, Iterator, TypeVar

from ..errors import BudgetExceeded, DesignerError, DomainError, SettingsError

__all__ = ["BUDGET_VARIABLE", "DEFAULT_BUDGET", "check_budget", "default_budget", "remaining", "symbolic_stage",
           "time_budget"]

#: The environment variable that sets the budget of each symbolic stage, in seconds.
BUDGET_VARIABLE = "DESIGNER_BUDGET"

#: The budget of a symbolic stage when ``DESIGNER_BUDGET`` is not set, in seconds: every library
#: model analyses in a few seconds, so five minutes means something is out of proportion.
DEFAULT_BUDGET = 300.0

F = TypeVar("F", bound=Callable)


@dataclass(frozen=True)
class _Deadline:
    stage: str  # the outermost stage: the one the user sees in the progress bar
    budget: float
    end: float  # time.monotonic() at the deadline
    step: str | None = None  # the innermost stage running inside it

    def exceeded(self) -> BudgetExceeded:
        return BudgetExceeded(self.stage, self.budget, self.step)


_current: ContextVar[_Deadline | None] = ContextVar("designer_symbolic_deadline", default=None)


def default_budget() -> float:
    """The budget of one stage: ``DESIGNER_BUDGET`` seconds, else :data:`DEFAULT_BUDGET`.

    Raises
    ------
    SettingsError
        If ``DESIGNER_BUDGET`` is set to something other than a positive number.
    """
    text = os.environ.get(BUDGET_VARIABLE, "").strip()
    if not text:
        return DEFAULT_BUDGET
    return _checked_seconds(text, f"the environment variable {BUDGET_VARIABLE}")


def _checked_seconds(value: object, what: str) -> float:
    try:
        seconds = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        seconds = math.nan
    if not (seconds > 0 and math.isfinite(seconds)):
        raise SettingsError(
            f"{what} must be a positive number of seconds, got {value!r}; e.g. {BUDGET_VARIABLE}=600, "
            f"or leave it unset for the default of {DEFAULT_BUDGET:g} s.",
            field=BUDGET_VARIABLE,
        )
    return seconds


def remaining() -> float | None:
    """Seconds left before the running stage's deadline (``None`` outside any stage)."""
    deadline = _current.get()
    return None if deadline is None else deadline.end - time.monotonic()


def check_budget() -> None:
    """Raise :class:`~designer.errors.BudgetExceeded` if the running stage is past its deadline.

    Cheap (a clock read): called inside the loops of the stages.
    """
    deadline = _current.get()
    if deadline is not None and time.monotonic() > deadline.end:
        raise deadline.exceeded()


@contextlib.contextmanager
def time_budget(stage: str, seconds: float | None = None) -> Iterator[None]:
    """Run the body as the symbolic stage ``stage`` with a deadline.

    Parameters
    ----------
    stage:
        The stage's name, as error messages show it (``"Lie brackets"``, ...).
    seconds:
        The budget; default :func:`default_budget`.  Ignored inside another stage, whose
        deadline holds (the error names the outer stage and this one as its step).

    Raises
    ------
    BudgetExceeded
        When the deadline passes (at a :func:`check_budget`, or by the timer in the main thread).
    SettingsError
        For a budget that is not a positive number of seconds.
    """
    outer = _current.get()
    if outer is not None:
        token = _current.set(replace(outer, step=stage))
        try:
            yield
        finally:
            _current.reset(token)
        return
    budget = default_budget() if seconds is None else _checked_seconds(seconds, "the time budget")
    token = _current.set(_Deadline(stage, budget, time.monotonic() + budget))
    alarm = _Alarm(budget)
    try:
        yield
    finally:
        alarm.stop()
        _current.reset(token)


def symbolic_stage(stage: str, *, translate: bool = True) -> Callable[[F], F]:
    """Decorate a stage function: it runs within :func:`time_budget` (``stage``), and SymPy's
    failures to represent a number exactly become a :class:`~designer.errors.DomainError`.

    ``CoercionFailed`` (a value at the setpoint outside every coefficient domain SymPy can
    build, e.g. deeply nested transcendental numbers) and ``OverflowError`` (a number beyond
    what can be evaluated) come from the model's values, not from a bug the user could report
    usefully: one line naming the stage tells them what to change.  ``translate=False`` keeps
    them (for helpers whose callers handle them).
    """
    from sympy.polys.polyerrors import CoercionFailed

    caught = (CoercionFailed, OverflowError) if translate else ()

    def decorate(function: F) -> F:
        @functools.wraps(function)
        def run(*args, **kwargs):
            try:
                with time_budget(stage):
                    try:
                        return function(*args, **kwargs)
                    except caught as exc:
                        detail = str(exc) or type(exc).__name__
                        raise DomainError(
                            f"the symbolic stage {stage!r} cannot work exactly with the model's values at the "
                            f"setpoint ({_short(detail)}); simplify the model's expressions (fewer nested functions, "
                            "smaller numbers) or choose a setpoint with simpler values (e.g. 0 or rational multiples of pi).",
                            field="setpoint",
                        ) from None
            except BudgetExceeded as exc:
                # the repeating timer fired again while the stage was already raising its own account
                # of how far it got (e.g. "not bracket generating up to length k"): that one is kept
                context = exc.__context__
                if isinstance(context, DesignerError) and not isinstance(context, BudgetExceeded):
                    raise context from None
                raise

        return run  # type: ignore[return-value]

    return decorate


def _short(text: str, limit: int = 120) -> str:
    return text if len(text) <= limit else text[: limit - 3] + "..."


class _Alarm:
    """An interval timer that interrupts the main thread at the deadline (``SIGALRM``).

    Armed only in the main thread, where signals are delivered, and only when nobody else
    handles ``SIGALRM`` or runs the timer: it never takes the signal from another user.
    """

    def __init__(self, seconds: float) -> None:
        self.armed = False
        if not hasattr(signal, "setitimer") or threading.current_thread() is not threading.main_thread():
            return
        try:
            if signal.getsignal(signal.SIGALRM) not in (signal.SIG_DFL, signal.SIG_IGN, None):
                return
            if signal.getitimer(signal.ITIMER_REAL)[0] > 0:
                return
            self.previous = signal.signal(signal.SIGALRM, _on_alarm)
            # and again every half second: code that swallows the first exception (a broad
            # ``except Exception`` inside SymPy) gets the next one
            signal.setitimer(signal.ITIMER_REAL, seconds, _REPEAT)
        except (ValueError, OSError):  # not the main interpreter, or no timer here
            return
        self.armed = True

    def stop(self) -> None:
        if self.armed:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, self.previous)
            self.armed = False


_REPEAT = 0.5  # seconds between the timer's signals after the deadline

# The timer raises only where the symbolic work runs.  A signal handler runs wherever the main
# thread happens to be: inside a garbage-collector callback or a finalizer an exception is only
# printed ("Exception ignored in ..."), and inside this module it could skip the disarming of
# the timer.  There it waits for the next signal, half a second later.
_INTERRUPTIBLE = ("sympy", "mpmath", "designer")


def _on_alarm(signum, frame) -> None:
    deadline = _current.get()
    if deadline is None:
        return
    left = deadline.end - time.monotonic()
    if left > 0:  # woken early (a clock adjustment): sleep again
        signal.setitimer(signal.ITIMER_REAL, left, _REPEAT)
        return
    module = frame.f_globals.get("__name__", "") if frame is not None else ""
    if module == __name__ or not module.startswith(_INTERRUPTIBLE) or frame.f_code.co_name == "__del__":
        return
    raise deadline.exceeded()
