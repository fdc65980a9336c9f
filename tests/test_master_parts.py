"""The master's parts (issue 13): coupling schemes, observers, stop requests with a reason, sweep
metrics in memory, and one set of checks for ``run`` and export."""

from __future__ import annotations

import hashlib
import json
import math
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from interop_support import load, resolver

from wmr_fmu.master import Master, MemoryRecorder, Observer, SimulationFailedError, load_system
from wmr_fmu.master.coupling import KEEP, READ, STEP, WRITE, CouplingScheme, PointActions
from wmr_fmu.scenario import Scenario
from wmr_fmu.stop import RunStoppedError
from wmr_fmu.sweep.metrics import bounds_hit, run_metrics
from wmr_fmu.sweep.worker import RunGuard

#: result.csv of upcc (1 s) and tlc (0.1 s) under every scheme, recorded on commit 3913054 (the
#: master before it was split into parts); tlc's settings of then are tlc-phi-b-1e8 now (issue 15)
RECORDED = json.loads((Path(__file__).parent / "data" / "coupling_results.json")
                      .read_text(encoding="utf-8"))


def variant(key: str) -> Scenario:
    name, kind = key.split("/")
    sc = load(name, RECORDED[key]["stop_time"])
    names = tuple(sc.instances)
    return {"jacobi": replace(sc, coupling="jacobi"), "derived": sc,
            "ordered": replace(sc, order=names),
            "ordered-reversed": replace(sc, order=names[::-1])}[kind]


def run(master: Master) -> dict:
    try:
        return master.run().meta
    except (SimulationFailedError, RunStoppedError) as exc:
        return exc.meta


@pytest.mark.parametrize("key", sorted(RECORDED))
def test_every_coupling_scheme_gives_the_recorded_result(key: str, built_fmus: dict[str, Path],
                                                         tmp_path: Path) -> None:
    expected = RECORDED[key]
    meta = run(Master(load_system(variant(key), resolver(built_fmus)), tmp_path, progress=False))
    data = (tmp_path / "result.csv").read_bytes()
    assert hashlib.sha256(data).hexdigest() == expected["sha256"], key
    assert meta["rows"] == expected["rows"] and meta["status"] == expected["status"]
    assert meta["coupling_mode"] == expected["coupling_mode"]
    assert meta["simulated_until"] == expected["simulated_until"]
    assert {n: i["steps_done"] for n, i in meta["instances"].items()} == expected["steps_done"]
    failure = meta["failure"] and {k: meta["failure"][k]
                                   for k in ("instance", "function", "status", "time")}
    assert failure == expected["failure"]


class ReversedJacobi(CouplingScheme):
    """A scheme from outside the package: Jacobi handled in reversed order (in a Jacobi step no
    instance sees another's new outputs, so the order cannot change a digit)."""

    mode = "reversed-jacobi"

    def __init__(self, names: Sequence[str], edges: Sequence, feedthrough: dict) -> None:
        super().__init__(names, edges, feedthrough)
        self.order = self.names[::-1]

    def point(self, due: Sequence[int], keep: frozenset[int], last: bool) -> PointActions:
        gather = tuple((READ, i) for i in due) + tuple((KEEP, i) for i in due if i in keep)
        if last:
            return PointActions(gather, ())
        return PointActions(gather, tuple((WRITE, i) for i in due) + tuple((STEP, i) for i in due))


def test_a_fourth_scheme_runs_through_the_unchanged_runner(built_fmus: dict[str, Path],
                                                           tmp_path: Path) -> None:
    system = load_system(variant("upcc/jacobi"), resolver(built_fmus))
    system.scheme = ReversedJacobi(list(system.scenario.instances), system.edges,
                                   system.feedthrough)
    meta = Master(system, tmp_path, progress=False).run().meta
    assert meta["coupling_mode"] == "reversed-jacobi"
    assert meta["order"] == list(system.scenario.instances)[::-1]
    data = (tmp_path / "result.csv").read_bytes()
    assert hashlib.sha256(data).hexdigest() == RECORDED["upcc/jacobi"]["sha256"]


# -- sweep metrics in memory --------------------------------------------------------------------


def csv_series(path: Path) -> dict[str, np.ndarray]:
    """The series as the sweep read it back from result.csv before (header, then loadtxt)."""
    with open(path, encoding="utf-8") as f:
        header = [h.strip('"') for h in f.readline().rstrip("\n").split(",")]
        has_rows = bool(f.readline().strip())
    if not has_rows:
        return {h: np.empty(0) for h in header}
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {h: data[:, i] for i, h in enumerate(header)}


def same(a: object, b: object) -> bool:
    return a == b or (isinstance(a, float) and isinstance(b, float)
                      and math.isnan(a) and math.isnan(b))


@pytest.mark.parametrize(("key", "window"), [("upcc/derived", 0.3), ("tlc-phi-b-1e8/derived", 0.02),
                                             ("tlc-phi-b-1e8/jacobi", 0.02)])
