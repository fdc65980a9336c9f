"""Sampled-data reference: a scenario's closed loop as one monolithic program, without FMI.

The same model objects the FMUs wrap (``PlantModel``, ``Camera.observe``, the trajectory, the
discrete ``AvskcController`` / ``AvsdcController``), at the scenario's own rates, on the master's
integer time base and in exactly the schedule of the derived Gauss–Seidel coupling
(docs/master.md): at a communication point t the camera samples the robot at t, the controller
computes its command from that frame, the desired point and the odometry at t (and advances its
estimates over its step), then the plant integrates over its step with the command held, then
the trajectory advances. Camera and controller are sampled and held at their rates; the plant
is integrated between samples with its fixed-step RK4, ``plant_refine`` times finer than the
scenario's ``substeps`` (1 = the very integration the plant FMU does, so that the difference to
the co-simulation is what the master itself adds; > 1 = the plant integrated more tightly, to
show that the RK4 error is negligible).

What this answers (docs/fidelity.md): continuous reference vs sampled reference is what sampling
does to the physics (a real 100 Hz controller behaves so); sampled reference vs co-simulation is
what the co-simulation adds (coupling delays, holds, data exchange).

Supported: the paper's loop — instances ``plant`` (WmrPlant), ``camera`` (CameraSensor),
``trajectory`` (ImageTrajectory), ``controller`` (AvskcController, BaselineController or
AvsdcController) — with the connections of the shipped scenarios. Anything else is an error that
names the scenario item, never a silently different loop.
"""

from __future__ import annotations

import math
import random
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import WmrFmuError
from .model.avsdc import AvsdcController, AvsdcGains
from .model.avskc import AvskcController, AvskcGains
from .model.camera import Camera, CameraPose, Intrinsics, camera_from_preset
from .model.choices import (
    CAMERA_PRESET,
    PHI_D_BOUNDED,
    PLANT_MODE,
    TRAJECTORY_SHAPE,
    VELOCITY_ESTIMATOR,
)
from .model.projection import ParameterBox
from .model.robot import ActuatorLimits, PlantModel, RobotParameters, SinusoidalDisturbance
from .model.settings import estimates_with_factors
from .model.trajectory import trajectory_from_shape
from .scenario import Scenario, with_enumeration_codes

_KINEMATIC_FMUS = ("AvskcController", "BaselineController")
_CONTROLLER_FMUS = (*_KINEMATIC_FMUS, "AvsdcController")
_EXPECTED_FMUS = {"plant": ("WmrPlant",), "camera": ("CameraSensor",),
                  "trajectory": ("ImageTrajectory",), "controller": _CONTROLLER_FMUS}

_COMMON_CONNECTIONS = (
    "plant.x_p -> camera.x_p", "plant.y_p -> camera.y_p",
    "camera.u -> controller.u", "camera.v -> controller.v",
    "camera.visible -> controller.visible",
    "trajectory.u_d -> controller.u_d", "trajectory.v_d -> controller.v_d",
    "trajectory.u_d_dot -> controller.u_d_dot", "trajectory.v_d_dot -> controller.v_d_dot",
    "plant.theta -> controller.theta", "plant.x_b -> controller.x_b",
    "plant.y_b -> controller.y_b",
)
#: Connections of the kinematic loop (ÿ_d optional: the AVSKC does not use it).
KINEMATIC_CONNECTIONS = frozenset(
    (*_COMMON_CONNECTIONS, "controller.v_cmd -> plant.v_cmd",
     "controller.omega_cmd -> plant.omega_cmd"))
_OPTIONAL_KINEMATIC = frozenset(("trajectory.u_d_ddot -> controller.u_d_ddot",
                                 "trajectory.v_d_ddot -> controller.v_d_ddot"))
#: Connections of the dynamic loop.
DYNAMIC_CONNECTIONS = frozenset(
    (*_COMMON_CONNECTIONS, *_OPTIONAL_KINEMATIC,
     "plant.v -> controller.v_measured", "plant.omega -> controller.omega_measured",
     "controller.force_cmd -> plant.force_cmd", "controller.torque_cmd -> plant.torque_cmd"))

_PLANT_PARAMS = frozenset((
    "mode", "mode_code", "x0", "y0", "theta0", "v0", "omega0", "mass", "inertia", "com_offset",
    "friction_linear", "friction_angular", "feature_offset", "actuator_time_constant",
    "max_force", "max_torque", "max_linear_velocity", "max_angular_velocity",
    "disturbance_amplitude", "disturbance_rate", "disturbance_phase", "substeps"))
