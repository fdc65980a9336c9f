"""Reliability suite fixtures and the counts it prints in the test report.

``fault_fmus`` builds the test-only fault-injection variants of all six FMUs once per session
(:mod:`wmr_fmu.fmu_faults`). Every test records its figures (fault matrix size, fuzz cases run and
rejected, inputs per FMU, long-run measurements) with :func:`support.count`; they are printed in
a "wmr-fmu reliability figures" section at the end of the run.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from wmr_fmu.fmu_faults import build_fault_fmus

from .support import COUNTS, TALLIES


@pytest.fixture(scope="session")
def fault_fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Fault-injection builds of every FMU (parameters ``fault_kind``, ``fault_time``)."""
    return build_fault_fmus(tmp_path_factory.mktemp("fault_fmus"))


def pytest_terminal_summary(terminalreporter, exitstatus, config) -> None:
    if not COUNTS and not TALLIES:
        return
    tr = terminalreporter
    tr.section("wmr-fmu reliability figures")
    for name, value in COUNTS.items():
        tr.write_line(f"{name}: {value}")
    for name, counter in TALLIES.items():
        parts = ", ".join(f"{k} {v}" for k, v in sorted(counter.items()))
        tr.write_line(f"{name}: total {sum(counter.values())} ({parts})")