def test_metrics_in_memory_are_those_from_the_csv(key: str, window: float,
                                                  built_fmus: dict[str, Path],
                                                  tmp_path: Path) -> None:
    """The sweep's metrics from the in-memory rows are the numbers the CSV read back gave, and
    the series it keeps (``--series``) is the run's result.csv byte for byte (tlc/jacobi: a run
    that fails after one row)."""
    sc = variant(key)
    memory = MemoryRecorder(chunk_rows=16)  # several chunks
    run(Master(load_system(sc, resolver(built_fmus)), tmp_path, progress=False,
               observers=[memory]))
    csv_path = tmp_path / "result.csv"
    assert memory.csv_bytes() == csv_path.read_bytes()
    series, from_csv = memory.series(), csv_series(csv_path)
    assert list(series) == list(from_csv)
    kw = {"window": window, "settle_threshold": 1.0}
    m_mem = run_metrics(series, "controller", "camera", **kw)
    m_csv = run_metrics(from_csv, "controller", "camera", **kw)
    params = sc.instances["controller"].parameters
    m_mem["bounds_hit"] = bounds_hit(series, "controller", params)
    m_csv["bounds_hit"] = bounds_hit(from_csv, "controller", params)
    assert m_mem.keys() == m_csv.keys()
    assert all(same(m_mem[k], m_csv[k]) for k in m_mem), (m_mem, m_csv)
    assert not math.isnan(m_mem["final_error_px"])


# -- observers and stop requests ----------------------------------------------------------------


class StopAt(Observer):
    name = "test observer"

    def __init__(self, at: float) -> None:
        self.at = at

    def run_started(self, run: Master) -> None:
        self.run = run

    def step_finished(self, t: float) -> None:
        if t >= self.at:
            self.run.stop.request(reason=f"t reached {self.at:g} s", by=self.name)


def assert_all_terminated_and_freed(master: Master, meta: dict) -> None:
    assert all(i["freed"] for i in meta["instances"].values()), meta["instances"]
    for inst in master.instances.values():  # terminated: healthy and initialised when released
        assert inst.failed_status is None and not inst.dead and inst.initialized


def test_an_observer_stops_the_run_with_its_own_reason(built_fmus: dict[str, Path],
                                                       tmp_path: Path) -> None:
    master = Master(load_system(load("upcc", "2"), resolver(built_fmus)), tmp_path,
                    progress=False, observers=[StopAt(0.5)])
    with pytest.raises(RunStoppedError) as info:
        master.run()
    assert info.value.reason == "t reached 0.5 s" and info.value.by == "test observer"
    assert "stopped by the test observer: t reached 0.5 s (at t = 0.5 s" in str(info.value)
    meta = json.loads((tmp_path / "meta.json").read_text(encoding="utf-8"))
    assert meta["status"] == "stopped" and meta["failure"] is None
    assert meta["stop"] == {"by": "test observer", "reason": "t reached 0.5 s", "time": 0.5,
                            "phase": "step"}
    assert meta["simulated_until"] == 0.5 and meta["rows"] == 51  # rows 0 … 0.5 s
    assert_all_terminated_and_freed(master, meta)


def test_the_sweep_guard_stops_a_diverging_run_without_blaming_the_controller(
        built_fmus: dict[str, Path], tmp_path: Path) -> None:
    """Before: the guard made the controller's fmi2GetReal return a fake Error, so the run was
    ``failed``, meta.json blamed the controller and its fmi2Terminate was skipped."""
    guard = RunGuard(time.perf_counter() + 300.0, 300.0, "controller", 40.0)
    master = Master(load_system(load("upcc", "1"), resolver(built_fmus)), tmp_path,
                    progress=False, observers=[guard])
    with pytest.raises(RunStoppedError) as info:
        master.run()
    assert info.value.by == RunGuard.DIVERGENCE
    assert "exceeds the divergence bound 40 px at t = 0 s" in info.value.reason
    meta = json.loads((tmp_path / "meta.json").read_text(encoding="utf-8"))
    assert meta["status"] == "stopped" and meta["failure"] is None
    assert meta["stop"]["reason"] == info.value.reason
    assert_all_terminated_and_freed(master, meta)


# -- one set of checks for run and export -------------------------------------------------------


@pytest.mark.parametrize("command", ["export-ssp", "export-osp"])
def test_export_refuses_what_run_refuses(command: str, built_fmus: dict[str, Path],
                                         tmp_path: Path) -> None:
    """A unit mismatch (plant.theta [rad] → camera.x_p [m]): ``run`` refused it, the exports
    wrote it (they checked names and causality only)."""
    text = (Path(__file__).parents[1] / "scenarios" / "upcc.toml").read_text(encoding="utf-8")
    assert '"plant.x_p -> camera.x_p"' in text
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace('"plant.x_p -> camera.x_p"', '"plant.theta -> camera.x_p"'),
                   encoding="utf-8")
    target = tmp_path / ("bad.ssp" if command == "export-ssp" else "osp")
    for cmd in (["run", str(bad), "--out", str(tmp_path / "run"), "--no-plots"],
                [command, str(bad), "-o", str(target)]):
        proc = subprocess.run([sys.executable, "-m", "wmr_fmu.cli", *cmd], capture_output=True,
                              text=True, timeout=120)
        assert proc.returncode == 2, (cmd, proc.stdout, proc.stderr)
        assert proc.stderr.count("\n") == 1, proc.stderr
        assert "unit mismatch: 'plant.theta' is [rad], 'camera.x_p' is [m]" in proc.stderr
    assert not target.exists() and not (tmp_path / "run").exists()
