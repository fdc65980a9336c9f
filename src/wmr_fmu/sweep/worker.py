"""The worker side of a sweep: FMUs extracted once per worker process, one co-simulation per task.

The client ships the bytes of every FMU the sweep uses in a :class:`FmuBundle` worker plugin
(so a worker on another machine needs no shared file system); each worker process writes and
extracts every FMU once and reuses the extraction for all its runs. FMUs are never pickled.
Each worker process also keeps its FMU instances warm between runs (an
:class:`~wmr_fmu.master.InstancePool`): a healthy instance of our runtime is terminated and
``fmi2Reset`` at the end of a run and taken by the next one instead of being freed, unloaded,
loaded and instantiated again; foreign FMUs, and any instance after a Discard/Error/Fatal, are
instantiated afresh (:mod:`wmr_fmu.master.pool`). A run gets exactly a fresh run's result either
way (``tests/test_sweep_reuse.py``: rows and metrics bit for bit, after failed and diverged runs
too).

A run (:func:`run_one`) is the master's full co-simulation (:class:`wmr_fmu.master.Master`)
without files, watched by two observers (:mod:`wmr_fmu.master.observers`): a :class:`RunGuard`
that asks the run to stop past the per-run wall-clock timeout (``timeout``) or when the
controller's ``image_error_norm`` passes the divergence bound or is NaN (``diverged``) — the run
then ends cleanly, every instance terminated and reset (or freed), with that reason — and a
:class:`~wmr_fmu.master.MemoryRecorder` whose rows the metrics are computed from. The series is
formatted as ``result.csv`` only when the sweep keeps it (``--series``).

A run stuck inside one FMU call cannot be stopped from inside its process: the client restarts
that worker after the timeout plus a grace period (see :mod:`.driver`). Every run's instances are
reset and kept, or freed, by the master before the task returns; the kept ones are freed (and
their libraries unloaded) when the plugin is torn down (:meth:`FmuBundle.teardown`: the end of
the sweep, the worker's shutdown), so a worker never exits holding an FMU instance.
"""

from __future__ import annotations

import asyncio
import hashlib
import logging
import math
import os
import shutil
import signal
import tempfile
import threading
import time
import zlib
from collections.abc import Callable, Coroutine, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from distributed import WorkerPlugin

from ..errors import WmrFmuError
from ..master import (
    InstancePool,
    Master,
    MemoryRecorder,
    Observer,
    SimulationFailedError,
    load_system,
)
from ..master.fmu import LoadedFmu, safe_temp_dir
from ..scenario import PortRef, Scenario
from ..stop import Interrupted, RunStoppedError
from .metrics import METRIC_COLUMNS, bounds_hit, run_metrics
from .spec import RunLimits, RunSpec

log = logging.getLogger(__name__)

PLUGIN_NAME = "wmr-fmu-sweep-fmus"
START_TOPIC = "wmr-fmu-sweep-start"
#: Preloaded by the workers of the local cluster the driver starts (calls :func:`dask_setup`).
LOCAL_WORKER_PRELOAD = __name__


def dask_setup(worker: Any) -> None:
    """Dask preload hook of the local cluster's worker processes: ignore SIGINT and SIGTERM.

    Ctrl-C in a terminal signals the whole process group, and so does a service manager's
    SIGTERM (systemd's default). The client then stops the sweep and shuts its cluster down (the
    nanny stops each worker through its queue, SIGKILL after a timeout); a signal in a worker would
    only kill it mid-run, with tracebacks on the terminal and a nanny restarting it. A worker
    still exits when the client process is gone (the nanny's parent pipe closes). Workers of a
    cluster of your own (``dask worker``) do not preload this and keep their handlers.
    """
    if threading.current_thread() is threading.main_thread():
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, signal.SIG_IGN)


def fmu_key(name: str, data: bytes) -> str:
    """Content-addressed name of an FMU in a bundle (not a path: no '/' and no '.fmu')."""
    return f"{name}-{hashlib.sha256(data).hexdigest()[:16]}"


