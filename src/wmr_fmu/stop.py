"""Stop requests: ending a run or a sweep early and cleanly (Ctrl-C, SIGTERM, or the caller).

A :class:`StopRequest` is a flag. The master polls it after every communication point and the
sweep driver between its waits; whoever set it (a signal handler, another thread, an observer)
never interrupts anything itself. A run that sees the request stops there: the rows up to that
point are written, every instance is terminated and freed, ``meta.json`` says ``interrupted``,
and :class:`Interrupted` is raised. A request with a ``reason`` (an observer of the run: the
sweep's divergence bound or wall-clock timeout, see :mod:`wmr_fmu.master.observers`) ends the run
the same way with status ``stopped`` and ``stop = {"by": …, "reason": …}`` in ``meta.json``, and
:class:`RunStoppedError` is raised instead.

Why not just ``KeyboardInterrupt``: Python raises it in the main thread at the next bytecode, and
during a co-simulation that is almost always inside a Python FMU (pythonfmu slaves run in the
master's interpreter). The exception then escapes the slave, pythonfmu reports ``fmi2Fatal``, and
the run ends ``failed``, blaming whichever instance happened to be executing (measured: 8 of 9
Ctrl-C ended so).

:func:`handle_signals` installs handlers for SIGINT and SIGTERM (``wmr-fmu run`` and
``wmr-fmu sweep`` do) whose behaviour depends on what the program is doing — the *mode*, a stack
that the master and the sweep driver push onto:

* ``raise`` (nothing pushed: loading, building, plotting): no FMU code runs, so the handler raises
  :class:`Interrupted` at once;
* ``poll`` (:meth:`StopRequest.polling`: FMU instances exist): the first signal only sets the
  flag; a second one while it has not been seen (an FMU call that hangs never returns to the loop)
  raises :class:`Interrupted` where the main thread is — inside a hung Python FMU, which then
  returns ``fmi2Fatal``; the run still ends ``interrupted``, with ``forced: true``. With
  ``polling(force=False)`` (the sweep client, which runs no FMU code) no signal ever raises;
* ``shield`` (:meth:`StopRequest.shielded`: terminating and freeing instances, writing results,
  shutting a cluster down): signals are only counted, nothing interrupts the clean-up.

The exit status of a process ended by a signal is ``128 + signal number``: 130 for SIGINT, 143 for
SIGTERM (:attr:`Interrupted.exit_code`).
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType
from typing import Any

from .errors import WmrFmuError

#: The signals :func:`handle_signals` handles.
STOP_SIGNALS: tuple[signal.Signals, ...] = (signal.SIGINT, signal.SIGTERM)


def signal_name(signum: int | None) -> str:
    if signum is None:
        return "a stop request"
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


class Interrupted(KeyboardInterrupt):
    """A run or a sweep ended by a stop request; ``meta`` is the run's ``meta.json`` if written."""

    def __init__(self, signum: int | None, detail: str = "",
                 meta: dict[str, Any] | None = None) -> None:
        super().__init__(detail or signal_name(signum))
        self.signum = signum
        self.detail = detail
        self.meta = meta

    @property
    def exit_code(self) -> int:
        """``128 + signal number`` (130 when the request came from no signal)."""
        return 128 + (self.signum if self.signum is not None else signal.SIGINT)

    def line(self) -> str:
        """``interrupted by SIGINT: DETAIL`` (one line)."""
        text = f"interrupted by {signal_name(self.signum)}"
        return f"{text}: {self.detail}" if self.detail else text


class RunStoppedError(WmrFmuError):
    """A run ended early because an observer asked it to, for ``reason``; partial results and
    ``meta`` (its ``meta.json``) were written as for any stop."""

    def __init__(self, message: str, reason: str, by: str, meta: dict[str, Any]) -> None:
        super().__init__(message)
        self.reason = reason
        self.by = by
        self.meta = meta


class StopRequest:
    """A request to stop early; see the module for the modes."""

    def __init__(self) -> None:
        #: set once a stop was requested (read on the master's hot path: a plain attribute)
        self.requested = False
        #: the first signal that requested it (``None``: :meth:`request` without one)
        self.signum: int | None = None
        #: signals received
        self.signals = 0
        #: a signal was raised as :class:`Interrupted` inside whatever was running
        self.forced = False
        #: why, when an observer asked (``None``: a signal or a plain :meth:`request`)
        self.reason: str | None = None
        #: who asked with that reason
        self.by: str | None = None
        self._modes: list[list[str]] = []  # ([mode]: one per entered context)
        self._lock = threading.Lock()

    @property
    def mode(self) -> str:
        return self._modes[-1][0] if self._modes else "raise"

    def request(self, signum: int | None = None, *, reason: str | None = None,
                by: str | None = None) -> None:
        """Ask whatever polls this to stop at its next check (any thread). The first request
        decides how the run ends: with a ``reason`` (``by`` whom) as ``stopped``, otherwise as
        ``interrupted``."""
        with self._lock:
            if not self.requested:
                self.signum = signum
                self.reason = reason
                self.by = by if reason is not None else None
            self.requested = True

    @property
    def with_reason(self) -> bool:
        """Requested with a reason (an observer), not by a signal or a plain request."""
        return self.requested and self.reason is not None

    def describe(self) -> dict[str, Any]:
        """The ``interrupt`` entry of ``meta.json``."""
        return {"signal": signal_name(self.signum) if self.signum is not None else None,
                "signals": self.signals, "forced": self.forced}

    @contextmanager
    def _pushed(self, mode: str) -> Iterator[StopRequest]:
        entry = [mode]  # (its own object: left as itself, whatever was entered since)
        self._modes.append(entry)
        try:
            yield self
        finally:
            # not pop(): the master leaves polling() inside the clean-up's shielded(), and
            # popping there would end the shield instead (a second Ctrl-C raised in the clean-up)
            for k in range(len(self._modes) - 1, -1, -1):
                if self._modes[k] is entry:
                    del self._modes[k]
                    break

    def polling(self, force: bool = True) -> Any:
        """While FMU code may run: signals request a stop (a second one forces, if ``force``)."""
        return self._pushed("poll" if force else "poll-only")

    def shielded(self) -> Any:
        """While cleaning up: signals are counted, nothing is interrupted."""
        return self._pushed("shield")

    def on_signal(self, signum: int, frame: FrameType | None = None) -> None:
        """The signal handler (main thread)."""
        self.signals += 1
        self.request(signum)
        mode = self.mode
        if mode == "raise" or (mode == "poll" and self.signals > 1):
            self.forced = mode == "poll"
            raise Interrupted(self.signum)


@contextmanager
def handle_signals(stop: StopRequest,
                   signals: tuple[signal.Signals, ...] = STOP_SIGNALS) -> Iterator[StopRequest]:
    """Route ``signals`` to ``stop`` (main thread only; elsewhere nothing is installed).

    On the way out the previous handlers come back — unless a stop was requested: then the
    process is ending, and the signals stay ignored, so that pressing Ctrl-C again while it
    exits cannot turn the clean end into a KeyboardInterrupt traceback or a death by signal.
    """
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return
    previous = {s: signal.signal(s, stop.on_signal) for s in signals}
    try:
        yield stop
    finally:
        for s, handler in previous.items():
            signal.signal(s, signal.SIG_IGN if stop.requested else handler)