_CAMERA_PARAMS = frozenset((
    "preset", "preset_code", "focal_length", "scale_u", "scale_v", "principal_u", "principal_v",
    "skew_angle", "position_x", "position_y", "position_z", "roll", "pitch", "yaw", "image_width",
    "image_height", "noise_std", "noise_seed", "quantization", "latency_frames"))
_TRAJECTORY_PARAMS = frozenset((
    "shape", "shape_code", "center_u", "center_v", "amplitude_u", "amplitude_v", "angular_rate",
    "phase", "velocity_u", "velocity_v"))
_ESTIMATE_PARAMS = frozenset(
    f"{vec}_{kind}_{i}" for vec, n in (("phi_a", 8), ("phi_b", 5))
    for kind in ("initial", "lower", "upper") for i in range(1, n + 1))
_AVSKC_PARAMS = frozenset(("alpha", "adaptation_gain_a", "adaptation_gain_b")) | _ESTIMATE_PARAMS
_AVSDC_PARAMS = (frozenset(("gamma", "beta_tau", "beta_y", "adaptation_gain_a",
                            "adaptation_gain_b", "adaptation_gain_d", "velocity_estimator",
                            "velocity_estimator_code", "frame_period"))
                 | _ESTIMATE_PARAMS | frozenset(("phi_d_bounded", "phi_d_bounded_code"))
                 | frozenset(f"phi_d_{kind}_{i}" for kind in ("initial", "lower", "upper")
                             for i in range(1, 6)))


@dataclass
class SampledResult:
    """Rows at the scenario's output interval, column names as in the co-simulation's CSV."""

    time: np.ndarray
    columns: dict[str, np.ndarray]
    status: str = "ok"
    message: str = ""
    meta: dict[str, Any] = field(default_factory=dict)


def _fail(sc: Scenario, item: str, what: str) -> WmrFmuError:
    return WmrFmuError(f"{sc.where(item)}: {what} (sampled reference)")


def _check_loop(sc: Scenario) -> bool:
    """Validate that ``sc`` is the paper's loop; True for the dynamic (AVSDC) one."""
    if set(sc.instances) != set(_EXPECTED_FMUS):
        raise _fail(sc, "instances", f"needs exactly the instances {sorted(_EXPECTED_FMUS)}, "
                    f"got {sorted(sc.instances)}")
    for name, allowed in _EXPECTED_FMUS.items():
        fmu = sc.instances[name].fmu
        if fmu not in allowed:
            raise _fail(sc, f"instances.{name}.fmu", f"must be one of {list(allowed)}, got {fmu!r}")
    dynamic = sc.instances["controller"].fmu == "AvsdcController"
    got = {str(c) for c in sc.connections}
    need = DYNAMIC_CONNECTIONS if dynamic else KINEMATIC_CONNECTIONS
    allowed = need | _OPTIONAL_KINEMATIC
    missing, extra = sorted(need - got), sorted(got - allowed)
    if missing or extra:
        raise _fail(sc, "connections", f"not the paper's loop (missing {missing}, unexpected "
                    f"{extra})")
    return dynamic


def _params(sc: Scenario, name: str, known: frozenset[str]) -> dict[str, Any]:
    p = dict(sc.instances[name].parameters)
    unknown = sorted(set(p) - known)
    if unknown:
        raise _fail(sc, f"instances.{name}.parameters",
                    f"parameter(s) {unknown} not modelled; known: {sorted(known)}")
    return p


def _f(p: dict[str, Any], key: str, default: float) -> float:
    return float(p.get(key, default))


def build_plant(p: dict[str, Any]) -> PlantModel:
    """The plant exactly as the WmrPlant FMU builds it from its parameters."""
    true = RobotParameters()
    robot = RobotParameters(
        mass=_f(p, "mass", true.mass), inertia=_f(p, "inertia", true.inertia),
        com_offset=_f(p, "com_offset", true.com_offset),
        friction_linear=_f(p, "friction_linear", true.friction_linear),
        friction_angular=_f(p, "friction_angular", true.friction_angular),
        feature_offset=_f(p, "feature_offset", true.feature_offset))
    limits = ActuatorLimits(
        max_force=_f(p, "max_force", 0.0), max_torque=_f(p, "max_torque", 0.0),
        max_linear_velocity=_f(p, "max_linear_velocity", 0.0),
        max_angular_velocity=_f(p, "max_angular_velocity", 0.0))
    amplitude = _f(p, "disturbance_amplitude", 0.0)
    disturbance = (SinusoidalDisturbance(amplitude, _f(p, "disturbance_rate", 1.0),
                                         _f(p, "disturbance_phase", 0.0)) if amplitude else None)
    return PlantModel(
        robot, str(PLANT_MODE.in_parameters(p)), x0=_f(p, "x0", 0.1), y0=_f(p, "y0", 0.1),
        theta0=_f(p, "theta0", 0.0), v0=_f(p, "v0", 0.0), omega0=_f(p, "omega0", 0.0),
        actuator_time_constant=_f(p, "actuator_time_constant", 0.0), limits=limits,
        disturbance=disturbance)


