"""How fast must the AVSDC run? Largest stable controller step at the paper's gains, and β_y
values that work with a realistic camera (math notes, "Sampling").

A discrete AVSDC (torque held over its step, image velocity from the ``model`` estimator: image
point from the camera at ``frame_period``, propagated between frames with the measured v, ω
through the estimated model) drives the dynamic plant (RK4, 0.1 ms) on TCC (circle + disturbance),
with Φ_b = 1e8 and no actuator limits (the pre-issue-15 setting; the printed Φ_b = 1e4 needs limits
and the ``fused`` estimator: ``benchmarks/avsdc_estimators.py``, docs/fidelity.md).
A run counts as stable when the image error stays finite and ends below 1 px.
Run: ``.venv/bin/python benchmarks/avsdc_sampling.py``
"""

from __future__ import annotations

import math
import sys

from wmr_fmu.model import AvsdcController, AvsdcGains, PlantModel, RobotParameters, camera_from_preset
from wmr_fmu.model.avskc import SingularInteractionError
from wmr_fmu.model.robot import sinusoidal_disturbance
from wmr_fmu.model.settings import estimates_with_factors
from wmr_fmu.model.trajectory import Circle


def run(controller_step: float, frame_period: float, beta_y: float, stop: float = 4.0,
        plant_step: float = 1e-4, estimator: str = "model") -> tuple[bool, float, float | None]:
    """(stable, final |Δy|, first time after which |Δy| < 1 px)."""
    cam = camera_from_preset("upcc")
    robot = RobotParameters()
    est = estimates_with_factors(cam, robot.feature_offset, robot=robot)
    ctl = AvsdcController(AvsdcGains(beta_y=beta_y, adaptation_gain_b=1e8), est.box_a, est.box_b,
                          est.phi_a_initial, est.phi_b_initial, est.phi_d_initial,
                          velocity_estimator=estimator, frame_period=frame_period)
    plant = PlantModel(robot, "dynamic")
    traj = Circle()
    sub = max(1, round(controller_step / plant_step))
    n = round(stop / controller_step)
    frame_every = max(1, round(frame_period / controller_step)) if frame_period else 1
    y_held = None
    settle = None
    err = math.inf
    try:
        for k in range(n):
            t = k * controller_step
            if k % frame_every == 0 or y_held is None:
                u, v, _ = cam.project(*plant.feature_point())
                y_held = (u, v)
            yd, ydd, yddd = traj.evaluate(t)
            xb, yb, th, vel, om = plant.state
            cmd = ctl.step(controller_step, y_held, yd, ydd, yddd, th, xb, yb, vel, om)
            f1, f2 = sinusoidal_disturbance(t)
            plant.step(controller_step, *cmd, f1, f2, substeps=sub)
            u, v, _ = cam.project(*plant.feature_point())
            yd1 = traj.evaluate(t + controller_step)[0]
            err = math.hypot(u - yd1[0], v - yd1[1])
            if not math.isfinite(err) or err > 1e4:
                return False, err, None
            if err >= 1.0:
                settle = None
            elif settle is None:
                settle = t + controller_step
    except (SingularInteractionError, ValueError, OverflowError):
        return False, math.inf, None
    return err < 1.0, err, settle


def main() -> None:
    quick = "--quick" in sys.argv
    print("Paper gains (β_y = 10), camera frame = controller step (ẏ from each fresh frame):")
    for h in (1e-4, 2e-4, 3e-4, 4e-4, 5e-4, 1e-3):
        ok, err, settle = run(h, 0.0, 10.0, stop=2.0 if quick else 4.0)
        print(f"  controller step {h * 1e3:5.2f} ms: {'stable' if ok else 'UNSTABLE':8s} "
              f"final |Δy| = {err:10.4g} px, < 1 px from {settle}")
    print("Camera at 100 Hz, controller faster, encoder dead-reckoning between frames:")
    for beta_y, h in ((10.0, 2e-4), (10.0, 1e-3), (1.0, 1e-3), (0.1, 1e-3), (0.1, 1e-2),
                      (0.01, 1e-2), (0.0, 1e-2)):
        ok, err, settle = run(h, 0.01, beta_y, stop=2.0 if quick else 4.0)
        print(f"  β_y = {beta_y:5.2f}, controller step {h * 1e3:5.2f} ms: "
              f"{'stable' if ok else 'UNSTABLE':8s} final |Δy| = {err:10.4g} px, < 1 px from {settle}")


if __name__ == "__main__":
    main()
