"""Each FMU's outputs equal the model functions it wraps, driven through FMU2Slave."""

from __future__ import annotations

import math
import random

import pytest
from conftest import FMI_OK

from wmr_fmu.model.avsdc import AvsdcController, AvsdcGains
from wmr_fmu.model.avskc import AvskcController, AvskcGains, avskc_command
from wmr_fmu.model.camera import camera_from_preset
from wmr_fmu.model.robot import (
    ActuatorLimits,
    PlantModel,
    RobotParameters,
    SinusoidalDisturbance,
)
from wmr_fmu.model.settings import estimates_with_factors
from wmr_fmu.model.trajectory import TRAJECTORY_PARAMETERS, trajectory_from_shape

TRAJECTORY_OUTPUTS = ("u_d", "v_d", "u_d_dot", "v_d_dot", "u_d_ddot", "v_d_ddot")


@pytest.mark.parametrize("shape", ["circle", "line", "figure_eight"])
def test_trajectory_matches_model(built_fmus, fmu_instance, shape: str) -> None:
    params = {"center_u": 300.0, "center_v": 320.0, "amplitude_u": 25.0, "amplitude_v": 15.0,
              "angular_rate": 0.7, "phase": 0.3, "velocity_u": -2.0, "velocity_v": 4.0}
    model = trajectory_from_shape(shape, **params)
    inst = fmu_instance(built_fmus["ImageTrajectory"])
    used = {k: v for k, v in params.items() if k in TRAJECTORY_PARAMETERS[shape]}  # others warn
    assert inst.initialize(start_time=0.5, shape=shape, **used) == FMI_OK
    for _ in range(6):
        (u, v), (du, dv), (ddu, ddv) = model.evaluate(inst.time)  # the communication point
        assert tuple(inst.get(n) for n in TRAJECTORY_OUTPUTS) == (u, v, du, dv, ddu, ddv)
        assert inst.step(0.05) == FMI_OK


@pytest.mark.parametrize("preset", ["pcc", "upcc"])
def test_camera_matches_projection(built_fmus, fmu_instance, preset: str) -> None:
    camera = camera_from_preset(preset)
    inst = fmu_instance(built_fmus["CameraSensor"])
    assert inst.initialize(preset=preset, x_p=0.4, y_p=0.1) == FMI_OK
    for x_p, y_p in ((0.4, 0.1), (0.7, 0.5), (1.2, 1.4), (0.9, 0.2)):
        inst.set(x_p=x_p, y_p=y_p)
        u, v, depth = camera.project(x_p, y_p)
        assert (inst.get("u"), inst.get("v"), inst.get("depth")) == (u, v, depth)
        assert inst.get("visible") is True
        assert inst.step(0.01) == FMI_OK
    if preset == "pcc":  # the math notes' check values at the initial robot position
        inst.set(x_p=0.4, y_p=0.1)
        assert (inst.get("u"), inst.get("v")) == pytest.approx((284.0, 324.0))


def test_camera_custom_pose_noise_quantization_latency(built_fmus, fmu_instance) -> None:
    upcc = camera_from_preset("upcc")
    pose = {"position_x": 1.0, "position_y": 1.0, "position_z": 3.0,
            "roll": math.pi - math.pi / 10, "pitch": 0.0, "yaw": 0.0}
    points = [(0.4 + 0.05 * k, 0.1 + 0.03 * k) for k in range(8)]

    def flat(pairs) -> list[float]:
        return [x for pair in pairs for x in pair]

    def frames(**parameters) -> list[float]:
        inst = fmu_instance(built_fmus["CameraSensor"])
        assert inst.initialize(preset="custom", x_p=points[0][0], y_p=points[0][1],
                               **pose, **parameters) == FMI_OK
        seen = []
        for x_p, y_p in points:
            inst.set(x_p=x_p, y_p=y_p)
            seen.append((inst.get("u"), inst.get("v")))
            assert inst.step(0.01) == FMI_OK
        inst.free()
        return flat(seen)

    exact = [upcc.project(x, y)[:2] for x, y in points]
    assert frames() == pytest.approx(flat(exact), abs=1e-9)  # custom pose = UPCC preset
    noisy = frames(noise_std=0.5, noise_seed=7)
    rng = random.Random(7)  # the FMU's generator: Python's Mersenne Twister, no numpy
    draws = [(rng.gauss(0.0, 0.5), rng.gauss(0.0, 0.5)) for _ in exact]
    expected = [(u + a, v + b) for (u, v), (a, b) in zip(exact, draws, strict=True)]
    assert noisy == pytest.approx(flat(expected), abs=1e-9)
    assert frames(noise_std=0.5, noise_seed=7) == noisy  # reproducible
    assert frames(noise_std=0.5, noise_seed=8) != noisy
    quantized = frames(quantization=0.5)
    assert quantized == flat((round(u * 2) / 2, round(v * 2) / 2) for u, v in exact)
    delayed = frames(latency_frames=2)
    assert delayed == pytest.approx(flat([exact[0], exact[0], *exact[:-2]]), abs=1e-9)