def build_camera(p: dict[str, Any]) -> Camera:
    """The camera as the CameraSensor FMU builds it (preset or custom)."""
    preset = str(CAMERA_PRESET.in_parameters(p)).lower()
    base = camera_from_preset("pcc")
    width, height = _f(p, "image_width", base.image_width), _f(p, "image_height", base.image_height)
    if preset == "custom":
        intr, pose = base.intrinsics, base.pose
        return Camera(
            Intrinsics(_f(p, "focal_length", intr.focal_length), _f(p, "scale_u", intr.scale_u),
                       _f(p, "scale_v", intr.scale_v), _f(p, "principal_u", intr.principal_u),
                       _f(p, "principal_v", intr.principal_v),
                       _f(p, "skew_angle", intr.skew_angle)),
            CameraPose(tuple(_f(p, f"position_{a}", float(x))
                             for a, x in zip("xyz", pose.position, strict=True)),
                       _f(p, "roll", pose.roll), _f(p, "pitch", pose.pitch), _f(p, "yaw", pose.yaw)),
            width, height)
    chosen = camera_from_preset(preset)
    return Camera(chosen.intrinsics, chosen.pose, width, height)


def _vector(p: dict[str, Any], prefix: str, default: tuple[float, ...]) -> list[float]:
    return [float(p.get(f"{prefix}{i}", default[i - 1])) for i in range(1, len(default) + 1)]


def build_controller(p: dict[str, Any], fmu: str) -> AvskcController | AvsdcController:
    """The discrete law the controller FMU wraps, with the FMU's defaults for absent parameters."""
    est = estimates_with_factors(camera_from_preset("pcc"), RobotParameters().feature_offset,
                                 robot=RobotParameters())  # the FMUs' DEFAULT_ESTIMATES
    box_a = ParameterBox(tuple(_vector(p, "phi_a_lower_", est.box_a.lower)),
                         tuple(_vector(p, "phi_a_upper_", est.box_a.upper)), name="phi_a")
    box_b = ParameterBox(tuple(_vector(p, "phi_b_lower_", est.box_b.lower)),
                         tuple(_vector(p, "phi_b_upper_", est.box_b.upper)), name="phi_b")
    a0 = _vector(p, "phi_a_initial_", tuple(est.phi_a_initial))
    b0 = _vector(p, "phi_b_initial_", tuple(est.phi_b_initial))
    if fmu == "AvsdcController":
        d0 = RobotParameters().phi_d_values()
        box_d = None
        if PHI_D_BOUNDED.in_parameters(p):
            box_d = ParameterBox(tuple(_vector(p, "phi_d_lower_", tuple(0.6 * x for x in d0))),
                                 tuple(_vector(p, "phi_d_upper_", tuple(1.3 * x for x in d0))),
                                 name="phi_d")
        g = AvsdcGains()
        gains = AvsdcGains(_f(p, "gamma", g.gamma), _f(p, "beta_tau", g.beta_tau),
                           _f(p, "beta_y", g.beta_y), _f(p, "adaptation_gain_a", g.adaptation_gain_a),
                           _f(p, "adaptation_gain_b", g.adaptation_gain_b),
                           _f(p, "adaptation_gain_d", g.adaptation_gain_d))
        return AvsdcController(gains, box_a, box_b, a0, b0,
                               _vector(p, "phi_d_initial_", tuple(est.phi_d_initial)),
                               velocity_estimator=str(VELOCITY_ESTIMATOR.in_parameters(p)),
                               frame_period=_f(p, "frame_period", 0.0), box_d=box_d)
    k = AvskcGains()
    gains_k = AvskcGains(_f(p, "alpha", k.alpha), _f(p, "adaptation_gain_a", k.adaptation_gain_a),
                         _f(p, "adaptation_gain_b", k.adaptation_gain_b))
    return AvskcController(gains_k, box_a, box_b, a0, b0, adapt=fmu == "AvskcController")


