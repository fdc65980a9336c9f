"""Helpers for the sweep tests: a short UPCC base scenario on the session-built FMUs, and a small
real FMU that misbehaves on request (raise, hang, kill its process once) — no mocks."""

from __future__ import annotations

from pathlib import Path

from pythonfmu.builder import FmuBuilder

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
