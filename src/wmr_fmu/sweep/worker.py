"""The worker side of a sweep: FMUs extracted once per worker process, one co-simulation per task.

The client ships the bytes of every FMU the sweep uses in a :class:`FmuBundle` worker plugin
(so a worker on another machine needs no shared file system); each worker process writes and
extracts every FMU once and reuses the extraction for all its runs. FMUs are never pickled.

A run (:func:`run_one`) is the master's full co-simulation (:class:`wmr_fmu.master.Master`) with a
:class:`RunGuard` on the FMI calls:

* before every ``fmi2DoStep`` the wall clock is checked against the per-run timeout; past it the
  call is not made and Error is returned, so the master stops cleanly, frees every instance and
  the run is recorded as ``timeout``;
* after every ``fmi2GetReal`` of the controller its ``image_error_norm`` is checked against the
  divergence bound (and for NaN); beyond it Error is returned and the run is ``diverged``.

A run stuck inside one FMU call cannot be stopped from inside its process: the client restarts
that worker after the timeout plus a grace period (see :mod:`.driver`). Every run's instances are
freed by the master before the task returns, so a worker never exits holding an FMU instance.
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

import numpy as np
from distributed import WorkerPlugin

from ..errors import WmrFmuError
from ..master import Master, SimulationFailedError, load_system
from ..master.fmu import ERROR, LoadedFmu, safe_temp_dir
from ..scenario import PortRef, Scenario
from ..stop import Interrupted, StopRequest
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

    def __init__(self, fmus: dict[str, bytes]) -> None:
        self.fmus = fmus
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
        return {"fmus": self.fmus}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(state["fmus"])  # type: ignore[misc]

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

    @property
    def scratch(self) -> Path:
        """Where this worker's runs write their (temporary) result files."""
        if self.directory is None:
            self._lazy_setup()
        assert self.directory is not None
        d = self.directory / "runs"
        d.mkdir(exist_ok=True)
        return d

    def resolve(self, name: str) -> Path:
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
                with open(self.directory / _EXTRACTIONS, "a", encoding="utf-8") as f:
                    f.write(f"{extracted}\n")
                self._extracted.add(cached.path)
            system.instance_fmu[name] = cached
        system.fmus = {}  # the master's cleanup must not delete the shared extractions


class RunGuard:
    """Wraps the FMI functions of one run (the master's ``timer`` hook): timeout and divergence.

    ``cancelled`` (polled before a ``fmi2DoStep`` at most every :attr:`POLL_S` of wall clock)
    says the client no longer wants the run (a stopped sweep cancels what is in flight): the
    guard then requests :attr:`stop`, and the master stops at the end of that point and frees
    everything, so the worker is idle again at once instead of finishing a run nobody records.
    """

    POLL_S = 0.1

    def __init__(self, deadline: float, controller: str, bound: float,
                 cancelled: Callable[[], bool] | None = None) -> None:
        self.deadline = deadline
        self.cancelled = cancelled
        self.stop = StopRequest()
        self.controller = controller
        self.bound = bound
        self.master: Master | None = None
        self.timed_out = False
        self.diverged: tuple[float, float] | None = None  # (|Δy|, time of the step)
        self._error_vr: int = -1
        self._component: Any = None
        self._positions: dict[int, int] = {}
        self._sim_time = 0.0

    def __call__(self, fn: Callable[..., int]) -> Callable[..., int]:
        name = getattr(fn, "__name__", "")
        if name == "fmi2DoStep":
            return self._do_step(fn)
        if name == "fmi2GetReal":
            return self._get_real(fn)
        return fn

    def _do_step(self, fn: Callable[..., int]) -> Callable[..., int]:
        clock, deadline = time.perf_counter, self.deadline
        cancelled, stop, poll = self.cancelled, self.stop, self.POLL_S
        next_poll = [clock() + poll]

        def do_step(component: Any, t: float, h: float, flag: int) -> int:
            now = clock()
            if now > deadline:
                self.timed_out = True
                return ERROR
            if cancelled is not None and now > next_poll[0]:
                next_poll[0] = now + poll
                if cancelled():
                    stop.request()
            self._sim_time = t
            return fn(component, t, h, flag)

        return do_step

    def _find_controller(self) -> None:
        """Once the controller is instantiated: its component and the error's value reference."""
        if self.master is None:
            return
        inst = self.master.instances.get(self.controller)
        if inst is None or not inst.instantiated:
            return
        var = inst.fmu.variables.get("image_error_norm")
        self._error_vr = -1 if var is None else var.value_reference
        self._component = inst.component

    def _get_real(self, fn: Callable[..., int]) -> Callable[..., int]:
        positions = self._positions

        def get_real(component: Any, vrs: Any, n: int, values: Any) -> int:
            status = fn(component, vrs, n, values)
            if self._component is None:
                self._find_controller()
            if component != self._component or status >= ERROR:
                return status
            pos = positions.get(id(vrs))
            if pos is None:
                refs = list(vrs)
                pos = refs.index(self._error_vr) if self._error_vr in refs else -1
                positions[id(vrs)] = pos
            if pos >= 0:
                err = values[pos]
                if not err <= self.bound:  # also catches NaN
                    self.diverged = (float(err), self._sim_time)
                    return ERROR
            return status

        return get_real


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


