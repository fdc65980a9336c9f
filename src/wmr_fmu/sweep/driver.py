"""The client side of a sweep: a Dask cluster, the runs in flight, failures, resume and progress.

* Cluster: a :class:`distributed.LocalCluster` of ``workers`` processes with one thread each (one
  interpreter and one GIL per process; pythonfmu FMUs of one process share ``sys.modules``), or
  any running scheduler given by address. For a local cluster the scheduler is configured with
  ``allowed-failures = 0`` and ``worker-saturation = 1.0``; for your own scheduler set
  ``DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES=0`` in its environment, otherwise the scheduler
  itself reruns the task of a dead worker up to 3 times before we see it.
* FMUs: built (if needed) and read on the client, shipped once to every worker in a plugin.
* Runs in flight are limited to twice the cluster's threads, so results come back steadily and
  an interrupted sweep has little in flight. Each finished run is appended to ``runs.csv`` at once.
* A run that fails (FMU error, divergence, timeout) comes back as a row with its status. A worker
  that dies (segfault, abort) is replaced by its nanny; its run is retried once under a new key,
  then recorded as ``worker_died``. A run that does not come back ``kill_grace`` seconds after its
  timeout (stuck inside one FMU call) is recorded as ``timeout`` and its worker is restarted.
  After a run whose FMU returned Error/Fatal (status ``failed``) its worker is restarted too:
  measured here, the next run in a process where a slave raised can segfault. A run killed by
  such a restart we asked for is requeued without counting an attempt.
* A :class:`~wmr_fmu.stop.StopRequest` (Ctrl-C and SIGTERM in ``wmr-fmu sweep``) is polled
  between waits (≤ 0.5 s): nothing more is submitted, runs in flight are cancelled (not recorded:
  ``--resume`` reruns them), runs that finished meanwhile are recorded, the cluster is shut down
  and the summary says ``interrupted``. While the sweep runs no signal raises in the client
  (``polling(force=False)``). Each run in flight stops at its next communication point once its
  worker sees the cancellation (:class:`.worker.RunGuard`). The workers of a local cluster ignore
  SIGINT and SIGTERM (Ctrl-C in a terminal signals the whole process group; the client shuts
  them down).
"""

from __future__ import annotations

import logging
import math
import os
import sys
import threading
import time
import uuid
import zlib
from collections import Counter, deque
from contextlib import ExitStack
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from ..errors import WmrFmuError
from ..scenario import Scenario
from ..stop import StopRequest
from .metrics import METRIC_COLUMNS
from .spec import RunSpec, Sweep
from .store import LEADING_COLUMNS, RunStore
from .worker import (
    LOCAL_WORKER_PRELOAD,
    PLUGIN_NAME,
    START_TOPIC,
    FmuBundle,
    RunOutcome,
    fmu_key,
    run_one,
)

log = logging.getLogger(__name__)

FAILED_STATUSES = ("diverged", "failed", "timeout", "invalid", "error", "worker_died")


@dataclass
class SweepSummary:
    """What a call of :func:`run_sweep` did."""

    out_dir: Path
    total: int
    already_done: int
    ran: int
    statuses: Counter[str] = field(default_factory=Counter)
    wall_time_s: float = 0.0
    run_wall_time_s: float = 0.0  # sum of the runs' own wall times
    workers: int = 0
    #: stopped early by a stop request: ``cancelled`` runs in flight were not recorded
    interrupted: bool = False
    cancelled: int = 0

    @property
    def failed(self) -> int:
        return sum(n for s, n in self.statuses.items() if s != "ok")


def columns_of(sweep: Sweep) -> list[str]:
    return [*LEADING_COLUMNS, *sweep.parameter_columns, *METRIC_COLUMNS]


