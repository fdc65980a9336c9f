"""Helpers for the cross-tool tests (libcosim, FMPy, the plain C host): scenarios and results.

Every tool runs the project's real FMUs (the ``built_fmus`` session fixture); nothing is mocked.
Hosts that load pythonfmu FMUs outside FMPy (libcosim, the C host) run in a subprocess: a process
that exits while holding such an FMU can abort.
"""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import replace
from fractions import Fraction
from pathlib import Path

import numpy as np

from wmr_fmu.master import run_scenario
from wmr_fmu.master.recorder import read_result_csv
from wmr_fmu.scenario import Scenario, load_scenario, with_overrides

REPO = Path(__file__).resolve().parents[1]
SCENARIOS = REPO / "scenarios"
#: The paper's four scenarios (Section 5); the AVSDC as before issue 15 (no actuator limits):
#: fast enough to move within 0.05 s, and diverging under Jacobi at its own rates.
PAPER_SCENARIOS = ("pcc", "upcc", "tlc-phi-b-1e8", "tcc-phi-b-1e8")


def resolver(built: dict[str, Path]):
    """An FMU resolver that uses the session's built FMUs."""

    def resolve(name: str) -> Path:
        return built[name]

    return resolve


def load(name: str, stop_time: str | None = None) -> Scenario:
    scenario = load_scenario(SCENARIOS / f"{name}.toml")
    return with_overrides(scenario, stop_time=stop_time) if stop_time is not None else scenario


def with_coupling(scenario: Scenario, coupling: str) -> Scenario:
    return replace(scenario, coupling=coupling, order=None)


def equal_rates(scenario: Scenario, step: str, output_interval: str | None = None) -> Scenario:
    """Every instance at the same communication step (plant sub-steps keep its RK4 step; an
    AVSDC ``frame_period`` follows the camera)."""
    h = Fraction(step)
    instances = {}
    for name, spec in scenario.instances.items():
        params = dict(spec.parameters)
        if spec.fmu == "WmrPlant":
            rk4 = spec.step / int(params.get("substeps", 1))
            params["substeps"] = max(1, round(h / rk4))
        if "frame_period" in params:
            params["frame_period"] = float(h)
        instances[name] = replace(spec, step=h, parameters=params)
    out = Fraction(output_interval) if output_interval is not None else scenario.output_interval
    changed = replace(scenario, instances=instances, output_interval=out, name=scenario.name + "-eq")
    return with_overrides(changed)  # rebuilds the time base


def read_csv(path: Path) -> dict[str, np.ndarray]:
    names, data = read_result_csv(path)
    return {n: data[:, i] for i, n in enumerate(names)}


def run_master(scenario: Scenario, out: Path, built: dict[str, Path]) -> dict[str, np.ndarray]:
    result = run_scenario(scenario, out, resolve_fmu=resolver(built), progress=False)
    assert result.meta["status"] == "ok", result.meta
    return read_csv(result.csv_path)


def max_difference(ours: dict[str, np.ndarray], theirs: dict[str, np.ndarray],
                   columns: tuple[str, ...]) -> dict[str, float]:
    """max |ours - theirs| per column over the rows whose times both have (exactly equal
    times to 1e-12 s)."""
    t_ours, t_theirs = ours["time"], theirs["time"]
    index_ours, index_theirs = [], []
    for j, t in enumerate(t_theirs):
        i = int(np.argmin(np.abs(t_ours - t)))
        if abs(t_ours[i] - t) <= 1e-12:
            index_ours.append(i)
            index_theirs.append(j)
    assert len(index_theirs) == len(t_theirs), "the other tool's rows are not on our time grid"
    return {c: float(np.max(np.abs(ours[c][index_ours] - theirs[c][index_theirs])))
            for c in columns}


def run_libcosim(config: Path, out: Path, scenario: Scenario | None, timeout: float = 300) -> \
        subprocess.CompletedProcess:
    """``python -m wmr_fmu.libcosim_run`` on an .ssp or OspSystemStructure.xml (subprocess).

    With ``scenario`` the start/stop time and output interval are passed explicitly; without,
    the runner takes them from the file."""
    command = [sys.executable, "-m", "wmr_fmu.libcosim_run", str(config), "--out", str(out)]
    if scenario is not None:
        command += ["--stop-time", str(scenario.stop_time),
                    "--output-interval", str(scenario.output_interval),
                    "--start-time", str(scenario.start_time)]
    return subprocess.run(command, capture_output=True, text=True, timeout=timeout, check=False)


def scrubbed_environment(**extra: str) -> dict[str, str]:
    """The environment of a native FMI host that knows nothing of Python: ``HOME`` only (no
    ``LD_PRELOAD``, no ``PATH``, no ``PYTHONHOME``), plus ``extra``. The FMUs' binary finds and
    starts its Python by itself."""
    return {"HOME": os.environ.get("HOME", "/root"), **extra}