@pytest.mark.parametrize(
    ("mode", "parameters", "inputs"),
    [
        ("kinematic", {"substeps": 4}, {"v_cmd": 0.3, "omega_cmd": -0.8}),
        ("kinematic", {"substeps": 3, "actuator_time_constant": 0.05,
                       "max_linear_velocity": 0.2}, {"v_cmd": 0.3, "omega_cmd": 0.5}),
        ("dynamic", {"substeps": 5, "max_force": 4.0},
         {"force_cmd": 6.0, "torque_cmd": 0.4, "disturbance_force": 1.5,
          "disturbance_torque": -0.2}),
        ("dynamic", {"substeps": 3, "disturbance_amplitude": 3.0, "disturbance_rate": 1.5,
                     "disturbance_phase": 0.2},
         {"force_cmd": 2.0, "torque_cmd": -0.3, "disturbance_force": 0.5,
          "disturbance_torque": 0.1}),
    ],
)
def test_plant_matches_rk4_model(built_fmus, fmu_instance, mode, parameters, inputs) -> None:
    robot = RobotParameters(mass=12.0, inertia=0.6, com_offset=0.04, friction_linear=1.5,
                            friction_angular=0.2, feature_offset=0.25)
    limits = ActuatorLimits(max_force=parameters.get("max_force", 0.0),
                            max_linear_velocity=parameters.get("max_linear_velocity", 0.0))
    model = PlantModel(robot, mode, x0=0.2, y0=-0.1, theta0=0.3, v0=0.05, omega0=0.1,
                       actuator_time_constant=parameters.get("actuator_time_constant", 0.0),
                       limits=limits,
                       disturbance=SinusoidalDisturbance(parameters["disturbance_amplitude"],
                                                         parameters["disturbance_rate"],
                                                         parameters["disturbance_phase"])
                       if "disturbance_amplitude" in parameters else None)
    inst = fmu_instance(built_fmus["WmrPlant"])
    assert inst.initialize(mode=mode, x0=0.2, y0=-0.1, theta0=0.3, v0=0.05, omega0=0.1,
                           mass=12.0, inertia=0.6, com_offset=0.04, friction_linear=1.5,
                           friction_angular=0.2, feature_offset=0.25, **parameters) == FMI_OK
    names = ("x_b", "y_b", "theta", "v", "omega")
    assert tuple(inst.get(n) for n in names) == tuple(model.state)
    for k in range(10):
        scale = 1.0 + 0.1 * k
        step_inputs = {name: value * scale for name, value in inputs.items()}
        inst.set(**step_inputs)
        assert inst.step(0.01) == FMI_OK
        if mode == "kinematic":
            model.step(0.01, step_inputs["v_cmd"], step_inputs["omega_cmd"],
                       substeps=parameters["substeps"])
        else:
            model.step(0.01, step_inputs["force_cmd"], step_inputs["torque_cmd"],
                       step_inputs["disturbance_force"], step_inputs["disturbance_torque"],
                       substeps=parameters["substeps"])
        assert tuple(inst.get(n) for n in names) == tuple(model.state)
        assert (inst.get("x_p"), inst.get("y_p")) == model.feature_point()


def _estimate_parameters(settings) -> dict[str, float]:
    values = {}
    for vector, initial, box in (("phi_a", settings.phi_a_initial, settings.box_a),
                                 ("phi_b", settings.phi_b_initial, settings.box_b)):
        for i in range(len(initial)):
            values[f"{vector}_initial_{i + 1}"] = initial[i]
            values[f"{vector}_lower_{i + 1}"] = box.lower[i]
            values[f"{vector}_upper_{i + 1}"] = box.upper[i]
    return values


def _measurements(k: int) -> dict[str, float]:
    """A deterministic, slowly varying measurement sequence for the controllers."""
    return {
        "u": 284.0 + 1.5 * k, "v": 300.0 + 0.7 * k, "u_d": 310.0 + math.sin(0.1 * k),
        "v_d": 340.0 + math.cos(0.1 * k), "u_d_dot": 10.0 * math.cos(0.1 * k),
        "v_d_dot": -10.0 * math.sin(0.1 * k), "u_d_ddot": -1.0, "v_d_ddot": 0.5,
        "theta": 0.02 * k, "x_b": 0.1 + 0.003 * k, "y_b": 0.1 + 0.001 * k,
    }


SETTINGS = estimates_with_factors(
    camera_from_preset("upcc"), 0.3, factors_a=(0.8, 0.9, 1.1, 0.7, 1.2, 0.85, 0.95, 1.05),
    factors_b=(0.9, 1.1, 0.8, 1.2, 0.95), robot=RobotParameters(), factors_d=0.8,
)