def _read_series(csv_path: Path) -> dict[str, np.ndarray]:
    with open(csv_path, encoding="utf-8") as f:
        header = [h.strip('"') for h in f.readline().rstrip("\n").split(",")]
        has_rows = bool(f.readline().strip())
    if not has_rows:
        return {h: np.empty(0) for h in header}
    data = np.loadtxt(csv_path, delimiter=",", skiprows=1, ndmin=2)
    return {h: data[:, i] for i, h in enumerate(header)}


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


def execute_run(run: RunSpec, limits: RunLimits, bundle: FmuBundle, scratch: Path,
                keep_series: bool, cancelled: Callable[[], bool] | None = None) -> RunOutcome:
    """One co-simulation with metrics; never raises for a failed run.

    ``cancelled`` is polled during the run (see :class:`RunGuard`); a cancelled run stops early
    with status ``cancelled`` (the client does not record it).
    """
    wall0 = time.perf_counter()
    worker = _worker_address()
    nan_metrics: dict[str, Any] = dict.fromkeys(METRIC_COLUMNS, math.nan)
    if run.scenario is None:
        return RunOutcome(run.index, "invalid", run.error, nan_metrics, 0.0, worker)
    out_dir = scratch / f"run-{run.index}"
    guard = RunGuard(wall0 + limits.timeout, limits.controller, limits.divergence_bound,
                     cancelled)
    status, message = "ok", ""
    simulated_until = math.nan
    try:
        scenario = run.scenario if keep_series else _metrics_only(run.scenario, limits, bundle)
        system = load_system(scenario, bundle.resolve, bundle.loaded)
        bundle.share_extractions(system)
        master = Master(system, out_dir, progress=False, timer=guard, stop=guard.stop)
        guard.master = master
        result = master.run()
        csv_path = result.csv_path
        stepping = result.meta.get("stepping_wall_time_s")
    except SimulationFailedError as exc:
        csv_path = out_dir / "result.csv"
        simulated_until = float(exc.meta.get("simulated_until", math.nan))
        stepping = exc.meta.get("stepping_wall_time_s")
        if guard.timed_out:
            status = "timeout"
            message = (f"wall-clock timeout: stopped after {limits.timeout:g} s at t = "
                       f"{exc.meta.get('simulated_until', 0.0):g} s")
        elif guard.diverged is not None:
            status = "diverged"
            err, t = guard.diverged
            message = (f"|Δy| = {err:.4g} px exceeds the divergence bound "
                       f"{limits.divergence_bound:g} px at t = {t:g} s")
        else:
            status = "failed"
            message = str(exc).split(": ", 1)[-1]
    except WmrFmuError as exc:
        shutil.rmtree(out_dir, ignore_errors=True)
        return RunOutcome(run.index, "invalid", str(exc).splitlines()[0], nan_metrics,
                          time.perf_counter() - wall0, worker)
    except Interrupted as exc:  # cancelled by the client: stopped and freed, nobody records it
        shutil.rmtree(out_dir, ignore_errors=True)
        return RunOutcome(run.index, "cancelled", exc.line(), nan_metrics,
                          time.perf_counter() - wall0, worker)
    metrics = nan_metrics
    series_bytes = None
    try:
        if csv_path.is_file():
            series = _read_series(csv_path)
            metrics = run_metrics(series, limits.controller, limits.camera,
                                  window=limits.metrics_window,
                                  settle_threshold=limits.settle_threshold)
            ctrl = run.scenario.instances.get(limits.controller)
            if ctrl is not None:
                metrics["bounds_hit"] = bounds_hit(series, limits.controller, ctrl.parameters)
            if keep_series:
                series_bytes = zlib.compress(csv_path.read_bytes(), 6)
    finally:
        shutil.rmtree(out_dir, ignore_errors=True)
    if math.isnan(metrics.get("simulated_until_s", math.nan)):
        metrics = {**metrics, "simulated_until_s": simulated_until}
    if status == "ok" and not math.isfinite(metrics.get("final_error_px", math.nan)):
        status, message = "diverged", "the image error is not finite at the end of the run"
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
        return execute_run(run, limits, bundle, bundle.scratch, keep_series, _task_cancelled(key))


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
