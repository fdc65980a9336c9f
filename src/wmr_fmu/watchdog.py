"""Per-call timeout for a co-simulation run: a watchdog thread that reports a hung FMU and ends the
process (``wmr-fmu run --step-timeout SECONDS``).

A call into an FMU that never returns cannot be interrupted from the thread that made it: the
FMUs run in the master's thread (pythonfmu FMUs share one interpreter, calls are never made in
parallel), and an FMU may be stuck in C or in a Python loop. So a watchdog *thread* watches the
calls the master makes on the hot path (``fmi2DoStep``, ``fmi2Get/SetReal``, ``…Integer``,
``…Boolean``, and their FMI 3.0 counterparts, :data:`_WATCHED`: the watchdog is an observer
of the run, :mod:`wmr_fmu.master.observers`, that wraps them). When one of them has not returned after
``timeout`` seconds of wall clock the watchdog:

1. writes ``result.csv`` with every row recorded so far (every output point before the point at
   which the FMU hung; atomically, as usual);
2. writes ``meta.json`` with status ``timeout`` and ``failure`` naming the instance, the FMI
   function, the communication time, status ``Timeout`` and a message;
3. prints one line to stderr and ends the process with :data:`EXIT_TIMEOUT` through
   ``os._exit`` — a normal exit, no signal, no core. The instance that hangs is executing and
   cannot be freed; the others are not freed either (freeing FMUs from a second thread while
   one of them runs is not safe). ``os._exit`` skips the libraries' exit-time destructors, which
   is what makes a process that still holds pythonfmu instances abort at a normal exit; the
   operating system reclaims the memory.

How it is race-free: the master's thread holds :attr:`StepWatchdog.lock` whenever it is *not*
inside a watched call and releases it for the duration of each call. The watchdog can take the
lock only while a call is in progress; while it holds it, a call that returns blocks before the
master touches anything, so the watchdog writes the results while nothing else does. The cost
is one Python wrapper and a lock release/acquire per watched call: measured ≈ +10 % stepping
time on upcc (0.247 → 0.275 s for 20 s simulated, best of 8), which is why it is off unless
asked for.

Limits: calls outside the hot path (instantiate, initialisation, terminate, free) are not timed;
an FMU that hangs while holding the interpreter lock inside C code (not a Python loop, not a
sleep, not a blocking system call) stops the watchdog too.
"""

from __future__ import annotations

import os
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .master.observers import Observer, RawCall

if TYPE_CHECKING:
    from .master import Master, RunResult
    from .scenario import Scenario
    from .stop import StopRequest

#: Exit status of a process ended by the watchdog (``wmr-fmu`` uses 2 for errors).
EXIT_TIMEOUT = 3

_WATCHED = ("fmi2DoStep", "fmi2GetReal", "fmi2SetReal", "fmi2GetInteger", "fmi2SetInteger",
            "fmi2GetBoolean", "fmi2SetBoolean",
            # FMI 3.0 instances (wmr_fmu.master.fmu3), model exchange ones included
            "fmi3DoStep", "fmi3GetFloat64", "fmi3SetFloat64", "fmi3GetInt32", "fmi3SetInt32",
            "fmi3GetInt64", "fmi3SetInt64", "fmi3GetBoolean", "fmi3SetBoolean", "fmi3SetTime",
            "fmi3SetContinuousStates", "fmi3GetContinuousStateDerivatives",
            "fmi3CompletedIntegratorStep")
#: the watched functions whose first argument after the instance is a time
_TIMED = ("fmi2DoStep", "fmi3DoStep", "fmi3SetTime")


