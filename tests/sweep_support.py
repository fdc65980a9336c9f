"""Helpers for the sweep tests: a short UPCC base scenario on the session-built FMUs, a small
real FMU that misbehaves on request (raise, hang, kill its process once) — no mocks —, a small
sweep file and the comparison of two sweeps' rows."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import pytest
from pythonfmu.builder import FmuBuilder

from wmr_fmu.sweep.metrics import METRIC_COLUMNS

FAULTS_SCRIPT = '''\
"""Sweep test FMU: y = t; in the step that starts at or after ``at`` it does what ``mode`` says:
none, raise (Python exception -> fmi2Error), hang (sleeps for an hour inside fmi2DoStep) or
crash_once (kills its process with os._exit unless ``marker`` exists, which it creates first)."""

import os
import time

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real, String


class WmrSweepTestFaults(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.mode = "none"
        self.marker = ""
        self.at = 0.2
        self.y = 0.0
        for name in ("mode", "marker"):
            self.register_variable(String(name, causality=Fmi2Causality.parameter,
                                          variability=Fmi2Variability.tunable))
        self.register_variable(Real("at", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable))
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        if current_time >= self.at - 1e-12:
            if self.mode == "raise":
                raise RuntimeError(f"deliberate failure at t={current_time:g}")
            if self.mode == "hang":
                time.sleep(3600.0)
            if self.mode == "crash_once" and not os.path.exists(self.marker):
                with open(self.marker, "w") as f:
                    f.write("crashed once")
                os._exit(17)
        self.y = current_time + step_size
        return True
'''


def build_faults_fmu(out_dir: Path) -> Path:
    out_dir.mkdir(parents=True, exist_ok=True)
    script = out_dir / "wmrsweeptest_faults.py"
    script.write_text(FAULTS_SCRIPT, encoding="utf-8")
    return Path(FmuBuilder.build_FMU(script, dest=out_dir))


def upcc_scenario_text(fmus: dict[str, Path], *, stop_time: float = 1.0,
                       controller: str = "AvskcController", extra: str = "") -> str:
    """A UPCC closed loop (AVSKC, Φ_b = 1e8) on the given FMU files."""
    return f'''
name = "sweep-test-upcc"
stop_time = {stop_time}
output_interval = 0.01
connections = [
  "plant.x_p -> camera.x_p", "plant.y_p -> camera.y_p",
  "camera.u -> controller.u", "camera.v -> controller.v", "camera.visible -> controller.visible",
  "trajectory.u_d -> controller.u_d", "trajectory.v_d -> controller.v_d",
  "trajectory.u_d_dot -> controller.u_d_dot", "trajectory.v_d_dot -> controller.v_d_dot",
  "trajectory.u_d_ddot -> controller.u_d_ddot", "trajectory.v_d_ddot -> controller.v_d_ddot",
  "plant.theta -> controller.theta", "plant.x_b -> controller.x_b",
  "plant.y_b -> controller.y_b",
  "controller.v_cmd -> plant.v_cmd", "controller.omega_cmd -> plant.omega_cmd",
]
[instances.plant]
fmu = "{fmus["WmrPlant"]}"
step = 0.001
[instances.camera]
fmu = "{fmus["CameraSensor"]}"
step = 0.001
[instances.camera.parameters]
preset = "upcc"
[instances.trajectory]
fmu = "{fmus["ImageTrajectory"]}"
step = 0.001
[instances.controller]
fmu = "{fmus[controller]}"
step = 0.001
[instances.controller.parameters]
adaptation_gain_b = 1e8
{extra}
'''


#: Columns that legitimately differ between two executions of the same run.
RUN_DEPENDENT = {"wall_time_s", "stepping_wall_time_s", "worker", "attempts"}

SWEEP_BODY = '''
name = "cluster-test"
base = "base.toml"
samples = 3
seed = 424242
[grid]
"controller.fmu" = ["{avskc}", "{baseline}"]
[random]
"estimates.factors_a" = {{ distribution = "uniform", low = 0.7, high = 1.25, size = 8 }}
"estimates.factors_b" = {{ distribution = "uniform", low = 0.7, high = 1.25, size = 5 }}
"camera.noise_seed" = {{ distribution = "integer", low = 0, high = 100000 }}
[run]
timeout = 60.0
'''


def comparable(rows: list[dict]) -> list[dict]:
    """Rows without the run-dependent columns, NaN as a string (NaN != NaN)."""
    return [{k: ("nan" if isinstance(v, float) and v != v else v) for k, v in r.items()
             if k not in RUN_DEPENDENT} for r in rows]


def assert_same_rows(rows: list[dict], expected: list[dict]) -> None:
    """Same parameters and status exactly; metrics equal to 1e-4 relative.

    Two full runs of the shipped sweeps (880 runs) gave bit-identical rows, but once in about ten
    test sessions a 1 s run differed at 1e-5 relative (final error, peak v) between two worker
    processes; not explained (floating-point paths that depend on the process, amplified by the
    closed loop), so metrics get a tolerance far below anything a sweep reports.
    """
    assert len(rows) == len(expected)
    for got, want in zip(comparable(rows), comparable(expected), strict=True):
        assert got.keys() == want.keys()
        for k in want:
            if k in METRIC_COLUMNS and isinstance(want[k], float):
                assert got[k] == pytest.approx(want[k], rel=1e-4, abs=1e-9), (k, got, want)
            else:
                assert got[k] == want[k], (k, got["index"])


def wait_for(predicate: Callable[[], bool], timeout: float, what: str) -> None:
    """Poll ``predicate`` every 0.2 s until it holds (AssertionError after ``timeout`` s)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return
        time.sleep(0.2)
    raise AssertionError(f"timed out waiting for {what}")