@pytest.mark.parametrize("name", ["AvskcController", "BaselineController"])
def test_kinematic_controllers_match_model(built_fmus, fmu_instance, name: str) -> None:
    adapt = name == "AvskcController"
    gains = AvskcGains(alpha=8.0, adaptation_gain_a=1e4, adaptation_gain_b=1e7)
    law = AvskcController(gains, SETTINGS.box_a, SETTINGS.box_b, SETTINGS.phi_a_initial,
                          SETTINGS.phi_b_initial, adapt=adapt)
    inst = fmu_instance(built_fmus[name])
    assert inst.initialize(alpha=8.0, adaptation_gain_a=1e4, adaptation_gain_b=1e7,
                           **_estimate_parameters(SETTINGS), **_measurements(0)) == FMI_OK
    dt = 0.002
    for k in range(12):
        m = _measurements(k)
        inst.set(**m)
        y, y_d, yd_dot = (m["u"], m["v"]), (m["u_d"], m["v_d"]), (m["u_d_dot"], m["v_d_dot"])
        expected = avskc_command(law.phi_a, law.phi_b, y, y_d, yd_dot, m["theta"], m["x_b"],
                                 m["y_b"], gains.alpha)
        assert (inst.get("v_cmd"), inst.get("omega_cmd"), inst.get("depth_estimate")) == expected
        assert inst.get("image_error_u") == y[0] - y_d[0]
        assert inst.get("image_error_norm") == math.hypot(y[0] - y_d[0], y[1] - y_d[1])
        assert [inst.get(f"phi_a_{i}") for i in range(1, 9)] == law.phi_a
        assert [inst.get(f"phi_b_{i}") for i in range(1, 6)] == law.phi_b
        assert inst.step(dt) == FMI_OK
        law.step(dt, y, y_d, yd_dot, m["theta"], m["x_b"], m["y_b"])
    if adapt:
        assert law.phi_b != list(SETTINGS.phi_b_initial)
    else:
        assert law.phi_a == list(SETTINGS.phi_a_initial)


@pytest.mark.parametrize(("estimator", "frame_period"), [("model", 0.004), ("finite_difference",
                                                                            0.004)])
def test_avsdc_matches_model(built_fmus, fmu_instance, estimator: str, frame_period: float) -> None:
    gains = AvsdcGains(gamma=5.0, beta_tau=5.0, beta_y=2.0, adaptation_gain_a=1e4,
                       adaptation_gain_b=1e7, adaptation_gain_d=1e3)
    law = AvsdcController(gains, SETTINGS.box_a, SETTINGS.box_b, SETTINGS.phi_a_initial,
                          SETTINGS.phi_b_initial, SETTINGS.phi_d_initial,
                          velocity_estimator=estimator, frame_period=frame_period)
    inst = fmu_instance(built_fmus["AvsdcController"])
    phi_d = {f"phi_d_initial_{i}": SETTINGS.phi_d_initial[i - 1] for i in range(1, 6)}
    assert inst.initialize(gamma=5.0, beta_tau=5.0, beta_y=2.0, adaptation_gain_a=1e4,
                           adaptation_gain_b=1e7, adaptation_gain_d=1e3,
                           velocity_estimator=estimator, frame_period=frame_period,
                           **_estimate_parameters(SETTINGS), **phi_d,
                           **_measurements(0)) == FMI_OK
    dt = 0.001
    for k in range(16):
        m = _measurements(k // 4)  # a new camera frame every 4 controller steps
        encoder = {"v_measured": 0.05 + 0.01 * k, "omega_measured": -0.02 * k}
        inst.set(**m, **encoder)
        args = ((m["u"], m["v"]), (m["u_d"], m["v_d"]), (m["u_d_dot"], m["v_d_dot"]),
                (m["u_d_ddot"], m["v_d_ddot"]), m["theta"], m["x_b"], m["y_b"],
                encoder["v_measured"], encoder["omega_measured"])
        command = (inst.get("force_cmd"), inst.get("torque_cmd"))
        velocity = (inst.get("image_velocity_u"), inst.get("image_velocity_v"))
        assert inst.step(dt) == FMI_OK
        assert command == law.step(dt, *args)
        assert velocity == law.image_velocity
        assert [inst.get(f"phi_d_{i}") for i in range(1, 6)] == law.phi_d
        assert [inst.get(f"phi_b_{i}") for i in range(1, 6)] == law.phi_b


def test_initial_unknowns_readable_in_initialization_mode(built_fmus, fmu_instance) -> None:
    """FMI 2.0 lets a master read outputs in Initialization Mode (initial-value propagation)."""
    inst = fmu_instance(built_fmus["CameraSensor"])
    inst.fmu.setupExperiment(startTime=0.0)
    assert inst.status("EnterInitializationMode") == FMI_OK
    inst.set(preset="upcc", x_p=0.7, y_p=0.5)
    u, v, depth = camera_from_preset("upcc").project(0.7, 0.5)
    assert (inst.get("u"), inst.get("v"), inst.get("depth")) == (u, v, depth)
    inst.set(x_p=0.4, y_p=0.1)  # inputs may still change before leaving the mode
    assert inst.get("u") == camera_from_preset("upcc").project(0.4, 0.1)[0]
    assert inst.status("ExitInitializationMode") == FMI_OK
    assert inst.get("u") == camera_from_preset("upcc").project(0.4, 0.1)[0]