class _Columns:
    """Recorded rows: name → list of floats."""

    def __init__(self) -> None:
        self.data: dict[str, list[float]] = {}

    def put(self, name: str, value: float) -> None:
        self.data.setdefault(name, []).append(float(value))


def simulate_sampled(sc: Scenario, *, plant_refine: int = 1,
                     on_row: Callable[[float], None] | None = None) -> SampledResult:
    """Run the scenario's loop monolithically (see the module docstring).

    A failure of the loop (singular N̂, non-positive estimated depth, non-finite plant state)
    ends the run: the result keeps every row before it, with ``status = "diverged"``.
    """
    if plant_refine < 1:
        raise WmrFmuError(f"plant refinement must be >= 1, got {plant_refine!r}")
    sc = with_enumeration_codes(sc)  # FMI 3.0: preset_code = "upcc" as the master sets it
    dynamic = _check_loop(sc)
    pp = _params(sc, "plant", _PLANT_PARAMS)
    cp = _params(sc, "camera", _CAMERA_PARAMS)
    tp = _params(sc, "trajectory", _TRAJECTORY_PARAMS)
    ctl_fmu = sc.instances["controller"].fmu
    kp = _params(sc, "controller", _AVSDC_PARAMS if dynamic else _AVSKC_PARAMS)
    try:
        mode = str(PLANT_MODE.in_parameters(pp))
    except ValueError as exc:
        raise _fail(sc, "instances.plant.parameters.mode", str(exc)) from None
    if mode != ("dynamic" if dynamic else "kinematic"):
        raise _fail(sc, "instances.plant.parameters.mode",
                    f"{ctl_fmu} needs the plant in {'dynamic' if dynamic else 'kinematic'} mode")
    try:
        cam = build_camera(cp)
    except ValueError as exc:  # preset / preset_code, a pose or intrinsic not a number
        raise _fail(sc, "instances.camera.parameters", str(exc)) from None
    try:
        plant = build_plant(pp)
        traj = trajectory_from_shape(str(TRAJECTORY_SHAPE.in_parameters(tp)),
                                     **{k: float(v) for k, v in tp.items()
                                        if k not in ("shape", "shape_code")})
        law = build_controller(kp, ctl_fmu)
    except ValueError as exc:
        raise WmrFmuError(f"{sc.path}: {exc} (sampled reference)") from None
    substeps = int(pp.get("substeps", 1)) * plant_refine
    noise_std, quant = _f(cp, "noise_std", 0.0), _f(cp, "quantization", 0.0)
    rng = random.Random(int(cp.get("noise_seed", 0)))
    latency = int(cp.get("latency_frames", 0))
    history: deque[tuple[float, float, bool, float]] = deque(maxlen=latency)

    def draw() -> tuple[float, float]:
        return (rng.gauss(0.0, noise_std), rng.gauss(0.0, noise_std)) if noise_std > 0 else (0.0, 0.0)

    tb = sc.time_base
    st = {n: tb.step_ticks[n] for n in sc.instances}
    h = {n: float(sc.instances[n].step) for n in sc.instances}
    start, stop, out_every = tb.start_ticks, tb.stop_ticks, tb.output_ticks
    cols = _Columns()
    put = cols.put
    frame_noise = draw()
    last_visible = (0.0, 0.0)
    cam_out = (0.0, 0.0, False, 0.0)
    traj_time = tb.seconds(start)
    yd, yd_dot, yd_ddot = traj.evaluate(traj_time)
    held = (0.0, 0.0)
    ctl_log: tuple[Any, ...] | None = None
    status, message = "ok", ""
    for k in range(start, stop + 1):
        rel = k - start
        due = {n for n, s in st.items() if rel % s == 0}
        if not due and rel % out_every:
            continue
        t = tb.seconds(k)
        xb, yb, theta, vel, omega = plant.state
        try:
            # (1) state-only outputs at t: plant state, trajectory at its clock (FMU time sum)
            # (2) feed-through in dependency order: camera, then controller
            if "camera" in due:
                xp, yp = plant.feature_point()
                u, v, depth, visible = cam.observe(xp, yp, frame_noise, quant)
                live = (u, v, True, depth) if visible else (*last_visible, False, depth)
                frames = [*history, live]
                cam_out = frames[max(0, len(frames) - 1 - latency)]
            if "controller" in due:
                y = (cam_out[0], cam_out[1])
                if cam_out[2]:
                    if dynamic:
                        sample = law.evaluate(y, yd, yd_dot, yd_ddot, theta, xb, yb, vel, omega)
                        ctl_log = (sample.terms.force, sample.terms.torque, sample.image_error,
                                   sample.terms.depth_estimate, list(law.phi_a), list(law.phi_b),
                                   list(law.phi_d), sample.y_dot)
                    else:
                        vc, wc, z_hat = law.evaluate(y, yd, yd_dot, theta, xb, yb)
                        ctl_log = (vc, wc, (y[0] - yd[0], y[1] - yd[1]), z_hat,
                                   list(law.phi_a), list(law.phi_b), None, None)
                elif ctl_log is None:
                    ctl_log = (*held, (0.0, 0.0), 0.0, list(law.phi_a), list(law.phi_b),
                               list(law.phi_d) if dynamic else None, (0.0, 0.0))
            if rel % out_every == 0:
                _record(put, t, cam_out, yd, yd_dot, yd_ddot, plant, ctl_log, dynamic)
                if on_row is not None:
                    on_row(t)
            if k == stop:
                break
            # steps: camera, controller, then plant, trajectory
            if "camera" in due:
                if live[2]:
                    last_visible = (live[0], live[1])
                if latency:
                    history.append(live)
                frame_noise = draw()
            if "controller" in due and cam_out[2]:
                y = (cam_out[0], cam_out[1])
                if dynamic:
                    held = law.step(h["controller"], y, yd, yd_dot, yd_ddot, theta, xb, yb, vel,
                                    omega)
                else:
                    held = law.step(h["controller"], y, yd, yd_dot, theta, xb, yb)
            if "plant" in due:
                plant.step(h["plant"], held[0], held[1], 0.0, 0.0, substeps=substeps, t=t)
                if not all(math.isfinite(x) for x in plant.state):
                    raise ValueError(f"plant state not finite at t = {t + h['plant']!r}")
            if "trajectory" in due:
                traj_time = t + h["trajectory"]
                yd, yd_dot, yd_ddot = traj.evaluate(traj_time)
        except (ValueError, OverflowError, ZeroDivisionError) as exc:
            status, message = "diverged", f"t = {t!r}: {exc}"
            break
    n = len(cols.data.get("time", []))
    columns = {name: np.asarray(vals[:n]) for name, vals in cols.data.items() if name != "time"}
    meta = {"scenario": sc.name, "plant_refine": plant_refine, "plant_substeps": substeps,
            "coupling": "sampled-data loop (derived Gauss-Seidel schedule)"}
    return SampledResult(np.asarray(cols.data.get("time", [])), columns, status, message, meta)


