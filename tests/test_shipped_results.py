"""Every shipped scenario's ``result.csv`` is bit for bit what it was: refactors must not move a
single digit (the brief's rule; an issue that changes a result on purpose updates
``tests/data/shipped_results.json`` in the same commit and says why).

The reference hashes were recorded from the CLI (``wmr-fmu run scenarios/X.toml --no-plots``,
for the AVSDC at 5 kHz with ``--stop-time 2``: their 5 kHz controllers take ≈ 10 s per 20 s) on the
commit before the native FMU runtime, the first refactor they guard. Each entry holds the stop
time, the number of rows, the size and the SHA-256 of the file. Changed on purpose once: issue 15
moved ``tlc``/``tcc`` to the printed gains (new hashes, recorded from the issue's branch); their
old settings live on as ``tlc-phi-b-1e8``/``tcc-phi-b-1e8`` with the old hashes, unchanged.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest
from interop_support import SCENARIOS, resolver

from wmr_fmu.master import run_scenario
from wmr_fmu.scenario import load_scenario, with_overrides

REFERENCE = Path(__file__).parent / "data" / "shipped_results.json"
RECORDED = json.loads(REFERENCE.read_text(encoding="utf-8"))


def test_every_shipped_scenario_is_recorded() -> None:
    assert sorted(RECORDED) == sorted(p.stem for p in SCENARIOS.glob("*.toml"))


@pytest.mark.parametrize("name", sorted(RECORDED))
def test_result_csv_is_unchanged(name: str, built_fmus: dict[str, Path], tmp_path: Path,
                                 monkeypatch: pytest.MonkeyPatch, python_loop: bool = False) -> None:
    # written by the recorder's writer process (by default only where a core is free; the
    # recorder's own formatting is compared with it byte for byte in test_recorder_writer.py)
    monkeypatch.setenv("WMR_FMU_CSV_WRITER", "1")
    expected = RECORDED[name]
    scenario = load_scenario(SCENARIOS / f"{name}.toml")
    if float(scenario.stop_time) != expected["stop_time"]:
        scenario = with_overrides(scenario, stop_time=repr(expected["stop_time"]))
    result = run_scenario(scenario, tmp_path, resolve_fmu=resolver(built_fmus), progress=False)
    assert result.meta["status"] == "ok", result.meta
    # the master's step loop in C (wmr_fmu.master.cloop): every instance is one of our FMUs
    assert result.meta["step_loop"] == ("python" if python_loop else "c")
    data = result.csv_path.read_bytes()
    assert data.count(b"\n") - 1 == expected["rows"]
    assert len(data) == expected["bytes"]
    assert hashlib.sha256(data).hexdigest() == expected["sha256"]


@pytest.mark.parametrize("name", ["upcc", "tcc"])
def test_result_csv_is_unchanged_with_the_python_step_loop(
        name: str, built_fmus: dict[str, Path], tmp_path: Path,
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The step loop in Python (``WMR_FMU_STEP_LOOP=python``, the loop before the C one)."""
    monkeypatch.setenv("WMR_FMU_STEP_LOOP", "python")
    test_result_csv_is_unchanged(name, built_fmus, tmp_path, monkeypatch, python_loop=True)
