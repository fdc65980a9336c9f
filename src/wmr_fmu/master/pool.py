"""Warm FMU instances kept between the runs of one process: ``fmi2Reset`` instead of
``fmi2FreeInstance`` + unloading the library + loading it + ``fmi2Instantiate``.

A sweep worker runs hundreds of co-simulations of the same system one after the other. Without
a pool every run loads each FMU's shared library, resolves its functions, instantiates the
slave and frees and unloads it all at the end (≈ 7 ms of a 0.2 s upcc run). With an
:class:`InstancePool` (``Master(..., instance_pool=pool)``) the master takes each instance from
the pool and gives it back at the end of the run; a healthy instance given back is terminated
(if the run initialised it and did not already) and reset, and the next run of the same
instance name on the same :class:`~.fmu.LoadedFmu` gets it in the *instantiated* state, exactly
where a fresh ``fmi2Instantiate`` leaves one.

What is reused, and what never is:

* **Only FMUs with our runtime** (``fmi_runtime/wmr_fmi_runtime.c``, recognised by its
  ``wmrFmi2Batch`` entry point). Its ``fmi2Reset`` replaces the Python slave object by a new one
  of the same class, built as ``fmi2Instantiate`` builds it: every port value, the FMI state and
  every state attribute (integrator state, estimates, noise generators, latency buffers) are
  those of a fresh instance, because the object is a fresh one
  (``tests/test_fmus_state.py`` checks outputs and the whole serialised FMU state of every FMU
  against a fresh instance, bit for bit). What a reset instance shares with a fresh one
  re-instantiated in the same process is the same either way: the loaded modules.
* **Foreign FMUs are re-instantiated for every run** (freed and unloaded as without a pool).
  FMI 2.0 requires ``fmi2Reset`` to restore the state after ``fmi2Instantiate``, but a host
  cannot verify that an exporter does so (``canGetAndSetFMUstate`` says nothing about reset,
  and exporters have been known to keep e.g. event or solver state), and a sweep must give each
  run exactly a fresh run's result.
* **Never after a failure**: an instance that returned Discard, Error or Fatal (``failed_status``
  set), whose terminate or reset does not return OK/Warning, or that the run never got past
  instantiating, is released as without a pool (freed after Error, not even that after Fatal);
  the next run instantiates a new one. A run that was stopped (diverged, timeout) leaves healthy
  instances: they are terminated and reset like those of a finished run.
* **Never when an observer wraps FMI calls** (:meth:`~.observers.Observer.wrap_call`): the
  wrapped functions are bound at instantiation; such runs get fresh instances.

Runs of several threads may share a pool (a Dask worker with more than one thread): taking and
keeping an instance are atomic, and an instance is only ever held by one run.
"""

from __future__ import annotations

import contextlib
import threading
from pathlib import Path

from .fmu import _LIVE_INSTANCES, BATCH_FUNCTION, WARNING, CallWrapper, FmuInstance, LoadedFmu


def has_our_runtime(inst: FmuInstance) -> bool:
    """Whether an instantiated FMU's binary is our runtime (its ``fmi2Reset`` builds a new
    slave object)."""
    return inst.slave is not None and hasattr(inst.slave.dll, BATCH_FUNCTION)


class InstancePool:
    """Idle, reset instances by (instance name, FMU file, batching); see the module."""

    def __init__(self) -> None:
        self._idle: dict[tuple[str, Path, bool], FmuInstance] = {}
        self._lock = threading.Lock()
        #: instances handed out again after a reset, and instantiated anew (for tests, benchmarks)
        self.reused = 0
        self.instantiated = 0

    def __len__(self) -> int:
        return len(self._idle)

    def acquire(self, name: str, fmu: LoadedFmu, wrap: CallWrapper | None,
                batching: bool) -> FmuInstance:
        """An instantiated instance ``name`` of ``fmu``: a reset one if the pool holds one, else
        a new one (raises :class:`~wmr_fmu.errors.WmrFmuError` as
        :meth:`~.fmu.FmuInstance.instantiate` does)."""
        with self._lock:
            inst = self._idle.pop((name, fmu.path, batching), None)
        if inst is not None and inst.fmu is fmu and wrap is None:
            _LIVE_INSTANCES[name] = inst  # routing of its log messages
            self.reused += 1
            return inst
        if inst is not None:  # another extraction of the file, or wrapped calls: a fresh one
            inst.release()
        inst = FmuInstance(name, fmu, wrap=wrap)
        try:
            inst.instantiate(batching=batching)
        finally:
            self.instantiated += 1
        return inst

    def give_back(self, inst: FmuInstance, batching: bool) -> None:
        """End of a run: keep ``inst`` reset for the next run, or release it. Never raises."""
        key = (inst.name, inst.fmu.path, batching)
        keep = False
        with contextlib.suppress(Exception):
            keep = inst._wrapper is None and has_our_runtime(inst) and reset(inst)
        if keep:
            with self._lock:
                keep = key not in self._idle  # another run's instance of that name is kept
                if keep:
                    self._idle[key] = inst
        if not keep:
            with contextlib.suppress(Exception):  # release never raises; best effort
                inst.release()

    def holds(self, inst: FmuInstance) -> bool:
        """Whether ``inst`` was given back and kept (released by its run, reset)."""
        with self._lock:
            return any(idle is inst for idle in self._idle.values())

    def close(self) -> None:
        """Free every idle instance (and unload its library) while the interpreter is alive."""
        with self._lock:
            idle, self._idle = list(self._idle.values()), {}
        for inst in idle:
            with contextlib.suppress(Exception):
                inst.release()


def reset(inst: FmuInstance) -> bool:
    """Terminate (if initialised) and ``fmi2Reset`` a healthy instance; ``True`` when it is back
    in the *instantiated* state, ``False`` (the caller releases it) otherwise."""
    if not inst.instantiated or inst.slave is None or inst.dead or inst.failed_status is not None:
        return False
    if inst.initialized:
        status = inst.raw_terminate(inst.component)
        if status > WARNING:
            inst.mark_failed(status)
            return False
        inst.initialized = False
    status = inst.slave._functions["fmi2Reset"](inst.component)
    if status > WARNING:
        inst.mark_failed(status)
        return False
    inst.last_error_message = None
    return True