def _collect_fmus(sweep: Sweep, runs: list[RunSpec]) -> tuple[dict[str, bytes], dict[str, str]]:
    """FMU bytes by bundle key, and instance-fmu text -> key, for every FMU the runs use."""
    from .. import fmubuild
    from ..archive_safety import read_model_description
    from ..master.checks import _fmi3_only, fmu_path_of

    by_text: dict[str, str] = {}
    bundle: dict[str, bytes] = {}
    for run in runs:
        if run.scenario is None:
            continue
        for name, spec in run.scenario.instances.items():
            text = _bundle_text(run.scenario, name)
            if text in by_text:
                continue
            where = f"{sweep.path}: instances.{name}.fmu"
            fmi = run.scenario.fmi_of(name)
            if spec.fmu_is_path:
                path = run.scenario.resolve_fmu_path(spec)
            elif spec.fmu in fmubuild.FMU_NAMES:  # its FMI 3.0 variant if the run asks for it
                path = Path(fmubuild.ensure_built(spec.fmu, **({"fmi": fmi} if fmi != 2 else {})))
            elif _fmi3_only(spec.fmu):  # WmrPlantME: as the master resolves it (FMI 3.0 only)
                path = fmu_path_of(run.scenario, name)
            else:
                raise WmrFmuError(f"{where}: unknown FMU name '{spec.fmu}' (ours: "
                                  f"{', '.join(fmubuild.FMU_NAMES)}; or give a path ending in .fmu)")
            # the checked reader first: the bundle holds the archive in memory (bounded size)
            read_model_description(path, where, verify=True)
            try:
                data = path.read_bytes()
            except OSError as exc:
                raise WmrFmuError(f"{where}: cannot read FMU {path} ({exc.strerror})") from None
            key = fmu_key(path.stem, data)
            bundle[key] = data
            by_text[text] = key
    return bundle, by_text


def _bundle_text(scenario: Scenario, name: str) -> str:
    """The instance's ``fmu`` text, with the FMI version when one of ours by name asks for 3."""
    spec = scenario.instances[name]
    fmi = scenario.fmi_of(name)
    return spec.fmu if spec.fmu_is_path or fmi == 2 else f"{spec.fmu} (FMI {fmi})"


def _with_bundle_names(scenario: Scenario, by_text: dict[str, str]) -> Scenario:
    instances = {n: replace(s, fmu=by_text[_bundle_text(scenario, n)])
                 for n, s in scenario.instances.items()}
    return replace(scenario, instances=instances)


