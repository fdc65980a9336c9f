"""The ``result.csv`` writer process (:mod:`wmr_fmu.master.csv_writer`) through the real command line.

A run's rows go to a writer process that formats and writes them while the run steps. Each test
compares with the same run written in one process (``WMR_FMU_CSV_WRITER=0``) byte for byte, and
checks that no writer process is left afterwards (found by a marker in its environment, which it
inherits from the run): the same bytes; a writer killed at its first or sixth batch of rows (the
test hook ``WMR_FMU_CSV_WRITER_FAULT=kill:N``: SIGKILL halfway through writing) — the run names it
in one warning and writes the rest itself; SIGINT and SIGTERM sent to the writer itself are
ignored, the run's own SIGINT stops the run with the rows of an uninterrupted one; the step-timeout
watchdog (``os._exit``) ends the writer before it ends the process; a full disk in the writer is
the run's error; the writer of a SIGKILLed run exits. The writer is forced on
(``WMR_FMU_CSV_WRITER=1``: by default it runs only where a core is free). Signals to the run:
``test_signals.py``.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

from .support import REPO, child_env, count, run_cli, scenario_on
from .test_output_faults import assert_one_line, run_with, small_disk, temp_files

UPCC = REPO / "scenarios" / "upcc.toml"
MARK = "WMR_TEST_WRITER_MARK"
RUN = ("--no-plots", "--no-progress")


def _writers(mark: str) -> list[int]:
    """Live writer processes started by runs with this marker."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            environ = (entry / "environ").read_bytes()
            cmdline = (entry / "cmdline").read_bytes()
        except OSError:
            continue
        if f"{MARK}={mark}".encode() in environ.split(b"\0") and b"csv_writer.py" in cmdline:
            found.append(int(entry.name))
    return found


def _env(**extra: str) -> tuple[str, dict[str, str]]:
    """A marker, and the writer forced on (by default it runs only where a core is free)."""
    mark = uuid.uuid4().hex
    return mark, {MARK: mark, "WMR_FMU_CSV_WRITER": "1", **extra}


def _temp_files(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".tmp"))


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> bytes:
    """upcc's 20 s result.csv written in one process (no writer)."""
    out = tmp_path_factory.mktemp("one_process")
    run = run_cli("run", str(UPCC), "--out", str(out), *RUN, env={"WMR_FMU_CSV_WRITER": "0"})
    assert run.returncode == 0, run.stderr[-3000:]
    return (out / "result.csv").read_bytes()


def test_writer_writes_the_same_bytes(tmp_path: Path, reference: bytes) -> None:
    mark, env = _env()
    for stop in ("20", "0.5"):  # 2001 rows through the writer; 51 (done before it is ready?)
        out = tmp_path / stop
        run = run_cli("run", str(UPCC), "--out", str(out), "--stop-time", stop, *RUN, env=env)
        assert run.returncode == 0 and run.stderr == "", run.stderr[-3000:]
        data = (out / "result.csv").read_bytes()
        assert data == reference[: len(data)] and data.count(b"\n") == int(float(stop) * 100) + 2
        meta = json.loads((out / "meta.json").read_text(encoding="utf-8"))
        assert meta["result_csv"]["bytes"] == len(data) and meta["warnings"] == []
        assert _temp_files(out) == []
    assert len(data) < len(reference)
    assert _writers(mark) == []


@pytest.mark.parametrize("batch", [0, 5])
def test_killed_writer_is_named_and_the_run_writes_the_rest(tmp_path: Path, reference: bytes,
                                                            batch: int) -> None:
    mark, env = _env(WMR_FMU_CSV_WRITER_FAULT=f"kill:{batch}")
    out = tmp_path / "out"
    run = run_cli("run", str(UPCC), "--out", str(out), *RUN, env=env)
    assert run.returncode == 0, run.stderr[-3000:]
    lines = run.stderr.splitlines()
    assert len(lines) == 1 and "WARNING" in lines[0], run.stderr[-3000:]
    assert f"{out / 'result.csv'}: the writer process (pid " in lines[0]
    assert "was killed by SIGKILL; the run writes the file itself from row " in lines[0]
    assert (out / "result.csv").read_bytes() == reference
    meta = json.loads((out / "meta.json").read_text(encoding="utf-8"))
    assert meta["status"] == "ok" and meta["rows"] == 2001
    assert len(meta["warnings"]) == 1 and "writer process" in meta["warnings"][0]
    assert meta["result_csv"]["bytes"] == len(reference)
    assert _temp_files(out) == [] and _writers(mark) == []
    count(f"writer killed at batch {batch}", lines[0].split("; ", 1)[1])


def _wait(proc: subprocess.Popen, done, what: str, timeout: float = 90) -> None:
    end = time.monotonic() + timeout
    while not done():
        assert proc.poll() is None, f"the run ended before {what}: {proc.communicate()[1][-3000:]}"
        if time.monotonic() > end:
            proc.kill()
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.01)