_BUNDLE_PREFIX = "wmr_fmu_sweep_"
_EXTRACTIONS = "extractions.txt"


def _remove_bundle(directory: Path) -> None:
    """Delete a bundle directory and the FMU extractions it lists."""
    try:
        listed = (directory / _EXTRACTIONS).read_text(encoding="utf-8").split()
    except OSError:
        listed = []
    for line in listed:
        extracted = Path(line)
        if extracted.name.startswith("wmr_fmu_") and extracted.parent == directory.parent:
            shutil.rmtree(extracted, ignore_errors=True)
    shutil.rmtree(directory, ignore_errors=True)


def remove_stale_bundles() -> None:
    """Delete the bundles of worker processes that no longer exist (killed, crashed)."""
    base = Path(tempfile.gettempdir())
    for d in base.glob(f"{_BUNDLE_PREFIX}*_*"):
        try:
            pid = int(d.name[len(_BUNDLE_PREFIX):].split("_", 1)[0])
        except ValueError:
            continue
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            _remove_bundle(d)
        except PermissionError:
            continue


class FmuBundle(WorkerPlugin):
    """Worker plugin holding the FMUs of a sweep; writes them once per worker process.

    ``setup`` runs when the plugin is registered and on every worker that joins or is restarted
    later; ``teardown`` (unregistered, worker shutdown) deletes the extractions — once no run is
    executing in this process any more: a run cancelled by a stopped sweep, or stuck, still runs
    its FMUs from them (deleting them under it crashed the worker). Unregistered from a running
    worker (the end of a stopped sweep), it waits up to :attr:`TEARDOWN_WAIT_S` for the cancelled
    runs to stop; otherwise the last run to finish deletes them, and if the process is killed
    first (a stuck run, a restart), the next sweep's ``setup`` does (stale bundles).
    """

    TEARDOWN_WAIT_S = 3.0

    name = PLUGIN_NAME

    def __init__(self, fmus: dict[str, bytes], reuse_instances: bool = True) -> None:
        self.fmus = fmus
        #: keep instances warm between runs (``False``: every run instantiates its own)
        self.reuse_instances = reuse_instances
        self.pool = InstancePool()
        self.directory: Path | None = None
        self.paths: dict[str, Path] = {}
        self.loaded: dict[Path, LoadedFmu] = {}
        self._extracted: set[Path] = set()
        self._outputs: dict[str, frozenset[str]] = {}
        self._lock = threading.Lock()
        self._active = 0  # runs executing in this process
        self._torn_down = False
        self._removed = False

    def __getstate__(self) -> dict[str, Any]:
        return {"fmus": self.fmus, "reuse_instances": self.reuse_instances}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(state["fmus"], state.get("reuse_instances", True))  # type: ignore[misc]

    def setup(self, worker: Any = None) -> None:
        remove_stale_bundles()
        self.directory = safe_temp_dir(f"{_BUNDLE_PREFIX}{os.getpid()}_")
        for key, data in self.fmus.items():
            path = self.directory / f"{key}.fmu"
            path.write_bytes(data)
            self.paths[key] = path

    def teardown(self, worker: Any = None) -> Coroutine[Any, Any, None] | None:
        with self._lock:
            self._torn_down = True
            active = self._active
        if not active:
            self._remove()
            return None
        from distributed.core import Status

        if worker is not None and getattr(worker, "status", None) == Status.running:
            return self._remove_when_idle()  # awaited by the worker: its event loop goes on
        return None  # closing: deleted by the last run to finish, or stale (see the class)

    async def _remove_when_idle(self) -> None:
        end = time.monotonic() + self.TEARDOWN_WAIT_S
        while time.monotonic() < end:
            await asyncio.sleep(0.05)
            with self._lock:
                if not self._active:
                    break
        with self._lock:
            idle = not self._active
        if idle:
            self._remove()

    @contextmanager
    def running(self) -> Iterator[None]:
        """Around one run: the extractions stay until it is over."""
        with self._lock:
            self._active += 1
        try:
            yield
        finally:
            with self._lock:
                self._active -= 1
                last = self._active == 0 and self._torn_down
            if last:
                self._remove()

    def _remove(self) -> None:
        with self._lock:
            if self._removed:
                return
            self._removed = True
        self.pool.close()  # idle instances freed (and their libraries unloaded) first
        for fmu in self.loaded.values():
            fmu.cleanup()
        self.loaded.clear()
        self._extracted.clear()
        if self.directory is not None:
            _remove_bundle(self.directory)
            self.directory = None

    def _lazy_setup(self) -> None:
        """Set up on first use outside a worker; never again once torn down (a run that starts
        while the plugin is being removed must not write a new bundle nobody deletes)."""
        if self._torn_down:
            raise WmrFmuError("the sweep's FMU bundle was removed from this worker")
        self.setup()

    def resolve(self, name: str, fmi: int = 2) -> Path:
        """The bundled file of key ``name`` (``fmi``: the key already names the FMI version's
        file, see ``sweep.driver._bundle_text``)."""
        if self.directory is None:
            self._lazy_setup()
        try:
            return self.paths[name]
        except KeyError:
            raise WmrFmuError(f"FMU '{name}' is not in the sweep's bundle") from None

    def outputs(self, name: str) -> frozenset[str]:
        """Output names of a bundled FMU (model description read once per worker)."""
        cached = self._outputs.get(name)
        if cached is None:
            from ..archive_safety import read_model_description

            md = read_model_description(self.resolve(name), f"FMU '{name}'")
            cached = frozenset(v.name for v in md.modelVariables if v.causality == "output")
            self._outputs[name] = cached
        return cached

    def share_extractions(self, system: Any) -> None:
        """Make a freshly loaded system use this worker's FMUs, each read and extracted once.

        ``load_system(..., loaded_fmus=self.loaded)`` already reuses the archives read by
        earlier runs; this extracts new ones now and notes where (for stale clean-up).
        """
        for name, fmu in list(system.instance_fmu.items()):
            cached = self.loaded.setdefault(fmu.path, fmu)
            if cached.path not in self._extracted:
                extracted = cached.unzip_dir  # extract now, and note where
                assert self.directory is not None
                if cached.cache_entry is None:  # (an entry of the FMU cache is shared: kept)
                    with open(self.directory / _EXTRACTIONS, "a", encoding="utf-8") as f:
                        f.write(f"{extracted}\n")
                self._extracted.add(cached.path)
            system.instance_fmu[name] = cached
        system.fmus = {}  # the master's cleanup must not delete the shared extractions


