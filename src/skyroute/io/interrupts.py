"""SIGTERM and Ctrl-C during a command: one clean exit (143, 130), whatever was running.

A Python signal handler runs between two bytecodes of the main thread, which may be inside
a compiled (numba) call's dispatcher: an exception raised there comes back as a
`SystemError` ("returned a result with an exception set") whose cause is the handler's
exception, or as any other error of the code it cut short. So the handler records which
signal came before it raises, and the command's caller asks `Interrupts.exit_code` of
whatever exception then reached it: once a signal has come, every failure is that signal's.

Critical sections (moving finished files into place, creating and removing the staging
folder) run under `deferred()`: a signal that comes during one is raised when it ends, so
that nothing is left half-done. A second signal while the first unwinds is ignored: the
cleanup runs to its end.

The one piece of process state: the handler that is installed (signals belong to the
process, and `deferred` must find it from inside `skyroute.io.outdir`).
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator


class Terminated(BaseException):
    """SIGTERM arrived: unwinds like Ctrl-C, so that every `finally` and abort runs."""


#: exit status and one-line message of each signal handled
EXITS = {signal.SIGTERM: (143, "terminated"), signal.SIGINT: (130, "interrupted")}

_active: list[Interrupts] = []  # the installed handler (at most one: the main thread's)


class Interrupts:
    """SIGTERM → `Terminated`, SIGINT → `KeyboardInterrupt`, raised at once or, inside
    `deferred()`, when the critical section ends; `received` remembers the signal."""

    def __init__(self) -> None:
        self.received: int | None = None
        self._depth = 0
        self._pending = False

    @contextlib.contextmanager
    def installed(self) -> Iterator[Interrupts]:
        """Handle SIGTERM and SIGINT while the block runs (main thread only: elsewhere
        signals cannot be handled, and nothing is installed)."""
        if threading.current_thread() is not threading.main_thread():
            yield self
            return
        before = {s: signal.signal(s, self._handle) for s in EXITS}
        _active.append(self)
        try:
            yield self
        finally:
            _active.remove(self)
            for s, h in before.items():
                signal.signal(s, h)

    def _handle(self, signum, frame) -> None:
        if self.received is not None:
            return  # a second signal must not cut the first one's cleanup
        self.received = signum
        if self._depth > 0:
            self._pending = True
            return
        raise _exception(signum)

    def exit_code(self, error: BaseException | None) -> int | None:
        """The exit status when a signal ended the run (`error` reached the caller), else
        None: the signal recorded by the handler, or one found in `error`'s chain."""
        if self.received is not None:
            return EXITS[self.received][0]
        seen = set()
        while error is not None and id(error) not in seen:
            seen.add(id(error))
            if isinstance(error, Terminated):
                return 143
            if isinstance(error, KeyboardInterrupt):
                return 130
            error = error.__cause__ or error.__context__
        return None

    def message(self, code: int) -> str:
        """The one line printed for exit status `code`."""
        return next(m for c, m in EXITS.values() if c == code)


def _exception(signum: int) -> BaseException:
    return Terminated() if signum == signal.SIGTERM else KeyboardInterrupt()


@contextlib.contextmanager
def deferred() -> Iterator[None]:
    """A critical section: a signal that comes during it is raised when it ends (or at
    once before it, if it came already). Without an installed handler, a plain block."""
    if not _active or threading.current_thread() is not threading.main_thread():
        yield
        return
    h = _active[-1]
    h._depth += 1
    try:
        yield
    finally:
        h._depth -= 1
        if h._depth == 0 and h._pending:
            h._pending = False
            raise _exception(h.received)
