"""Micro-benchmark: cost of one AVSKC step, one AVSDC step and one plant RK4 step (µs).

Target (issue 2): each ≤ 15 µs in CPython on the project machine. Printed, never asserted.
Run: ``.venv/bin/python benchmarks/model_step.py``
"""

from __future__ import annotations

import platform
import statistics
import timeit

from wmr_fmu.model import (
    AvsdcController,
    AvsdcGains,
    AvskcController,
    AvskcGains,
    PlantModel,
    RobotParameters,
    camera_from_preset,
)
from wmr_fmu.model.settings import estimates_with_factors


def per_call_us(fn, number: int = 20000, repeat: int = 7) -> tuple[float, float]:
    times = timeit.repeat(fn, number=number, repeat=repeat)
    per = [t / number * 1e6 for t in times]
    return min(per), statistics.median(per)


def main() -> None:
    cam = camera_from_preset("upcc")
    robot = RobotParameters()
    est = estimates_with_factors(cam, robot.feature_offset, robot=robot)
    avskc = AvskcController(AvskcGains(adaptation_gain_b=1e8), est.box_a, est.box_b,
                            est.phi_a_initial, est.phi_b_initial)
    avsdc = AvsdcController(AvsdcGains(adaptation_gain_b=1e8), est.box_a, est.box_b,
                            est.phi_a_initial, est.phi_b_initial, est.phi_d_initial)
    plant = PlantModel(robot, "dynamic")
    y, yd, ydd, yddd = (284.7, 298.2), (310.0, 350.0), (10.0, 0.0), (0.0, -10.0)

    cases = {
        "AVSKC step (command + projected adaptation)":
            lambda: avskc.step(1e-9, y, yd, ydd, 0.1, 0.1, 0.1),
        "AVSDC step (estimator + command + adaptation)":
            lambda: avsdc.step(1e-9, y, yd, ydd, yddd, 0.1, 0.1, 0.1, 0.2, 0.1),
        "plant RK4 step (dynamic, 1 substep)":
            lambda: plant.step(1e-9, 1.0, 0.1),
        "camera projection":
            lambda: cam.project(0.4, 0.1),
    }
    print(f"Python {platform.python_version()} on {platform.machine()} ({platform.processor() or 'cpu'})")
    print(f"{'case':50s} {'min µs':>8s} {'median µs':>10s}  target ≤ 15 µs")
    for name, fn in cases.items():
        best, med = per_call_us(fn)
        verdict = "ok" if med <= 15.0 else "OVER"
        print(f"{name:50s} {best:8.2f} {med:10.2f}  {verdict}")


if __name__ == "__main__":
    main()