class RunGuard(Observer):
    """The sweep's observer of one run: wall-clock timeout, divergence, cancellation.

    After every communication point (and once after initialisation):

    * past the deadline (``run.timeout`` of wall clock) it asks the run to stop with the reason
      ``wall-clock timeout: …`` (status ``timeout``);
    * when the controller's ``image_error_norm`` in the signal table is beyond the divergence
      bound (or NaN) it asks the run to stop with the reason ``|Δy| = … exceeds the divergence
      bound …`` (status ``diverged``);
    * ``cancelled`` (polled at most every :attr:`POLL_S` of wall clock) says the client no longer
      wants the run (a stopped sweep cancels what is in flight): a plain stop request, the run
      ends interrupted and nobody records it.

    The run then stops at the end of that point and terminates and frees every instance, so the
    worker is idle again at once; no FMU is blamed (:mod:`wmr_fmu.master.observers`).
    """

    POLL_S = 0.1
    TIMEOUT, DIVERGENCE = "sweep timeout", "sweep divergence bound"
    #: the wall-clock checks need not come after every point; the divergence check does, and
    #: does through :meth:`watch_limit` (the step loop in C calls it at that very point)
    coarse_steps = True

    def __init__(self, deadline: float, timeout: float, controller: str, bound: float,
                 cancelled: Callable[[], bool] | None = None) -> None:
        self.deadline = deadline
        self.timeout = timeout
        self.cancelled = cancelled
        self.controller = controller
        self.bound = bound
        self.run: Master | None = None
        self._error: Any = None  # the signal table's Reals, when the controller has the output
        self._pos = -1
        self._next_poll = 0.0

    def watched_outputs(self) -> tuple[tuple[str, str], ...]:
        return ((self.controller, "image_error_norm"),)

    def watch_limit(self) -> tuple[str, str, float] | None:
        return (self.controller, "image_error_norm", self.bound)

    def run_started(self, run: Master) -> None:
        self.run = run
        self._next_poll = time.perf_counter() + self.POLL_S

    def initialized(self, run: Master) -> None:
        assert run.table is not None
        pos = run.table.position(self.controller, "image_error_norm")
        if pos is not None:
            self._error, self._pos = run.table.real, pos
        self.step_finished(run.tb.seconds(run.tb.start_ticks))

    def step_finished(self, t: float) -> None:
        run = self.run
        assert run is not None
        if self._error is not None:
            err = self._error[self._pos]
            if not err <= self.bound:  # also catches NaN
                run.stop.request(reason=f"|Δy| = {float(err):.4g} px exceeds the divergence "
                                        f"bound {self.bound:g} px at t = {t:g} s",
                                 by=self.DIVERGENCE)
                return
        now = time.perf_counter()
        if now > self.deadline:
            run.stop.request(reason=f"wall-clock timeout: stopped after {self.timeout:g} s at "
                                    f"t = {t:g} s", by=self.TIMEOUT)
        elif self.cancelled is not None and now > self._next_poll:
            self._next_poll = now + self.POLL_S
            if self.cancelled():
                run.stop.request()