def test_writer_ignores_signals_and_the_run_stops_with_every_row(tmp_path: Path,
                                                                   reference: bytes) -> None:
    mark, env = _env()
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "wmr_fmu.cli", "run", str(UPCC), "--out", str(out),
         "--stop-time", "10000", *RUN], env={**child_env(), **env},
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    tmp_csv = out / f".result.csv.{proc.pid}.tmp"
    try:
        _wait(proc, lambda: len(_writers(mark)) == 1, "the writer started")
        (writer,) = _writers(mark)
        header = reference.index(b"\n") + 1
        _wait(proc, lambda: tmp_csv.exists() and tmp_csv.stat().st_size > header + 1000,
              "rows written by the writer")
        os.kill(writer, signal.SIGINT)  # meant for the run, not the writer: ignored
        os.kill(writer, signal.SIGTERM)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 130, err[-3000:]
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("wmr-fmu run: interrupted by SIGINT"), err
    meta = json.loads((out / "meta.json").read_text(encoding="utf-8"))
    assert meta["status"] == "interrupted" and meta["warnings"] == []
    data = (out / "result.csv").read_bytes()
    assert meta["rows"] == data.count(b"\n") - 1 > 0
    assert data == reference[: len(data)]  # (stopped within 20 s: a prefix of the 20 s run)
    assert _temp_files(out) == [] and _writers(mark) == []


def test_step_timeout_ends_the_writer_with_the_rows_written(tmp_path: Path,
                                                            fault_fmus: dict[str, Path]) -> None:
    """The watchdog's ``os._exit``: the writer is asked to finish first, so the file holds the
    rows of the same timed-out run written in one process and no writer survives."""
    scenario = scenario_on("upcc", fault_fmus, tmp_path / "sc")
    hang = ("--set", 'plant.fault_kind="hang"', "--set", "plant.fault_time=3")
    files = {}
    for writer in ("1", "0"):
        mark, env = _env(WMR_FMU_CSV_WRITER=writer)
        out = tmp_path / writer
        run = run_cli("run", str(scenario), "--out", str(out), "--step-timeout", "1", *RUN, *hang,
                      env=env)
        assert run.returncode == 3, run.stderr[-3000:]
        meta = json.loads((out / "meta.json").read_text(encoding="utf-8"))
        assert meta["status"] == "timeout" and meta["rows"] > 200, meta["rows"]
        files[writer] = (out / "result.csv").read_bytes()
        assert meta["result_csv"]["bytes"] == len(files[writer])
        assert _temp_files(out) == [] and _writers(mark) == []
    assert files["1"] == files["0"]


def test_full_disk_in_the_writer_is_the_runs_error(tmp_path: Path,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    """The writer's failed write (a real 200 kB tmpfs, else RLIMIT_FSIZE) is reported by the run
    as its own: one line naming result.csv, exit 2, no temporary file, meta.json written, and the
    writer is gone."""
    mark, env = _env()
    for key, value in env.items():
        monkeypatch.setenv(key, value)  # (run_with passes this process's environment on)
    out = tmp_path / "disk"
    with small_disk(out) as preexec:
        run = run_with(preexec, "run", str(UPCC), "--out", str(out), *RUN)
        line = assert_one_line(run)
        assert str(out / "result.csv") in line and "cannot write" in line, line
        assert temp_files(out) == [] and not (out / "result.csv").exists()
        meta = json.loads((out / "meta.json").read_text(encoding="utf-8"))
    assert meta["status"] == "error" and meta["rows"] == 0 and meta["result_csv"] is None
    assert meta["failure"]["phase"] == "step" and meta["warnings"] == []
    assert _writers(mark) == []
    count("full disk in the writer process", f"exit 2, one line, no temp file, meta.json written, "
          f"stopped at t = {meta['simulated_until']} s")


def test_writer_of_a_killed_run_exits(tmp_path: Path) -> None:
    """SIGKILL to the run (no clean-up possible): its writer sees its input close and exits, no
    orphan is left (the temporary file stays, named after the run, as without a writer)."""
    mark, env = _env()
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "wmr_fmu.cli", "run", str(UPCC), "--out", str(out),
         "--stop-time", "10000", *RUN], env={**child_env(), **env},
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        _wait(proc, lambda: len(_writers(mark)) == 1, "the writer started")
        tmp_csv = out / f".result.csv.{proc.pid}.tmp"
        _wait(proc, lambda: tmp_csv.exists() and tmp_csv.stat().st_size > 10_000,
              "rows written by the writer")
    finally:
        proc.kill()
        proc.wait()
    end = time.monotonic() + 60  # (a wait for the writer to go, not a timed assertion)
    while _writers(mark) and time.monotonic() < end:
        time.sleep(0.05)
    assert _writers(mark) == []
    assert tmp_csv.exists() and not (out / "result.csv").exists()
