"""Fault injection: every FMU × every fault, each co-simulated by the real command line in its own
process; and the same faults in a Dask sweep, where they fail only their own run.

For each case the host process must exit normally (exit status 2, or 3 for the watchdog's
timeout; never a signal), print exactly one ``wmr-fmu run: error:`` line and no traceback,
``result.csv`` must hold every output point before the fault (and nothing after it) with finite
values, and ``meta.json`` must name the instance, the time, the status and the FMU's message and
say which instances were freed.
"""

from __future__ import annotations

import csv
import json
import math
from concurrent.futures import ThreadPoolExecutor
from fractions import Fraction
from pathlib import Path

import pytest

from wmr_fmu.fmu_faults import FAULT_KINDS
from wmr_fmu.fmubuild import FMU_NAMES

from .support import HOST_SCENARIO, CliRun, count, run_cli, scenario_on, signal_name, tally

FAULT_TIME = Fraction(1, 5)  # 0.2 s: a communication point of every instance
STOP_TIME = "0.4"
OUTPUT_INTERVAL = Fraction(1, 100)
STEP_TIMEOUT = "1.5"
#: feed-through controllers and the camera compute their outputs lazily when read: a NaN made
#: by the step at t is refused by the fmi2GetReal at the next point (all of them at 10 ms here)
LAZY = {"AvskcController", "BaselineController", "AvsdcController", "CameraSensor"}
CONTROLLER_STEP = Fraction(1, 100)

EXPECTED_STATUS = {"error": "Error", "discard": "Discard", "raise": "Error", "fatal": "Fatal",
                   "nan": "Error", "hang": "Timeout"}
EXPECTED_MESSAGE = {"error": "injected fault 'error'", "discard": "injected fault 'discard'",
                    "raise": "RuntimeError: injected fault 'raise'",
                    "fatal": "injected fault 'fatal'", "nan": "non-finite output",
                    "hang": "did not return within the step timeout"}


def _run_case(fmus: dict[str, Path], root: Path, fmu: str, kind: str) -> tuple[Path, CliRun]:
    scenario_name, instance = HOST_SCENARIO[fmu]
    # one folder per case: cases run in parallel threads, and a shared file is rewritten by each
    scenario = scenario_on(scenario_name, fmus, root / "scenarios" / f"{fmu}-{kind}")
    out = root / f"{fmu}-{kind}"
    args = ["run", str(scenario), "--out", str(out), "--stop-time", STOP_TIME, "--no-plots",
            "--no-progress", "--set", f'{instance}.fault_kind="{kind}"',
            "--set", f"{instance}.fault_time={float(FAULT_TIME)}"]
    if kind == "hang":
        args += ["--step-timeout", STEP_TIMEOUT]
    return out, run_cli(*args, timeout=120)


def _rows(path: Path) -> tuple[list[str], list[list[float]]]:
    with open(path, encoding="utf-8", newline="") as f:
        reader = csv.reader(f)
        header = next(reader)
        return header, [[float(x) for x in row] for row in reader]


def _check_case(fmu: str, kind: str, out: Path, run: CliRun) -> None:
    _, instance = HOST_SCENARIO[fmu]
    what = f"{fmu} × {kind}: {signal_name(run.returncode)}\n{run.stderr[-3000:]}"
    assert not run.signalled, what
    assert run.returncode == (3 if kind == "hang" else 2), what
    assert "Traceback" not in run.stderr, what
    assert len(run.error_lines()) == 1, what
    assert instance in run.error_lines()[0], what

    meta = json.loads((out / "meta.json").read_text(encoding="utf-8"))
    failure = meta["failure"]
    assert meta["status"] == ("timeout" if kind == "hang" else "failed"), meta
    assert failure["instance"] == instance, failure
    assert failure["status"] == EXPECTED_STATUS[kind], failure
    assert EXPECTED_MESSAGE[kind] in failure["message"], failure
    t_fail = FAULT_TIME + (CONTROLLER_STEP if kind == "nan" and fmu in LAZY else 0)
    assert failure["time"] == float(t_fail), failure
    assert failure["function"] == ("fmi2GetReal" if kind == "nan" and fmu in LAZY
                                   else "fmi2DoStep"), failure

    freed = {name: info["freed"] for name, info in meta["instances"].items()}
    if kind == "hang":  # ended by the watchdog while one instance is executing: none freed
        assert not any(freed.values()), freed
    elif kind == "fatal":  # pythonfmu destroyed it; freeing it again would corrupt the heap
        assert freed == {n: n != instance for n in freed}, freed
    else:
        assert all(freed.values()), freed

    header, rows = _rows(out / "result.csv")
    assert header[0] == "time"
    # every output point before the fault; the row of the failing point itself holds the values
    # known there (written by the master); a hung point has no row
    last = t_fail if kind != "hang" else t_fail - OUTPUT_INTERVAL
    expected = [float(k * OUTPUT_INTERVAL) for k in range(int(last / OUTPUT_INTERVAL) + 1)]
    assert [r[0] for r in rows] == expected, (fmu, kind, rows[-1][0] if rows else None)
    assert all(math.isfinite(v) for r in rows for v in r), (fmu, kind)
    assert meta["rows"] == len(rows)