@dataclass
class RunOutcome:
    """What a worker sends back for one run (plain data, small)."""

    index: int
    status: str  # ok | diverged | failed | timeout | invalid | error | cancelled (not recorded)
    message: str
    metrics: dict[str, Any]
    wall_time_s: float
    worker: str
    series_csv: bytes | None = None  # zlib-compressed result.csv, when asked for
    stepping_wall_time_s: float = math.nan  # the master's stepping loop only (no load, no I/O)


#: Controller outputs the metrics read (those the controller has); plus the camera's ``visible``.
METRIC_OUTPUTS = ("image_error_norm", "projection_active", "v_cmd", "omega_cmd", "force_cmd",
                  "torque_cmd", *(f"phi_a_{i}" for i in range(1, 9)),
                  *(f"phi_b_{i}" for i in range(1, 6)))


def _metrics_only(scenario: Scenario, limits: RunLimits, bundle: FmuBundle) -> Scenario:
    """The scenario recording only the signals the metrics need (smaller, faster result file)."""
    refs = []
    for inst, names in ((limits.controller, METRIC_OUTPUTS), (limits.camera, ("visible",))):
        spec = scenario.instances.get(inst)
        if spec is None:
            continue
        outputs = bundle.outputs(spec.fmu)
        refs += [PortRef(inst, n) for n in names if n in outputs]
    return replace(scenario, record=tuple(refs))


def _bundle() -> FmuBundle:
    from distributed import get_worker

    worker = get_worker()
    plugin = worker.plugins.get(PLUGIN_NAME)
    if plugin is None:
        raise WmrFmuError("this worker has no FMU bundle (the sweep's plugin was not registered)")
    return plugin


def _worker_address() -> str:
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except (ImportError, ValueError):
        return "local"


def announce_start(key: str, index: int) -> None:
    """Tell the client (through the scheduler's event log) that a run started, and where."""
    try:
        from distributed import get_worker

        worker = get_worker()
    except (ImportError, ValueError):
        return
    worker.log_event(START_TOPIC, {"key": key, "index": index, "worker": worker.address})