class _StartLog:
    """Start events of runs (key -> (client time, worker address)), filled by the event handler."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.starts: dict[str, tuple[float, str]] = {}

    def __call__(self, event: Any) -> None:
        _, msg = event
        with self.lock:
            self.starts.setdefault(msg["key"], (time.monotonic(), msg["worker"]))

    def get(self, key: str) -> tuple[float, str] | None:
        with self.lock:
            return self.starts.get(key)


def _open_client(stack: ExitStack, workers: int | None, scheduler: str | None) -> Any:
    import dask
    from distributed import Client, LocalCluster

    if scheduler is not None:
        try:
            return stack.enter_context(Client(scheduler, timeout=30))
        except (OSError, TimeoutError, ValueError) as exc:
            raise WmrFmuError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
    n = workers or os.cpu_count() or 1
    stack.enter_context(dask.config.set({
        "distributed.scheduler.allowed-failures": 0,
        "distributed.scheduler.worker-saturation": 1.0,
        "distributed.worker.daemon": False,
    }))
    cluster = stack.enter_context(LocalCluster(
        n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0",
        host="127.0.0.1", silence_logs=logging.ERROR,
        preload=[LOCAL_WORKER_PRELOAD],  # workers ignore SIGINT/SIGTERM (.worker.dask_setup)
    ))
    return stack.enter_context(Client(cluster))


def _unregister_bundle(client: Any) -> None:
    """Drop the FMU bundle from the workers (their teardown deletes the extractions); on a
    long-lived cluster of your own nothing of the sweep stays behind."""
    try:
        client.unregister_worker_plugin(PLUGIN_NAME)
    except Exception as exc:  # the cluster may be going down already
        log.debug("unregistering the FMU bundle: %s", exc)


def _threads(client: Any) -> int:
    info = client.scheduler_info()
    return sum(int(w.get("nthreads", 1)) for w in info.get("workers", {}).values())


def run_sweep(sweep: Sweep, out_dir: Path | str, *, workers: int | None = None,
              scheduler: str | None = None, resume: bool = False, series: bool | None = None,
              progress: bool = True, stop: StopRequest | None = None) -> SweepSummary:
    """Run every missing run of a sweep and append it to ``out_dir/runs.csv``.

    ``stop``, once requested, ends the sweep early and cleanly (``summary.interrupted``).
    """
    stop = stop if stop is not None else StopRequest()
    with stop.polling(force=False):  # a signal only requests the stop, it never raises here
        return _run_sweep(sweep, Path(out_dir), workers, scheduler, resume, series, progress, stop)


def _run_sweep(sweep: Sweep, out: Path, workers: int | None, scheduler: str | None, resume: bool,
               series: bool | None, progress: bool, stop: StopRequest) -> SweepSummary:
    from distributed import wait
    from distributed.scheduler import KilledWorker

    if workers is not None and workers < 1:
        raise WmrFmuError(f"--workers {workers}: must be ≥ 1")
    if workers is not None and scheduler is not None:
        raise WmrFmuError("--workers and --scheduler exclude each other (the cluster has its own)")
    keep_series = sweep.limits.series if series is None else series
    columns = columns_of(sweep)
    meta = {
        "name": sweep.name,
        "sweep_file": str(sweep.path),
        "base_scenario": str(sweep.base_path),
        "description": sweep.description,
        "fingerprint": sweep.fingerprint,
        "seed": sweep.seed,
        "samples": sweep.samples,
        "grid": {k: list(v) for k, v in sweep.grid.items()},
        "size": sweep.size,
        "stop_time": sweep.stop_time if sweep.stop_time is not None
        else float(sweep.base.stop_time),
        "limits": sweep.limits.__dict__,
        "columns": columns,
    }
    store = RunStore(out, columns, meta, resume=resume)
    summary = SweepSummary(out, sweep.size, len(store.done), 0)
    wall0 = time.perf_counter()
    try:
        todo_runs = [sweep.run(i) for i in range(sweep.size) if i not in store.done]
        if not todo_runs:
            return summary
        bundle_bytes, by_text = _collect_fmus(sweep, todo_runs)

        def record(run: RunSpec, outcome: RunOutcome, attempts: int) -> None:
            rec: dict[str, Any] = {
                "index": run.index, "grid_point": run.grid_point, "sample": run.sample,
                "status": outcome.status, "message": outcome.message, "attempts": attempts,
                "worker": outcome.worker, "wall_time_s": outcome.wall_time_s,
                "stepping_wall_time_s": outcome.stepping_wall_time_s,
            }
            rec.update(run.values)
            rec.update(outcome.metrics)
            if outcome.series_csv is not None:
                store.write_series(run.index, zlib.decompress(outcome.series_csv))
            store.append(rec)
            summary.ran += 1
            summary.statuses[outcome.status] += 1
            summary.run_wall_time_s += outcome.wall_time_s

        queue: deque[tuple[RunSpec, int]] = deque()
        for run in todo_runs:
            if run.scenario is None:
                record(run, RunOutcome(run.index, "invalid", run.error,
                                       dict.fromkeys(METRIC_COLUMNS, math.nan), 0.0, ""), 0)
            else:
                queue.append((replace(run, scenario=_with_bundle_names(run.scenario, by_text)), 1))
        if not queue or stop.requested:
            return summary
        with ExitStack() as stack:
            client = _open_client(stack, workers, scheduler)
            client.register_plugin(FmuBundle(bundle_bytes))
            stack.callback(_unregister_bundle, client)
            starts = _StartLog()
            client.subscribe_topic(START_TOPIC, starts)
            token = uuid.uuid4().hex[:8]
            limits = sweep.limits
            hard_limit = limits.timeout + limits.kill_grace
            bar = _progress_bar(len(queue), progress)
            stack.callback(bar.close)
            inflight: dict[Any, tuple[RunSpec, int, str]] = {}
            victims: set[str] = set()  # keys killed by a restart we asked for: not their fault
            restarted: set[str] = set()  # worker addresses we restarted (new processes get new ones)

            def restart(addr: str, but: str) -> None:
                restarted.add(addr)
                for _, _, other in inflight.values():
                    start = starts.get(other)
                    if other != but and start is not None and start[1] == addr:
                        victims.add(other)
                try:
                    client.restart_workers([addr], raise_for_error=False)
                except Exception as exc:  # the worker may already be gone
                    log.warning("restarting %s: %s", addr, exc)

            def finish(run: RunSpec, outcome: RunOutcome, attempts: int) -> None:
                record(run, outcome, attempts)
                bar.update(1)
                bar.set_postfix_str(f"done {summary.ran}, failed {summary.failed}")

            threads, threads_checked = _threads(client), time.monotonic()
            while (queue or inflight) and not stop.requested:
                if time.monotonic() - threads_checked > 2.0:  # workers may join or leave
                    threads, threads_checked = _threads(client), time.monotonic()
                summary.workers = max(summary.workers, threads)
                while queue and len(inflight) < max(2 * threads, 1) and not stop.requested:
                    run, attempt = queue.popleft()
                    key = f"wmr-run-{token}-{run.index}-a{attempt}"
                    fut = client.submit(run_one, run, limits, key, keep_series, key=key,
                                        pure=False, retries=0)
                    inflight[fut] = (run, attempt, key)
                try:
                    done, _ = wait(list(inflight), timeout=0.5, return_when="FIRST_COMPLETED")
                except TimeoutError:
                    done = set()
                for fut in done:
                    run, attempt, key = inflight.pop(fut)
                    if fut.status == "finished":
                        outcome = fut.result()
                        fut.release()  # a result left on a worker that dies would be recomputed
                        if outcome.status == "cancelled":  # stopped by our own cancel: rerun later
                            summary.cancelled += 1
                            continue
                        finish(run, outcome, attempt)
                        if outcome.status == "failed" and outcome.worker and not stop.requested:
                            # an FMU that returned Error/Fatal (a Python exception in a slave) can
                            # leave its process unsafe: the next run there may segfault
                            restart(outcome.worker, key)
                        continue
                    exc = fut.exception() if fut.status == "error" else None
                    fut.release()
                    if stop.requested:  # a worker killed by the same signal: not the run's fault
                        summary.cancelled += 1
                        continue
                    died = fut.status == "cancelled" or isinstance(exc, KilledWorker)
                    if isinstance(exc, KilledWorker):
                        last = getattr(exc.last_worker, "address", exc.last_worker)
                        if last in restarted:  # assigned to it before its start was announced
                            victims.add(key)
                    if died and key in victims:
                        victims.discard(key)
                        queue.appendleft((run, attempt))
                    elif died and attempt < 2:
                        log.warning("run %d: its worker died; retrying once", run.index)
                        queue.appendleft((run, attempt + 1))
                    elif died:
                        start = starts.get(key)
                        finish(run, RunOutcome(
                            run.index, "worker_died",
                            "the worker process died during this run, twice",
                            dict.fromkeys(METRIC_COLUMNS, math.nan), math.nan,
                            start[1] if start else ""), attempt)
                    else:
                        text = str(exc).splitlines()[0] if exc is not None and str(exc) else ""
                        finish(run, RunOutcome(
                            run.index, "error", f"{type(exc).__name__}: {text}",
                            dict.fromkeys(METRIC_COLUMNS, math.nan), math.nan, ""), attempt)
                now = time.monotonic()
                for fut, (run, attempt, key) in list(inflight.items()) if not stop.requested else ():
                    start = starts.get(key)
                    if start is None or now - start[0] <= hard_limit:
                        continue
                    inflight.pop(fut)
                    fut.cancel()
                    addr = start[1]
                    log.warning("run %d: no answer %.0f s after its start; restarting worker %s",
                                run.index, now - start[0], addr)
                    restart(addr, key)
                    finish(run, RunOutcome(
                        run.index, "timeout",
                        f"no answer {now - start[0]:.0f} s after its start (timeout "
                        f"{limits.timeout:g} s + grace {limits.kill_grace:g} s): stuck in an FMU "
                        "call; worker restarted",
                        dict.fromkeys(METRIC_COLUMNS, math.nan), now - start[0], addr), attempt)
            if inflight:  # stopped: what is still running is dropped, --resume reruns it
                summary.cancelled += len(inflight)
                client.cancel(list(inflight))
            client.unsubscribe_topic(START_TOPIC)
    finally:
        summary.interrupted = stop.requested and summary.already_done + summary.ran < summary.total
        store.close()
        summary.wall_time_s = time.perf_counter() - wall0
    return summary


def _progress_bar(total: int, enabled: bool) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, disable=not enabled, unit="run", file=sys.stderr, dynamic_ncols=True,
                bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} [{elapsed}<{remaining}] {postfix}")