class StepWatchdog(Observer):
    """An observer wrapping the hot-path calls plus a thread that ends a run stuck in one."""

    name = "step watchdog"

    def __init__(self, timeout: float, poll: float | None = None,
                 exit: Callable[[int], Any] = os._exit) -> None:
        if not timeout > 0:
            raise ValueError(f"the step timeout must be > 0 s, got {timeout!r}")
        self.timeout = float(timeout)
        self.poll = poll if poll is not None else min(0.25, self.timeout / 4)
        self.lock = threading.Lock()
        self.master: Master | None = None
        self._exit = exit
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        # the call in progress: function name, instance, time argument, entry time
        self._function = ""
        self._instance = "?"
        self._time: float | None = None
        self._entered = 0.0
        self._wall0 = 0.0
        self.fired = False

    # -- the observer hooks (main thread) -------------------------------------------------------

    def wrap_call(self, instance: str, function: str, call: RawCall) -> RawCall:
        if function not in _WATCHED:
            return call
        lock = self.lock
        clock = time.monotonic
        is_step = function in _TIMED

        def watched(component: Any, *args: Any) -> int:
            self._function = function
            self._instance = instance
            self._time = args[0] if is_step else None
            self._entered = clock()
            lock.release()
            try:
                return call(component, *args)
            finally:
                lock.acquire()

        return watched

    def run_started(self, run: Master) -> None:
        self.start(run)

    def run_finished(self, run: Master) -> None:
        self.stop()

    # -- life cycle ----------------------------------------------------------------------------

    def start(self, master: Master) -> None:
        self.master = master
        self._wall0 = time.perf_counter()
        self.lock.acquire()
        self._thread = threading.Thread(target=self._watch, name="wmr-fmu-step-watchdog",
                                        daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self.lock.locked():
            self.lock.release()
        if self._thread is not None:
            self._thread.join()

    # -- the watchdog thread -------------------------------------------------------------------

    def _watch(self) -> None:
        while not self._stop.wait(self.poll):
            if not self.lock.acquire(timeout=self.poll):
                continue  # the master is between calls
            try:
                if self._stop.is_set():
                    return
                stuck = time.monotonic() - self._entered
                if stuck > self.timeout:
                    self._fire(stuck)
            finally:
                if self.lock.locked():
                    self.lock.release()

    def describe(self, stuck: float) -> dict[str, Any]:
        """The ``failure`` entry of ``meta.json`` for the call in progress."""
        master = self.master
        t = self._time
        if t is None and master is not None:
            t = master.tb.seconds(master.last_good_ticks)
        return {
            "instance": self._instance,
            "function": self._function,
            "status": "Timeout",
            "time": t,
            "message": (f"{self._function} did not return within the step timeout of "
                        f"{self.timeout:g} s (stuck for {stuck:.1f} s); the process was ended "
                        "without freeing the FMU instances"),
            "phase": master.phase if master is not None else "?",
        }

    def _fire(self, stuck: float) -> None:
        from .master.record import run_meta
        from .master.recorder import write_json_atomic
        from .outdir import OutputError

        self.fired = True
        master = self.master
        failure = self.describe(stuck)
        out = "?"
        lost = ""
        if master is not None:
            master.failure = failure
            recorder = master.recorder
            if recorder is not None:
                try:
                    recorder.finish()
                except OutputError as exc:  # a full disk: the temporary file is removed
                    lost += f"; {exc}"
            meta = run_meta(master, False, time.perf_counter() - self._wall0, recorder, None)
            meta["status"] = "timeout"
            meta["failure"] = failure
            if master.out_dir is not None:
                try:
                    write_json_atomic(master.out_dir / "meta.json", meta)
                except OutputError as exc:
                    lost += f"; {exc}"
            out = str(master.out_dir)
        t = failure["time"]
        print(
            f"wmr-fmu run: error: instance '{failure['instance']}' did not return from "
            f"{failure['function']} at t = {t:g} s within the step timeout of {self.timeout:g} s "
            f"(results up to the last recorded row in {out}{lost}); process ended",
            file=sys.stderr, flush=True,
        )
        sys.stdout.flush()
        from .archive_safety import remove_all_extractions

        remove_all_extractions()  # os._exit skips atexit: no extraction folder left behind
        self._exit(EXIT_TIMEOUT)


def run_with_watchdog(scenario: Scenario, out_dir: Path | str, timeout: float, *,
                      progress: bool = True, resolve_fmu: Any = None,
                      stop: StopRequest | None = None) -> RunResult:
    """:func:`wmr_fmu.master.run_scenario` with a per-call timeout (see the module)."""
    from .master import run_scenario

    return run_scenario(scenario, Path(out_dir), progress=progress, resolve_fmu=resolve_fmu,
                        stop=stop, observers=[StepWatchdog(timeout)])