def execute_run(run: RunSpec, limits: RunLimits, bundle: FmuBundle, keep_series: bool,
                cancelled: Callable[[], bool] | None = None) -> RunOutcome:
    """One co-simulation with metrics; never raises for a failed run.

    ``cancelled`` is polled during the run (see :class:`RunGuard`); a cancelled run stops early
    with status ``cancelled`` (the client does not record it).
    """
    wall0 = time.perf_counter()
    worker = _worker_address()
    nan_metrics: dict[str, Any] = dict.fromkeys(METRIC_COLUMNS, math.nan)
    if run.scenario is None:
        return RunOutcome(run.index, "invalid", run.error, nan_metrics, 0.0, worker)
    guard = RunGuard(wall0 + limits.timeout, limits.timeout, limits.controller,
                     limits.divergence_bound, cancelled)
    memory = MemoryRecorder()
    status, message = "ok", ""
    try:
        scenario = run.scenario if keep_series else _metrics_only(run.scenario, limits, bundle)
        system = load_system(scenario, bundle.resolve, bundle.loaded)
        bundle.share_extractions(system)
        pool = bundle.pool if bundle.reuse_instances else None
        meta = Master(system, None, progress=False, observers=[guard, memory],
                      instance_pool=pool).run().meta
    except RunStoppedError as exc:  # the guard's verdict, with its reason
        meta = exc.meta
        status = "timeout" if exc.by == RunGuard.TIMEOUT else "diverged"
        message = exc.reason
    except SimulationFailedError as exc:
        meta = exc.meta
        status = "failed"
        message = str(exc).split(": ", 1)[-1]
    except WmrFmuError as exc:
        return RunOutcome(run.index, "invalid", str(exc).splitlines()[0], nan_metrics,
                          time.perf_counter() - wall0, worker)
    except Interrupted as exc:  # cancelled by the client: stopped and freed, nobody records it
        return RunOutcome(run.index, "cancelled", exc.line(), nan_metrics,
                          time.perf_counter() - wall0, worker)
    series = memory.series()
    metrics = run_metrics(series, limits.controller, limits.camera,
                          window=limits.metrics_window, settle_threshold=limits.settle_threshold)
    ctrl = run.scenario.instances.get(limits.controller)
    if ctrl is not None:
        metrics["bounds_hit"] = bounds_hit(series, limits.controller, ctrl.parameters)
    series_bytes = zlib.compress(memory.csv_bytes(), 6) if keep_series else None
    if math.isnan(metrics.get("simulated_until_s", math.nan)):
        metrics = {**metrics, "simulated_until_s": float(meta.get("simulated_until", math.nan))}
    if status == "ok" and not math.isfinite(metrics.get("final_error_px", math.nan)):
        status, message = "diverged", "the image error is not finite at the end of the run"
    stepping = meta.get("stepping_wall_time_s")
    return RunOutcome(run.index, status, message, metrics, time.perf_counter() - wall0, worker,
                      series_bytes, float(stepping) if stepping is not None else math.nan)


def run_one(run: RunSpec, limits: RunLimits, key: str, keep_series: bool) -> RunOutcome:
    """Dask task: announce the start, run, and return the outcome (plain data)."""
    # FMU warnings (e.g. the feature point leaving the image) would flood the worker's stderr
    # over hundreds of runs; errors still show, and the last error message is kept regardless
    logging.getLogger("wmr_fmu.fmu").setLevel(logging.ERROR)
    logging.getLogger("wmr_fmu.parameter_use").setLevel(logging.ERROR)  # same for every run
    announce_start(key, run.index)
    bundle = _bundle()
    with bundle.running():
        return execute_run(run, limits, bundle, keep_series, _task_cancelled(key))


def _task_cancelled(key: str) -> Callable[[], bool] | None:
    """Whether the client cancelled this task (the worker's own view of it, no round trip)."""
    try:
        from distributed import get_worker

        state = get_worker().state
    except (ImportError, ValueError, AttributeError):
        return None

    def cancelled() -> bool:
        ts = state.tasks.get(key)
        return ts is None or ts.state in ("cancelled", "released", "forgotten")

    return cancelled
