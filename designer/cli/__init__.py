"""Command-line entry point ``designer``.

Each sub-command lives in ``designer/cli/<name>.py`` with two functions,
``add_parser(subparsers)`` and ``run(args) -> int``.  A :class:`DesignerError`
raised anywhere becomes one clear line on stderr and exit code 2: a user mistake
never produces a traceback.

Ctrl-C stops a command with one line and exit code 130 (the closed loops save what ran
first); a second Ctrl-C exits at once, also while the first one's results are saved.
"""

from __future__ import annotations

import argparse
import importlib
import os
import re
import signal
import sys
import threading

from ..errors import DesignerError

COMMANDS = ("models", "analyze", "design", "simulate", "horizon", "controller", "paper", "proof")


class _Parser(argparse.ArgumentParser):
    """argparse, its mistakes said in one line like every other input error (its usage of 20
    lines hid the message at the bottom); ``--help`` still prints the usage."""

    def error(self, message: str):  # noqa: D102 - argparse's hook
        self.exit(2, f"designer: error: {self.prog}: {message} (`{self.prog} --help` lists the options)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="designer",
        description="From a kinematic model to a provably stabilizing MPC (Ebel, Rosenfelder, Eberhard 2023).",
    )
    from .. import __version__

    parser.add_argument("--version", action="version", version=f"designer {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"designer.cli.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"designer.cli.{name}":
                continue  # command not built yet
            raise
        module.add_parser(sub)
    parser.set_defaults(_commands=sub.choices)
    return parser


def _refuse_unknown(args: argparse.Namespace, extra: list[str]) -> None:
    """Unrecognised arguments, said by the command's own parser (its usage, exit 2), with the
    closest of its options for each unknown one."""
    import difflib

    command = args._commands[args.command]
    # compared without their dashes, which every long option shares: with them, --frobnicate was "close" to --force
    known = [o[2:] for action in command._actions for o in action.option_strings if o.startswith("--")]
    hints = []
    for word in extra:
        name = word.split("=", 1)[0]
        if name.startswith("--"):
            close = difflib.get_close_matches(name[2:], known, n=1)
            if close:
                hints.append(f"{name}: did you mean --{close[0]}?")
    command.error(f"unrecognized arguments: {' '.join(extra)}" + (f" ({'; '.join(hints)})" if hints else ""))


INTERRUPTED = 130


class _Interrupts:
    """Ctrl-C while a command runs: the first raises ``KeyboardInterrupt`` (as Python does),
    the second ends the process at once with exit code 130, without a traceback and without
    waiting for what the first one is still saving (files are renamed into place whole, so
    none is left half-written)."""

    def __init__(self, *, keep: bool = False) -> None:
        self.count = 0
        self._previous = None
        self._keep = keep

    def __enter__(self) -> "_Interrupts":
        # Python runs signal handlers in the main thread only; elsewhere (a test runner's
        # thread) and where SIGINT is ignored, leave it alone
        if threading.current_thread() is threading.main_thread() and callable(signal.getsignal(signal.SIGINT)):
            self._previous = signal.signal(signal.SIGINT, self._handle)
        return self

    def _handle(self, signum, frame) -> None:
        self.count += 1
        if self.count == 1:
            raise KeyboardInterrupt
        os.write(2, b"designer: interrupted again; stopped at once\n")  # no Python I/O: it may be mid-write
        os._exit(INTERRUPTED)

    def __exit__(self, *exc) -> bool:
        if self._previous is None:
            return False
        if not (self.count and self._keep):
            signal.signal(signal.SIGINT, self._previous)
        else:
            # the command line after a Ctrl-C: the handler stays, so that a second one while the
            # process winds down still exits at once; Python's finalization resets a Python handler
            # to the system's default (killed by SIGINT, not 130), so from the exit on it is ignored
            import atexit

            atexit.register(signal.signal, signal.SIGINT, signal.SIG_IGN)
        return False


def _interrupt_message(exc: BaseException, interrupts: _Interrupts) -> str | None:
    """The line for a ``RuntimeError`` or ``SystemError`` that a Ctrl-C caused, else ``None``.

    CasADi turns a ``KeyboardInterrupt`` inside its C++ code into a ``RuntimeError``, and one
    raised inside a Python callback of a C function surfaces as a ``SystemError``.  During a
    ``--jit`` compile the C compiler runs under ``system()``, which ignores SIGINT in this
    process: a Ctrl-C at a terminal stops only the compiler, and CasADi reports a failed
    compilation.  Any other error is a bug and keeps its traceback.
    """
    seen, e = set(), exc
    while e is not None and id(e) not in seen:
        if isinstance(e, KeyboardInterrupt):
            return "designer: interrupted"
        seen.add(id(e))
        e = e.__cause__ or e.__context__
    text = str(exc)
    if interrupts.count or "KeyboardInterrupt" in text:
        return "designer: interrupted"
    if isinstance(exc, RuntimeError) and "Compilation failed" in text:
        return ("designer: interrupted during the C compile of --jit (if you did not press Ctrl-C, the compiler "
                "failed: run again with --no-jit)")
    return None


#: A negative number that argparse takes for an option (it knows only ``-5`` and ``-.5``).
_NEGATIVE_EXPONENT = re.compile(r"^-\d*\.?\d+[eE][-+]?\d+$")


def _joined_negatives(argv: list[str]) -> list[str]:
    """``--opt -1e-9`` as ``--opt=-1e-9``: argparse would refuse the value with its whole usage,
    where the setting's own check says in one line what is wrong with it."""
    out: list[str] = []
    for arg in argv:
        if out and _NEGATIVE_EXPONENT.match(arg) and out[-1].startswith("--") and "=" not in out[-1]:
            out[-1] = f"{out[-1]}={arg}"
        else:
            out.append(arg)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args, extra = parser.parse_known_args(_joined_negatives(sys.argv[1:] if argv is None else list(argv)))
    if extra:
        _refuse_unknown(args, extra)
    # `designer ...` passes no argv; a caller in Python gets its own SIGINT handler back
    with _Interrupts(keep=argv is None) as interrupts:
        try:
            return int(args.func(args) or 0)
        except DesignerError as exc:
            print(f"designer: error: {exc}", file=sys.stderr)
            return 2
        except KeyboardInterrupt:
            print("designer: interrupted", file=sys.stderr)
            return INTERRUPTED
        except (RuntimeError, SystemError) as exc:
            message = _interrupt_message(exc, interrupts)
            if message is None:
                raise
            print(message, file=sys.stderr)
            return INTERRUPTED
        except BrokenPipeError:  # e.g. `designer models | head`
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
            return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
