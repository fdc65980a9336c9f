"""Sweeps on real Dask clusters: a LocalCluster of 2 worker processes, a scheduler and a worker
started as separate processes on loopback, failures (raise, hang, a worker that dies), resume after
a kill, and reproducibility from the master seed."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from sweep_support import (
    SWEEP_BODY,
    assert_same_rows,
    build_faults_fmu,
    upcc_scenario_text,
    wait_for,
)

from wmr_fmu.sweep import load_sweep, read_runs, run_sweep

VENV_BIN = Path(sys.executable).parent


@pytest.fixture(scope="module")
def local_result(tmp_path_factory: pytest.TempPathFactory, built_fmus: dict[str, Path]
                 ) -> tuple[Path, list[dict]]:
    d = tmp_path_factory.mktemp("local")
    (d / "base.toml").write_text(upcc_scenario_text(built_fmus, stop_time=1.0), encoding="utf-8")
    (d / "sweep.toml").write_text(SWEEP_BODY.format(
        avskc=built_fmus["AvskcController"], baseline=built_fmus["BaselineController"]),
        encoding="utf-8")
    sweep = load_sweep(d / "sweep.toml")
    summary = run_sweep(sweep, d / "out", workers=2, progress=False, series=True)
    assert summary.ran == 6 and summary.statuses["ok"] == 6, summary
    assert summary.workers == 2
    _, rows = read_runs(d / "out")
    return d, rows


def test_local_cluster_of_two_processes_runs_every_run_once(local_result) -> None:
    d, rows = local_result
    assert [r["index"] for r in rows] == list(range(6))
    assert all(r["status"] == "ok" and r["attempts"] == 1 for r in rows)
    assert len({r["worker"] for r in rows}) == 2  # both worker processes did runs
    for r in rows:
        assert 0.0 < r["final_error_px"] < r["max_error_px"]
        assert r["simulated_until_s"] == pytest.approx(1.0)
        assert r["metrics_window_s"] == pytest.approx(0.5)  # a 1 s run: its last half
    # paired draws: AVSKC (grid point 0) and baseline (1) share each sample's initial errors
    for k in range(3):
        a, b = rows[k], rows[k + 3]
        assert a["estimates.factors_a_4"] == b["estimates.factors_a_4"]
        assert a["controller.fmu"] != b["controller.fmu"]
        # the baseline never adapts; a frozen {0} box never counts as an active bound
        assert not b["projection_active"]
        if a["bounds_hit"] > 0:
            assert a["projection_active"]
    # per-run time series on request: every output of every instance, up to the stop time
    series = sorted((d / "out" / "series").glob("run-*.csv"))
    assert [p.name for p in series] == [f"run-{i:06d}.csv" for i in range(6)]
    lines = series[0].read_text().splitlines()
    assert len(lines) == 102 and '"plant.x_b"' in lines[0] and '"controller.phi_b_5"' in lines[0]
    meta = json.loads((d / "out" / "sweep.json").read_text())
    assert meta["size"] == 6 and meta["seed"] == 424242


def test_sweep_report_writes_plots_and_tables(local_result) -> None:
    from wmr_fmu.cli import main

    d, _ = local_result
    assert main(["sweep-report", str(d / "out")]) == 0
    report = d / "out" / "report"
    for name in ("settling_time.png", "final_error.png", "summary.md", "worst_runs.md",
                 "error_vs_estimates_factors_a.png", "error_vs_camera_noise_seed.png"):
        assert (report / name).stat().st_size > 0, name
    summary = (report / "summary.md").read_text()
    assert summary.count("| fmu=") == 2
    worst = (report / "worst_runs.md").read_text()
    assert worst.count("| ok |") == 6


def test_scheduler_and_worker_processes_on_loopback_same_rows(tmp_path: Path, local_result
                                                               ) -> None:
    """`dask scheduler` + `dask worker` as separate processes; the same sweep gives the same rows
    as on the local cluster (reproducible from the master seed)."""
    d, local_rows = local_result
    env = {**os.environ, "DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": "0"}
    sched_file = tmp_path / "scheduler.json"
    procs: list[subprocess.Popen] = []
    try:
        procs.append(subprocess.Popen(
            [str(VENV_BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", "0",
             "--no-dashboard", "--scheduler-file", str(sched_file)],
            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        wait_for(sched_file.exists, 30, "the scheduler file")
        address = json.loads(sched_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        procs.append(subprocess.Popen(
            [str(VENV_BIN / "dask"), "worker", address, "--host", "127.0.0.1", "--nworkers", "1",
             "--nthreads", "1", "--no-dashboard"],
            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        from wmr_fmu.cli import main

        out = tmp_path / "remote"
        assert main(["sweep", str(d / "sweep.toml"), "--out", str(out), "--scheduler", address,
                     "--no-progress"]) == 0
        _, rows = read_runs(out)
        assert_same_rows(rows, local_rows)
        assert len({r["worker"] for r in rows}) == 1
    finally:
        for p in reversed(procs):
            p.send_signal(signal.SIGINT)
        for p in reversed(procs):
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def test_resume_after_a_kill_loses_nothing_and_repeats_nothing(tmp_path: Path,
                                                               built_fmus: dict[str, Path],
                                                               local_result) -> None:
    d, local_rows = local_result
    sweep_path = tmp_path / "sweep.toml"
    (tmp_path / "base.toml").write_text(upcc_scenario_text(built_fmus, stop_time=1.0),
                                        encoding="utf-8")
    sweep_path.write_text((d / "sweep.toml").read_text().replace("samples = 3", "samples = 6"),
                          encoding="utf-8")
    out = tmp_path / "out"
    runs_csv = out / "runs.csv"

    def rows_written() -> int:
        return max(0, len(runs_csv.read_text().splitlines()) - 1) if runs_csv.exists() else 0

    proc = subprocess.Popen(
        [str(VENV_BIN / "wmr-fmu"), "sweep", str(sweep_path), "--out", str(out), "--workers", "2",
         "--no-progress"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        wait_for(lambda: rows_written() >= 3, 90, "3 finished runs")
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the client and its cluster, mid-sweep
        proc.wait()
    before = runs_csv.read_text()
    n_before = rows_written()
    assert 3 <= n_before < 12
    summary = run_sweep(load_sweep(sweep_path), out, workers=2, resume=True, progress=False)
    assert summary.already_done == n_before
    assert summary.ran == 12 - n_before  # repeats nothing
    after = runs_csv.read_text()
    assert after.startswith(before.rstrip("\n").rsplit("\n", 1)[0])  # loses nothing
    _, rows = read_runs(out)
    assert sorted(r["index"] for r in rows) == list(range(12))
    # samples 0-2 of each variant are the runs of the 3-sample sweep (same seed, same index map)
    by_variant = {(r["grid_point"], r["sample"]): r for r in rows}
    twins = [{**by_variant[(r["grid_point"], r["sample"])], "index": r["index"]}
             for r in local_rows]
    assert_same_rows(twins, local_rows)


def test_failures_are_recorded_and_the_sweep_goes_on(tmp_path: Path,
                                                     built_fmus: dict[str, Path]) -> None:
    """A run that raises in an FMU, one that hangs inside fmi2DoStep and one whose worker process
    dies once: recorded (failed / timeout) or retried (ok, 2 attempts) while the others complete."""
    faults = build_faults_fmu(tmp_path / "faults")
    marker = tmp_path / "crashed-once"
    extra = f'''
[instances.faults]
fmu = "{faults}"
step = 0.01
[instances.faults.parameters]
marker = "{marker}"
at = 0.2
'''
    (tmp_path / "base.toml").write_text(upcc_scenario_text(built_fmus, stop_time=1.0,
                                                           extra=extra), encoding="utf-8")
    (tmp_path / "sweep.toml").write_text('''
base = "base.toml"
samples = 1
seed = 5
[grid]
"faults.mode" = ["crash_once", "none", "raise", "hang", "none"]
[run]
timeout = 4.0
kill_grace = 1.0
''', encoding="utf-8")
    t0 = time.monotonic()
    summary = run_sweep(load_sweep(tmp_path / "sweep.toml"), tmp_path / "out", workers=2,
                        progress=False)
    elapsed = time.monotonic() - t0
    _, rows = read_runs(tmp_path / "out")
    status = {r["faults.mode"] + str(r["index"]): r for r in rows}
    assert [r["index"] for r in rows] == list(range(5))
    assert status["none1"]["status"] == "ok" and status["none4"]["status"] == "ok"
    raised = status["raise2"]
    assert raised["status"] == "failed"
    assert "deliberate failure" in raised["message"] or "faults" in raised["message"]
    assert raised["simulated_until_s"] == pytest.approx(0.2, abs=0.011)
    hung = status["hang3"]
    assert hung["status"] == "timeout" and "worker restarted" in hung["message"]
    # first in the grid, so its crash cannot coincide with a worker restart we asked for (after
    # the raise run), which would requeue it without counting an attempt
    crashed = status["crash_once0"]
    assert crashed["status"] == "ok" and crashed["attempts"] == 2
    assert marker.exists()
    assert summary.statuses == {"ok": 3, "failed": 1, "timeout": 1}
    assert elapsed < 60
