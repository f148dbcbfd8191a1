"""A Ctrl-C during a solve: CasADi catches it, so the controller has to notice it itself."""

from __future__ import annotations

import signal
import sys
import threading

__all__ = ["_SigintWatch"]


class _SigintWatch:
    """Notices a Ctrl-C (SIGINT) that turned into ``KeyboardInterrupt`` while it is active.

    CasADi's Ipopt interface catches the ``KeyboardInterrupt`` raised inside a solve, stops
    the solve ("NonIpopt_Exception_Thrown") and returns as from a failed one, so a closed
    loop would count a failed step and go on.  Inside the watch the handler it replaced still
    runs (and still raises, which is what stops Ipopt early); :attr:`caught` tells the caller
    to raise ``KeyboardInterrupt`` itself once the call has returned.  Python runs signal
    handlers in the main thread only; elsewhere (a Dask worker's thread), or where SIGINT is
    ignored or left to the system, the watch does nothing.

    With ``quiet``, CasADi's warning that it caught the ``KeyboardInterrupt`` is kept off
    ``sys.stderr`` (the interrupt is reported once, by whoever handles it); every other line
    passes.
    """

    def __init__(self, *, quiet: bool = False) -> None:
        self.caught = False
        self._previous = None
        self._quiet = quiet
        self._stderr = None

    def __enter__(self) -> "_SigintWatch":
        if threading.current_thread() is threading.main_thread():
            previous = signal.getsignal(signal.SIGINT)
            if callable(previous):
                self._previous = previous
                signal.signal(signal.SIGINT, self._handle)
                if self._quiet:
                    self._stderr = sys.stderr = _WithoutInterruptNote(sys.stderr)
        return self

    def _handle(self, signum, frame) -> None:
        try:
            self._previous(signum, frame)
        except KeyboardInterrupt:
            self.caught = True
            raise

    def __exit__(self, *exc) -> bool:
        if self._stderr is not None:
            self._stderr.finish()
            if sys.stderr is self._stderr:  # unless someone replaced it meanwhile
                sys.stderr = self._stderr.stream
            self._stderr = None
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)
            self._previous = None
        return False


class _WithoutInterruptNote:
    """``sys.stderr`` inside a quiet :class:`_SigintWatch`: line by line (CasADi writes its
    warnings in pieces), dropping only CasADi's notes about an interrupt: the caught
    ``KeyboardInterruptException``, and the library it could not remove after a C compile that
    Ctrl-C stopped (the compiler never wrote it)."""

    NOTES = ("KeyboardInterruptException", "Failed to remove /tmp/tmp_casadi_compiler_shell")

    def __init__(self, stream) -> None:
        self.stream = stream
        self._line = ""

    def write(self, text: str) -> int:
        *lines, self._line = (self._line + text).split("\n")
        for line in lines:
            if not any(note in line for note in self.NOTES):
                self.stream.write(line + "\n")
        return len(text)

    def finish(self) -> None:
        if self._line and not any(note in self._line for note in self.NOTES):
            self.stream.write(self._line)
        self._line = ""

    def flush(self) -> None:
        self.stream.flush()

    def __getattr__(self, name: str):  # fileno, encoding, isatty, ...
        return getattr(self.stream, name)
