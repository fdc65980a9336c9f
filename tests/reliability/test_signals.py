"""SIGINT (Ctrl-C) and SIGTERM sent for real to ``wmr-fmu run`` and ``wmr-fmu sweep`` processes at
a random but seeded moment while they step.

Before the fix a Ctrl-C raised KeyboardInterrupt inside whichever Python FMU was executing;
pythonfmu reported fmi2Fatal and the run ended ``failed``, blaming an innocent instance (8 of 9
tries here), and SIGTERM killed the process with no ``meta.json``. Now a signal only requests a
stop (:mod:`wmr_fmu.stop`): the run ends at the next communication point with status
``interrupted``, exit 128 + signal number, every row up to there kept (the same bytes as an
uninterrupted run's) and every instance freed. A sweep keeps its finished rows, cancels what is
in flight, shuts its cluster down (no process of it survives) and ``--resume`` completes it with
the rows of an uninterrupted sweep.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import pytest
from sweep_support import SWEEP_BODY, assert_same_rows, upcc_scenario_text, wait_for

from wmr_fmu.sweep.store import read_runs
from wmr_fmu.sweep.worker import _BUNDLE_PREFIX

from .support import child_env, count, run_cli, scenario_on, signal_name, tally

SEED = 20261215
#: run tries: the race that blamed an innocent instance hit 8 of 9 Ctrl-C
RUN_SIGNALS = [signal.SIGINT] * 9 + [signal.SIGTERM] * 3
#: the signal comes this long (uniform, seeded) after initialisation, i.e. while stepping
RUN_DELAY_S = (0.0, 0.6)
#: never reached: the signal ends every run (upcc steps at ≈ 75x real time)
RUN_STOP_TIME = "10000"
OUTPUT_INTERVAL = 0.01


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "wmr_fmu.cli", *args]


def _wait_until(proc: subprocess.Popen, done: Callable[[], bool], what: str,
                timeout: float = 90) -> None:
    end = time.monotonic() + timeout
    while not done():
        if proc.poll() is not None:
            raise AssertionError(f"the process ended ({signal_name(proc.returncode)}) before "
                                 f"{what}:\n{proc.communicate()[1][-3000:]}")
        if time.monotonic() > end:
            proc.kill()
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.01)


@dataclass
class Try:
    signum: signal.Signals
    delay: float
    out: Path
    returncode: int
    stderr: str


def _interrupt_run(scenario: Path, out: Path, signum: signal.Signals, delay: float) -> Try:
    proc = subprocess.Popen(
        _cli("run", str(scenario), "--out", str(out), "--stop-time", RUN_STOP_TIME,
             "--no-plots", "--no-progress"),
        env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    # the recorder's file appears once every instance is initialised: stepping starts
    tmp_csv = out / f".result.csv.{proc.pid}.tmp"
    _wait_until(proc, tmp_csv.exists, "initialisation")
    time.sleep(delay)
    proc.send_signal(signum)
    try:
        _, err = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
    return Try(signum, delay, out, proc.returncode, err)


def _check_run_try(t: Try, reference: list[str]) -> float:
    what = (f"{t.signum.name} {t.delay:.3f} s into stepping: {signal_name(t.returncode)}\n"
            f"{t.stderr[-3000:]}")
    assert t.returncode == 128 + t.signum, what
    assert "Traceback" not in t.stderr, what
    lines = [line for line in t.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith(
        f"wmr-fmu run: interrupted by {t.signum.name}: at t = "), what
    meta = json.loads((t.out / "meta.json").read_text(encoding="utf-8"))
    assert meta["status"] == "interrupted", (what, meta["status"], meta["failure"])
    assert meta["failure"] is None, (what, meta["failure"])
    assert meta["interrupt"] == {"signal": t.signum.name, "signals": 1, "forced": False}, what
    assert all(i["freed"] for i in meta["instances"].values()), (what, meta["instances"])
    # every output point up to the last completed communication point, nothing after it
    rows = (t.out / "result.csv").read_text(encoding="utf-8").splitlines()
    assert meta["rows"] == len(rows) - 1 > 0, what
    until = meta["simulated_until"]
    assert len(rows) - 1 == math.floor(until / OUTPUT_INTERVAL + 1e-9) + 1, (what, until)
    # ... and they are the rows of an uninterrupted run, byte for byte
    assert len(rows) <= len(reference), (what, len(rows), len(reference))
    assert rows == reference[: len(rows)], what
    return until


def test_sigint_and_sigterm_during_a_run_end_it_interrupted_with_every_row(
        built_fmus: dict[str, Path], tmp_path: Path) -> None:
    scenario = scenario_on("upcc", built_fmus, tmp_path / "sc")
    rng = random.Random(SEED)
    plan = [(k, s, rng.uniform(*RUN_DELAY_S)) for k, s in enumerate(RUN_SIGNALS)]
    with ThreadPoolExecutor(max_workers=2) as pool:
        tries = list(pool.map(lambda p: _interrupt_run(scenario, tmp_path / f"try-{p[0]}", p[1],
                                                       p[2]), plan))
    # an uninterrupted run as long as the longest interrupted one, to compare the rows with
    longest = max((json.loads((t.out / "meta.json").read_text())["simulated_until"]
                   for t in tries if (t.out / "meta.json").is_file()), default=1.0)
    ref = run_cli("run", str(scenario), "--out", str(tmp_path / "reference"), "--stop-time",
                  f"{math.ceil(longest) + 1}", "--no-plots", "--no-progress")
    assert ref.returncode == 0, ref.stderr
    reference = (tmp_path / "reference" / "result.csv").read_text(encoding="utf-8").splitlines()
    problems, reached = [], []
    for t in tries:
        try:
            reached.append(_check_run_try(t, reference))
        except AssertionError as exc:
            problems.append(str(exc)[:2000])
            tally("signals: run tries", f"{t.signum.name} not clean")
        else:
            tally("signals: run tries", f"{t.signum.name} interrupted")
    if reached:
        count("signals: run", f"{len(tries)} tries ({RUN_SIGNALS.count(signal.SIGINT)} SIGINT, "
              f"{RUN_SIGNALS.count(signal.SIGTERM)} SIGTERM) {RUN_DELAY_S[0]:g}-{RUN_DELAY_S[1]:g} s "
              f"into stepping: stopped at t = {min(reached):g}-{max(reached):g} s, rows identical to "
              "an uninterrupted run")
    assert not problems, f"{len(problems)} of {len(tries)} tries:\n\n" + "\n\n".join(problems)


def test_a_second_sigint_during_a_hung_fmu_call_forces_the_stop(
        fault_fmus: dict[str, Path], tmp_path: Path) -> None:
    """A hung call never returns to the loop that polls the stop request: the first SIGINT is
    only recorded, a second one raises inside the hung Python FMU, which returns fmi2Fatal; the
    run still ends ``interrupted`` (forced), the hung instance is not freed, the others are."""
    scenario = scenario_on("upcc", fault_fmus, tmp_path / "sc")
    out = tmp_path / "out"
    # the plant hangs in its first doStep (t = 0), right after initialisation
    proc = subprocess.Popen(
        _cli("run", str(scenario), "--out", str(out), "--stop-time", "0.4", "--no-plots",
             "--no-progress", "--set", 'plant.fault_kind="hang"', "--set", "plant.fault_time=0"),
        env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    tmp_csv = out / f".result.csv.{proc.pid}.tmp"
    _wait_until(proc, tmp_csv.exists, "initialisation")
    sent = 0
    while proc.poll() is None and sent < 50:  # two signals must be handled one after the other
        proc.send_signal(signal.SIGINT)
        sent += 1
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(0.25)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, (signal_name(proc.returncode), err[-3000:])
    assert "Traceback" not in err, err
    lines = [line for line in err.splitlines() if line.startswith("wmr-fmu run:")]
    assert len(lines) == 1 and lines[0].startswith("wmr-fmu run: interrupted by SIGINT"), err
    assert "forced" in lines[0] and "plant.fmi2DoStep" in lines[0], lines[0]
    meta = json.loads((out / "meta.json").read_text(encoding="utf-8"))
    assert meta["status"] == "interrupted", meta["status"]
    assert meta["interrupt"]["forced"] is True and meta["interrupt"]["signals"] >= 2, meta
    assert meta["failure"]["instance"] == "plant", meta["failure"]
    assert meta["failure"]["function"] == "fmi2DoStep", meta["failure"]
    # the FMU's runtime reports the interrupted call as fmi2Error (the slave's state may be
    # half-updated); the instance is still freed safely, like every other one
    assert meta["failure"]["status"] == "Error", meta["failure"]
    assert "fmi2DoStep interrupted (" in meta["failure"]["message"], meta
    freed = {n: i["freed"] for n, i in meta["instances"].items()}
    assert all(freed.values()), freed
    rows = (out / "result.csv").read_text(encoding="utf-8").splitlines()
    assert [r.split(",")[0] for r in rows[1:]] == ["0.0"], rows[:3]
    count("signals: hung FMU call", f"SIGINT × {meta['interrupt']['signals']} (one to request, "
          "one to force): interrupted, the hung call returned fmi2Error, every instance freed")


# -- sweeps ---------------------------------------------------------------------------------------

SWEEP_SIGNALS = [("SIGINT", "group"), ("SIGTERM", "pid")]  # Ctrl-C signals the process group


@pytest.fixture(scope="module")
def sweep_files(tmp_path_factory: pytest.TempPathFactory, built_fmus: dict[str, Path]
                ) -> tuple[Path, list[dict]]:
    """A 12-run sweep of 12 s runs and its rows when nothing interrupts it (a run takes
    ≈ 0.1 s: the sweep must not have finished when the signal comes, up to 0.3 s after the
    rows it waits for)."""
    d = tmp_path_factory.mktemp("signals-sweep")
    (d / "base.toml").write_text(upcc_scenario_text(built_fmus, stop_time=12.0), encoding="utf-8")
    (d / "sweep.toml").write_text(SWEEP_BODY.format(
        avskc=built_fmus["AvskcController"], baseline=built_fmus["BaselineController"]
    ).replace("samples = 3", "samples = 6"), encoding="utf-8")
    ref = run_cli("sweep", str(d / "sweep.toml"), "--out", str(d / "reference"), "--workers", "2",
                  "--no-progress")
    assert ref.returncode == 0, ref.stderr
    _, rows = read_runs(d / "reference")
    assert len(rows) == 12 and all(r["status"] == "ok" for r in rows), rows
    return d / "sweep.toml", rows


def _live_in_session(sid: int) -> dict[int, str]:
    """Processes of a session that are still running (zombies are dead: ``init`` reaps them)."""
    ps = subprocess.run(["ps", "-e", "-o", "pid=,sess=,stat=,args="], capture_output=True,
                        text=True, check=True).stdout
    live = {}
    for line in ps.splitlines():
        parts = line.split(None, 3)
        if len(parts) >= 3 and parts[1] == str(sid) and not parts[2].startswith("Z"):
            live[int(parts[0])] = line.strip()
    return live


def _bundles_of(pids: set[int]) -> list[Path]:
    """FMU bundles (``wmr_fmu_sweep_<pid>_*`` in the temporary directory) of these processes."""
    found = []
    for d in Path(tempfile.gettempdir()).glob(f"{_BUNDLE_PREFIX}*_*"):
        pid = d.name[len(_BUNDLE_PREFIX):].split("_", 1)[0]
        if pid.isdigit() and int(pid) in pids:
            found.append(d)
    return found


def _interrupt_sweep(sweep: Path, out: Path, name: str, target: str, wait_rows: int,
                     delay: float, resume: bool) -> int:
    """Start ``wmr-fmu sweep``, signal it once ``wait_rows`` rows exist (plus ``delay``), check
    that it ended cleanly; returns the rows in ``runs.csv``."""
    signum = getattr(signal, name)
    runs_csv = out / "runs.csv"

    def rows_written() -> int:
        return max(0, len(runs_csv.read_text().splitlines()) - 1) if runs_csv.exists() else 0

    proc = subprocess.Popen(
        _cli("sweep", str(sweep), "--out", str(out), "--workers", "2", "--no-progress",
             *(["--resume"] if resume else [])),
        env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True)  # its own session: every process of the sweep is found by ps
    try:
        _wait_until(proc, lambda: rows_written() >= wait_rows, f"{wait_rows} finished runs")
        before = runs_csv.read_text(encoding="utf-8")
        pids = set(_live_in_session(proc.pid))  # the client and its worker processes
        time.sleep(delay)
        (os.killpg if target == "group" else os.kill)(proc.pid, signum)
        _, err = proc.communicate(timeout=90)
        wait_for(lambda: not _live_in_session(proc.pid), 15, "the sweep's processes to end")
    finally:
        if proc.poll() is None or _live_in_session(proc.pid):
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    what = f"{name} to the {target} after {wait_rows} rows: {signal_name(proc.returncode)}\n{err}"
    assert proc.returncode == 128 + signum, what
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith(f"wmr-fmu sweep: interrupted by {name}: "), what
    assert "--resume" in lines[0], what
    # the workers deleted their FMU extractions, although runs were executing when it stopped
    assert not _bundles_of(pids), (what, _bundles_of(pids))
    assert runs_csv.read_text(encoding="utf-8").startswith(before), what  # finished rows kept
    n = rows_written()
    assert wait_rows <= n < 12, what
    _, rows = read_runs(out)
    assert all(r["status"] == "ok" for r in rows), rows  # nothing recorded for what was cut off
    count(f"signals: sweep, {name} to the {target}",
          f"after {n} of 12 runs: exit {proc.returncode}, one line, no process left")
    return n


def test_signals_stop_a_sweep_cleanly_and_resume_completes_it(
        sweep_files: tuple[Path, list[dict]], tmp_path: Path) -> None:
    """Ctrl-C (SIGINT to the process group) stops the sweep, SIGTERM (to the client) stops its
    ``--resume``, a second ``--resume`` completes it: the rows of an uninterrupted sweep."""
    sweep, reference = sweep_files
    rng = random.Random(SEED)
    out = tmp_path / "out"
    n = 0
    for k, (name, target) in enumerate(SWEEP_SIGNALS):
        n = _interrupt_sweep(sweep, out, name, target, n + rng.randint(1, 3),
                             rng.uniform(0.0, 0.3), resume=k > 0)
        tally("signals: sweeps stopped", f"{name} to the {target}")
    before = (out / "runs.csv").read_text(encoding="utf-8")
    resumed = run_cli("sweep", str(sweep), "--out", str(out), "--workers", "2", "--resume",
                      "--no-progress")
    assert resumed.returncode == 0, resumed.stderr
    assert f"{n} already done, ran {12 - n} " in resumed.stdout, resumed.stdout
    assert (out / "runs.csv").read_text(encoding="utf-8").startswith(before)
    _, rows = read_runs(out)
    assert [r["index"] for r in rows] == list(range(12))
    assert_same_rows(rows, reference)
    count("signals: sweep resumed", f"--resume ran the last {12 - n} of 12 runs: rows identical "
          "to an uninterrupted sweep")