def test_every_fmu_times_every_fault_stops_cleanly(fault_fmus: dict[str, Path],
                                                   tmp_path: Path) -> None:
    cases = [(fmu, kind) for fmu in FMU_NAMES for kind in FAULT_KINDS]
    with ThreadPoolExecutor(max_workers=2) as pool:
        futures = {case: pool.submit(_run_case, fault_fmus, tmp_path, *case) for case in cases}
        results = {case: f.result() for case, f in futures.items()}
    problems = []
    for (fmu, kind), (out, run) in results.items():
        try:
            _check_case(fmu, kind, out, run)
        except AssertionError as exc:
            problems.append(f"{fmu} × {kind}: {str(exc)[:1500]}")
        else:
            tally("fault matrix cases (FMU × fault) passed", kind)
    count("fault matrix", f"{len(FMU_NAMES)} FMUs × {len(FAULT_KINDS)} faults "
          f"({', '.join(FAULT_KINDS)}) = {len(cases)} co-simulations in subprocesses")
    assert not problems, "\n\n".join(problems)


def test_without_a_fault_the_fault_builds_match_the_shipped_fmus(
        fault_fmus: dict[str, Path], built_fmus: dict[str, Path], tmp_path: Path) -> None:
    """The fault parameters change nothing until used: same rows, bit for bit."""
    results = []
    for fmus, label in ((fault_fmus, "faults"), (built_fmus, "shipped")):
        scenario = scenario_on("upcc", fmus, tmp_path / label)
        run = run_cli("run", str(scenario), "--out", str(tmp_path / f"out-{label}"),
                      "--stop-time", STOP_TIME, "--no-plots", "--no-progress")
        assert run.returncode == 0, run.stderr
        results.append((tmp_path / f"out-{label}" / "result.csv").read_bytes())
    assert results[0] == results[1]


@pytest.mark.parametrize("kind", ["error"])
def test_fault_at_start_time_fails_before_any_step(fault_fmus: dict[str, Path], tmp_path: Path,
                                                   kind: str) -> None:
    scenario = scenario_on("upcc", fault_fmus, tmp_path)
    out = tmp_path / "out"
    run = run_cli("run", str(scenario), "--out", str(out), "--stop-time", STOP_TIME, "--no-plots",
                  "--no-progress", "--set", f'plant.fault_kind="{kind}"', "--set",
                  "plant.fault_time=0")
    assert run.returncode == 2 and len(run.error_lines()) == 1, run.stderr
    meta = json.loads((out / "meta.json").read_text(encoding="utf-8"))
    assert meta["failure"]["time"] == 0.0 and meta["failure"]["instance"] == "plant"
    _, rows = _rows(out / "result.csv")
    assert [r[0] for r in rows] == [0.0]


def test_sweep_faults_fail_only_their_run(fault_fmus: dict[str, Path], tmp_path: Path) -> None:
    """One sweep, one run per fault of the controller plus fault-free runs around them: each
    faulty run is recorded with its status and message, every other run is ok."""
    from sweep_support import upcc_scenario_text

    from wmr_fmu.sweep import load_sweep, run_sweep
    from wmr_fmu.sweep.store import read_runs

    base = upcc_scenario_text(fault_fmus, stop_time=0.5)
    base = base.replace("[instances.controller.parameters]",
                        f"[instances.controller.parameters]\nfault_time = {float(FAULT_TIME)}", 1)
    assert "fault_time" in base
    (tmp_path / "base.toml").write_text(base, encoding="utf-8")
    kinds = ["none", *FAULT_KINDS, "none"]
    grid = ", ".join(f'"{k}"' for k in kinds)
    (tmp_path / "sweep.toml").write_text(f'''
base = "base.toml"
samples = 1
seed = 3
[grid]
"controller.fault_kind" = [{grid}]
[run]
timeout = 8.0
kill_grace = 2.0
''', encoding="utf-8")
    summary = run_sweep(load_sweep(tmp_path / "sweep.toml"), tmp_path / "out", workers=2,
                        progress=False)
    _, rows = read_runs(tmp_path / "out")
    by_index = {int(r["index"]): r for r in rows}
    assert sorted(by_index) == list(range(len(kinds)))
    expected_status = {"none": "ok", "hang": "timeout"}
    for i, kind in enumerate(kinds):
        row = by_index[i]
        assert str(row["controller.fault_kind"]) == kind  # read_runs reads "nan" as a float
        want = expected_status.get(kind, "failed")
        assert row["status"] == want, (kind, row["status"], row["message"])
        if want == "failed":
            assert row["message"], (kind, row)
            assert float(row["simulated_until_s"]) <= float(FAULT_TIME) + 0.011, (kind, row)
        tally("sweep runs by status", row["status"])
    assert summary.statuses["ok"] == 2
    count("sweep with faults", f"{len(kinds)} runs: {dict(summary.statuses)}")