def _record(put: Callable[[str, float], None], t: float, cam_out: tuple[float, float, bool, float],
            yd: tuple[float, float], yd_dot: tuple[float, float], yd_ddot: tuple[float, float],
            plant: PlantModel, ctl_log: tuple[Any, ...] | None, dynamic: bool) -> None:
    put("time", t)
    put("camera.u", cam_out[0])
    put("camera.v", cam_out[1])
    put("camera.visible", 1.0 if cam_out[2] else 0.0)
    put("camera.depth", cam_out[3])
    for name, val in zip(("u_d", "v_d", "u_d_dot", "v_d_dot", "u_d_ddot", "v_d_ddot"),
                         (*yd, *yd_dot, *yd_ddot), strict=True):
        put(f"trajectory.{name}", val)
    xb, yb, theta, v, omega = plant.state
    xp, yp = plant.feature_point()
    for name, val in zip(("x_b", "y_b", "theta", "v", "omega", "x_p", "y_p"),
                         (xb, yb, theta, v, omega, xp, yp), strict=True):
        put(f"plant.{name}", val)
    if ctl_log is None:
        return
    c1, c2, err, depth, pa, pb, pd, ydot = ctl_log
    put("controller.force_cmd" if dynamic else "controller.v_cmd", c1)
    put("controller.torque_cmd" if dynamic else "controller.omega_cmd", c2)
    put("controller.image_error_u", err[0])
    put("controller.image_error_v", err[1])
    put("controller.image_error_norm", math.hypot(err[0], err[1]))
    put("controller.depth_estimate", depth)
    for i, x in enumerate(pa, 1):
        put(f"controller.phi_a_{i}", x)
    for i, x in enumerate(pb, 1):
        put(f"controller.phi_b_{i}", x)
    if pd is not None:
        for i, x in enumerate(pd, 1):
            put(f"controller.phi_d_{i}", x)
        put("controller.image_velocity_u", ydot[0])
        put("controller.image_velocity_v", ydot[1])
