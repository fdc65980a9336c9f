"""Observers of a run: whatever watches a co-simulation without being part of its coupling.

The recorder (``result.csv``), the per-call watchdog (:mod:`wmr_fmu.watchdog`), the sweep's run
guard and in-memory series (:mod:`wmr_fmu.sweep.worker`), the progress bar and the benchmarks'
timers are all :class:`Observer` subclasses handed to the runner
(``Master(..., observers=[...])``). A subclass overrides only the hooks it needs; the runner
calls only overridden ones, so an unused hook costs nothing on the hot path.

Hooks, in the order they are called:

* :meth:`Observer.watched_outputs` — before the instances are created: outputs the observer
  reads from the signal table that are neither connected nor recorded (only used outputs are
  read);
* :meth:`Observer.wrap_call` — once per instance and raw FMI function of the hot path
  (``fmi2DoStep``, ``fmi2Get/Set{Real,Integer,Boolean}``) when the instance is created: return
  the function itself or a wrapper (timing, a watchdog). Named explicitly: no guessing from
  ``__name__``;
* :meth:`Observer.run_started` — before any instance exists (the runner is passed: its scenario,
  time base, :attr:`~.runner.Master.stop`, ``columns``);
* :meth:`Observer.initialized` — after initialisation, before the first step
  (:attr:`~.runner.Master.table` holds every output at the start time);
* :meth:`Observer.sample` — at every output point, the recorded row (time, then one value per
  recorded column; the array is reused: copy what you keep);
* :meth:`Observer.step_finished` — after every communication point (after every few, for an
  observer with :attr:`Observer.coarse_steps`, and at a point where its
  :meth:`Observer.watch_limit` is passed);
* :meth:`Observer.run_finished` — at the end whatever happened, after every instance was
  terminated and freed and ``meta.json`` written.

**Stopping a run.** An observer that wants the run to end asks
``run.stop.request(reason="…", by="…")`` (:class:`wmr_fmu.stop.StopRequest`; from any hook or
any thread). The runner finishes the communication point it is in, records its row, terminates
and frees every healthy instance, writes ``meta.json`` with status ``stopped`` and
``stop = {"by": …, "reason": …}``, and raises :class:`wmr_fmu.stop.RunStoppedError` carrying the
reason. No FMU is blamed and no FMI status is invented.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterable
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import numpy as np

    from .runner import Master

#: A raw FMI function as the master calls it (``fn(component, ...) -> status``).
RawCall = Callable[..., int]


class Observer:
    """Base of the run's observers; see the module."""

    #: who asked for a stop, in ``meta.json``
    name = "observer"
    #: an observer that overrides :meth:`wrap_call` sees the separate fmi2 functions unless it
    #: sets this: then an instance's calls between two points may come as one ``wmrFmi2Batch``
    #: (``function`` names it; see :mod:`.signals`)
    wraps_batches = False
    #: whether :meth:`step_finished` or :meth:`run_finished` reads recorded outputs from
    #: :attr:`~.runner.Master.table` (beyond :meth:`watched_outputs`). While no observer does,
    #: the master gets an instance's recorded-only outputs only where they are recorded (its
    #: reads before a keep), the connected and watched ones at every read
    reads_table = True
    #: whether :meth:`step_finished` may come only after every few points (a display of the
    #: progress; an observer whose per-point verdict is :meth:`watch_limit`): the master's step
    #: loop in C (:mod:`.cloop`) then still applies
    coarse_steps = False
    #: whether :meth:`sample` may come late: the rows in their order, every one before the run
    #: ends (an in-memory recorder), not necessarily before the next point runs
    late_samples = False

    def wrap_call(self, instance: str, function: str, call: RawCall) -> RawCall:
        return call

    def watched_outputs(self) -> Iterable[tuple[str, str]]:
        """``(instance, output)`` pairs this observer reads from :attr:`~.runner.Master.table`
        though they are neither connected nor recorded (the master reads only used outputs)."""
        return ()

    def watch_limit(self) -> tuple[str, str, float] | None:
        """``(instance, output, bound)``: a Real output (one of :meth:`watched_outputs`) this
        observer checks after every point — beyond ``bound``, or NaN, it asks for a stop — so
        that a :attr:`coarse_steps` observer is still called at the very point where that
        happens (the step loop in C checks the value and calls :meth:`step_finished` there)."""
        return None

    def run_started(self, run: Master) -> None:
        pass

    def initialized(self, run: Master) -> None:
        pass

    def sample(self, t: float, row: np.ndarray) -> None:
        pass

    def step_finished(self, t: float) -> None:
        pass

    def run_finished(self, run: Master) -> None:
        pass


def overrides(observer: Observer, hook: str) -> bool:
    """Whether ``observer`` implements ``hook`` (the runner calls only those)."""
    return getattr(type(observer), hook) is not getattr(Observer, hook)


def wrapper_for(observers: list[Observer]) -> Callable[[str, str, RawCall], RawCall] | None:
    """One ``wrap(instance, function, call)`` applying every observer's :meth:`wrap_call`."""
    wrapping = [o for o in observers if overrides(o, "wrap_call")]
    if not wrapping:
        return None

    def wrap(instance: str, function: str, call: RawCall) -> RawCall:
        for o in wrapping:
            call = o.wrap_call(instance, function, call)
        return call

    return wrap


class ProgressBar(Observer):
    """A tqdm bar on stderr over simulated time (shown after 1 s of wall clock)."""

    name = "progress bar"
    reads_table = False
    coarse_steps = True

    def __init__(self) -> None:
        self._bar: Any = None

    #: wall-clock seconds before the bar appears (tqdm is not even imported before)
    DELAY_S = 1.0

    def initialized(self, run: Master) -> None:
        tb = run.tb
        self._t0 = tb.seconds(tb.start_ticks)
        self._total = tb.seconds(tb.stop_ticks) - self._t0
        self._every = self._total / 200
        self._next = self._t0 + self._every
        self._shown = 0.0
        self._wall0 = time.perf_counter()

    def step_finished(self, t: float) -> None:
        if t >= self._next:
            if self._bar is None:
                if time.perf_counter() - self._wall0 < self.DELAY_S:
                    self._next = t + self._every
                    return
                from tqdm import tqdm

                self._bar = tqdm(total=self._total, unit="s", leave=False, file=sys.stderr,
                                 bar_format="{l_bar}{bar}| {elapsed}<{remaining}")
            self._bar.update(t - self._t0 - self._shown)
            self._shown = t - self._t0
            self._next = t + self._every

    def run_finished(self, run: Master) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None
