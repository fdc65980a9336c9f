"""Monolithic closed-loop reference simulation (scipy ``solve_ivp``, tight tolerances).

The ground truth that co-simulations are measured against: plant, camera, trajectory and
controller in one ODE, the controller in continuous time with the true image velocity (what a
perfect, infinitely fast sensor would give). The experiments are the scenario files
(:mod:`wmr_fmu.reference_cases`): the paper's Section 5 (PCC, UPCC, TLC, TCC) plus the
printed-gain UPCC case, which diverges (see math notes), or any scenario file of our FMUs.

Result columns use the co-simulation names (``camera.u``, ``trajectory.u_d``, ``plant.theta``,
``controller.v_cmd`` …) so the two can be compared column by column.
"""

from __future__ import annotations

import csv
import itertools
import json
import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from .atomic import replacing, write_atomic
from .errors import WmrFmuError
from .model.avsdc import AvsdcGains, avsdc_terms
from .model.avskc import AvskcGains, SingularInteractionError, avskc_rhs
from .model.camera import Camera
from .model.projection import ParameterBox, project_rates
from .model.regressors import depth_estimate
from .model.robot import (
    ActuatorLimits,
    PlantModel,
    RobotParameters,
    feature_point,
    sinusoidal_disturbance,
)
from .model.settings import EstimateSettings, estimates_with_factors
from .model.trajectory import Trajectory


@dataclass(frozen=True)
class ReferenceScenario:
    """One closed loop: which controller, camera, trajectory, robot, gains and initial state."""

    name: str
    controller: str  # "avskc" (kinematic plant) or "avsdc" (dynamic plant)
    camera: Camera
    trajectory: Trajectory
    robot: RobotParameters = field(default_factory=RobotParameters)
    avskc_gains: AvskcGains = field(default_factory=AvskcGains)
    avsdc_gains: AvsdcGains = field(default_factory=AvsdcGains)
    estimates: EstimateSettings | None = None
    disturbance_amplitude: float = 0.0
    disturbance_rate: float = 1.0
    disturbance_phase: float = 0.0
    max_force: float = 0.0  # actuator limits of the dynamic plant (0 = unlimited, the paper)
    max_torque: float = 0.0
    phi_d_box: ParameterBox | None = None  # project φ̂_d (beyond the paper; None = free, (48))
    x0: float = 0.1
    y0: float = 0.1
    theta0: float = 0.0
    stop_time: float = 20.0
    output_interval: float = 0.01
    description: str = ""

    def resolved_estimates(self) -> EstimateSettings:
        if self.estimates is not None:
            return self.estimates
        return estimates_with_factors(self.camera, self.robot.feature_offset, robot=self.robot)


class _ShippedReferences(Mapping[str, ReferenceScenario]):
    """The shipped cases (``pcc``, ``upcc``, ``upcc-printed``, ``tlc``, ``tcc``), each read from
    ``scenarios/NAME.toml`` on first use (:mod:`wmr_fmu.reference_cases`)."""

    def __getitem__(self, name: str) -> ReferenceScenario:
        from .reference_cases import REFERENCE_CASES, load_reference_case

        if name not in REFERENCE_CASES:
            raise KeyError(name)
        return load_reference_case(name)

    def __iter__(self) -> Iterator[str]:
        from .reference_cases import REFERENCE_CASES

        return iter(REFERENCE_CASES)

    def __len__(self) -> int:
        from .reference_cases import REFERENCE_CASES

        return len(REFERENCE_CASES)


REFERENCE_SCENARIOS: Mapping[str, ReferenceScenario] = _ShippedReferences()


def get_scenario(name: str) -> ReferenceScenario:
    """A shipped case by name, or the reference of a scenario file (a path ending in .toml)."""
    from .reference_cases import load_reference_case

    return load_reference_case(name)


@dataclass
class ReferenceResult:
    scenario: ReferenceScenario
    time: np.ndarray
    columns: dict[str, np.ndarray]
    status: str = "ok"
    message: str = ""

    def image_error_norm(self) -> np.ndarray:
        return self.columns["controller.image_error_norm"]


def _avskc_rhs_factory(sc: ReferenceScenario, est: EstimateSettings):
    cam, traj, gains = sc.camera, sc.trajectory, sc.avskc_gains
    d = sc.robot.feature_offset

    def rhs(t: float, x: np.ndarray) -> np.ndarray:
        xb, yb, theta = x[0], x[1], x[2]
        pa, pb = x[3:11], x[11:16]
        xp, yp = feature_point(xb, yb, theta, d)
        u, v, _ = cam.project(xp, yp)
        yd, ydd, _ = traj.evaluate(t)
        (vc, wc), ra, rb, _ = avskc_rhs(pa, pb, (u, v), yd, ydd, theta, xb, yb, gains,
                                        est.box_a, est.box_b)
        out = np.empty(16)
        out[0] = vc * math.cos(theta)
        out[1] = vc * math.sin(theta)
        out[2] = wc
        out[3:11] = ra
        out[11:16] = rb
        return out

    x0 = np.concatenate([[sc.x0, sc.y0, sc.theta0], est.phi_a_initial, est.phi_b_initial])
    return rhs, x0


def _avsdc_rhs_factory(sc: ReferenceScenario, est: EstimateSettings):
    cam, traj, gains, robot = sc.camera, sc.trajectory, sc.avsdc_gains, sc.robot
    d = robot.feature_offset
    ma = robot.mass * robot.com_offset
    amp, rate, phase = sc.disturbance_amplitude, sc.disturbance_rate, sc.disturbance_phase
    box_d = sc.phi_d_box
    saturate = PlantModel(robot, "dynamic", limits=ActuatorLimits(
        max_force=sc.max_force, max_torque=sc.max_torque)).saturated_inputs

    def rhs(t: float, x: np.ndarray) -> np.ndarray:
        xb, yb, theta, v, w = x[0], x[1], x[2], x[3], x[4]
        pa, pb, pd = x[5:13], x[13:18], x[18:23]
        xp, yp = feature_point(xb, yb, theta, d)
        u, vv, z = cam.project(xp, yp)
        n = cam.interaction_matrix((u, vv), theta, d)
        y_dot = (n[0, 0] * v + n[0, 1] * w) / z, (n[1, 0] * v + n[1, 1] * w) / z
        yd, ydd, yddd = traj.evaluate(t)
        terms = avsdc_terms(pa, pb, pd, (u, vv), y_dot, yd, ydd, yddd, theta, xb, yb, v, w,
                            gains, est.box_a, est.box_b)
        f1, f2 = sinusoidal_disturbance(t, amp, rate, phase) if amp else (0.0, 0.0)
        force, torque = saturate(terms.force, terms.torque)
        out = np.empty(23)
        out[0] = v * math.cos(theta)
        out[1] = v * math.sin(theta)
        out[2] = w
        out[3] = (force + f1 + ma * w * w - robot.friction_linear * v) / robot.mass
        out[4] = (torque + f2 - ma * w * v - robot.friction_angular * w) / robot.rotational_inertia
        out[5:13] = terms.rates_a
        out[13:18] = terms.rates_b
        if box_d is None:
            out[18:23] = terms.rates_d
        else:
            out[18:23] = project_rates(pd, terms.rates_d, box_d)[0]
        return out

    x0 = np.concatenate([[sc.x0, sc.y0, sc.theta0, 0.0, 0.0], est.phi_a_initial,
                         est.phi_b_initial, est.phi_d_initial])
    return rhs, x0


def solve_ivp(*args: Any, **kwargs: Any) -> Any:
    """``scipy.integrate.solve_ivp``, imported on first use: a co-simulation never needs scipy
    (``wmr-fmu run`` imports this module only for the help of ``wmr-fmu reference``)."""
    from scipy.integrate import solve_ivp as scipy_solve_ivp

    return scipy_solve_ivp(*args, **kwargs)


def simulate(
    scenario: ReferenceScenario,
    *,
    output_interval: float | None = None,
    rtol: float = 1e-9,
    atol: float = 1e-9,
    stop_time: float | None = None,
) -> ReferenceResult:
    """Integrate the closed loop and evaluate every logged signal on the output grid.

    A divergence (the estimated interaction matrix turning singular, or the feature point
    leaving the front of the camera) ends the run early: the result then holds every output
    point before the failure, with ``status = "diverged"`` and the reason in ``message``.
    """
    sc = scenario if stop_time is None else replace(scenario, stop_time=stop_time)
    if not sc.stop_time > 0.0:
        raise WmrFmuError(f"reference {sc.name}: stop time must be > 0, got {sc.stop_time!r}")
    est = sc.resolved_estimates()
    sc.camera.require_in_front(sc.x0, sc.y0)
    if sc.controller == "avskc":
        rhs, x0 = _avskc_rhs_factory(sc, est)
        method = "DOP853"
    elif sc.controller == "avsdc":
        rhs, x0 = _avsdc_rhs_factory(sc, est)
        method = "LSODA"  # the continuous AVSDC loop is stiff (eigenvalues ~7e3 1/s)
    else:
        raise WmrFmuError(f"reference {sc.name}: unknown controller {sc.controller!r}")
    if output_interval is None:
        output_interval = sc.output_interval
    if not output_interval > 0.0:
        raise WmrFmuError(f"reference {sc.name}: output interval must be > 0, got {output_interval!r}")
    n_out = round(sc.stop_time / output_interval) + 1
    t_eval = np.arange(n_out) * output_interval
    status, message = "ok", ""
    try:
        sol = solve_ivp(rhs, (0.0, t_eval[-1]), x0, method=method, t_eval=t_eval,
                        rtol=rtol, atol=atol)
        times, states = sol.t, sol.y.T
        if sol.status != 0:
            status, message = "failed", sol.message
    except (SingularInteractionError, ValueError) as exc:
        status, message = "diverged", str(exc)
        times, states = _integrate_until_failure(rhs, x0, t_eval, method, rtol, atol)
    result = ReferenceResult(sc, times, _signals(sc, est, times, states), status, message)
    return result


def _integrate_until_failure(rhs, x0, t_eval, method, rtol, atol):
    """Integrate output interval by output interval and keep everything before the failure."""
    times, states = [t_eval[0]], [np.asarray(x0, float)]
    x = np.asarray(x0, float)
    for t0, t1 in itertools.pairwise(t_eval):
        try:
            sol = solve_ivp(rhs, (t0, t1), x, method=method, rtol=rtol, atol=atol)
        except (SingularInteractionError, ValueError):
            break
        if sol.status != 0 or not np.all(np.isfinite(sol.y[:, -1])):
            break
        x = sol.y[:, -1]
        # Check that the signals are still defined at the new point.
        try:
            rhs(t1, x)
        except (SingularInteractionError, ValueError):
            break
        times.append(t1)
        states.append(x)
    return np.asarray(times), np.asarray(states)


def _signals(sc: ReferenceScenario, est: EstimateSettings, times: np.ndarray,
             states: np.ndarray) -> dict[str, np.ndarray]:
    cam, traj, robot = sc.camera, sc.trajectory, sc.robot
    d = robot.feature_offset
    n = len(times)
    cols: dict[str, list[float]] = {}

    def put(name: str, value: float) -> None:
        cols.setdefault(name, []).append(float(value))

    for k in range(n):
        t, x = float(times[k]), states[k]
        xb, yb, theta = x[0], x[1], x[2]
        xp, yp = feature_point(xb, yb, theta, d)
        u, v, z = cam.project(xp, yp)
        yd, ydd, yddd = traj.evaluate(t)
        put("camera.u", u)
        put("camera.v", v)
        put("camera.depth", z)
        for name, val in zip(("u_d", "v_d", "u_d_dot", "v_d_dot", "u_d_ddot", "v_d_ddot"),
                             (*yd, *ydd, *yddd), strict=True):
            put(f"trajectory.{name}", val)
        if sc.controller == "avskc":
            pa, pb = x[3:11], x[11:16]
            (vc, wc), _, _, active = avskc_rhs(pa, pb, (u, v), yd, ydd, theta, xb, yb,
                                               sc.avskc_gains, est.box_a, est.box_b)
            vel = (vc, wc)
            put("controller.v_cmd", vc)
            put("controller.omega_cmd", wc)
            pd = None
        else:
            vel = (x[3], x[4])
            pa, pb, pd = x[5:13], x[13:18], x[18:23]
            nmat = cam.interaction_matrix((u, v), theta, d)
            y_dot = ((nmat[0, 0] * vel[0] + nmat[0, 1] * vel[1]) / z,
                     (nmat[1, 0] * vel[0] + nmat[1, 1] * vel[1]) / z)
            terms = avsdc_terms(pa, pb, pd, (u, v), y_dot, yd, ydd, yddd, theta, xb, yb,
                                vel[0], vel[1], sc.avsdc_gains, est.box_a, est.box_b)
            active = terms.projection_active
            put("controller.force_cmd", terms.force)
            put("controller.torque_cmd", terms.torque)
            put("controller.image_velocity_u", y_dot[0])
            put("controller.image_velocity_v", y_dot[1])
            put("controller.image_velocity_error_u", y_dot[0] - ydd[0])
            put("controller.image_velocity_error_v", y_dot[1] - ydd[1])
        for name, val in zip(("x_b", "y_b", "theta", "v", "omega", "x_p", "y_p"),
                             (xb, yb, theta, vel[0], vel[1], xp, yp), strict=True):
            put(f"plant.{name}", val)
        put("controller.image_error_u", u - yd[0])
        put("controller.image_error_v", v - yd[1])
        put("controller.image_error_norm", math.hypot(u - yd[0], v - yd[1]))
        put("controller.depth_estimate", depth_estimate(pb, theta, xb, yb))
        for i, val in enumerate(pa, 1):
            put(f"controller.phi_a_{i}", val)
        for i, val in enumerate(pb, 1):
            put(f"controller.phi_b_{i}", val)
        if pd is not None:
            for i, val in enumerate(pd, 1):
                put(f"controller.phi_d_{i}", val)
        put("controller.projection_active", 1.0 if active else 0.0)
    return {name: np.asarray(vals) for name, vals in cols.items()}


def summarize(result: ReferenceResult) -> dict[str, object]:
    """Image-error norm at t = 1, 2.5, 5, 10 s, settling time below 1 px, peak commands."""
    sc = result.scenario
    return summarize_columns(sc.name, sc.description, sc.controller, result.status,
                             result.message, result.time, result.columns)


def summarize_columns(
    name: str, description: str, controller: str, status: str, message: str, t: np.ndarray,
    columns: dict[str, np.ndarray],
) -> dict[str, object]:
    """The summary of :func:`summarize` for any result given as time and columns."""
    err = columns.get("controller.image_error_norm", np.zeros(0))
    summary: dict[str, object] = {
        "scenario": name,
        "description": description,
        "controller": controller,
        "status": status,
        "message": message,
        "stop_time": float(t[-1]) if len(t) else 0.0,
    }
    at = {}
    for probe in (1.0, 2.5, 5.0, 10.0):
        idx = np.nonzero(np.isclose(t, probe, atol=1e-9))[0]
        at[f"{probe:g}"] = float(err[idx[0]]) if len(idx) else None
    summary["image_error_norm_at"] = at
    summary["settling_time_1px"] = settling_time(t, err, 1.0)
    peaks = {}
    for col in ("controller.v_cmd", "controller.omega_cmd", "controller.force_cmd",
                "controller.torque_cmd"):
        if col in columns and len(columns[col]):
            peaks[col] = float(np.max(np.abs(columns[col])))
    summary["peak_commands"] = peaks
    summary["final_image_error_norm"] = float(err[-1]) if len(err) else None
    return summary


def settling_time(t: np.ndarray, err: np.ndarray, threshold: float) -> float | None:
    """First time after which ``err`` stays below ``threshold`` until the end (None if never)."""
    above = np.nonzero(err >= threshold)[0]
    if len(err) == 0:
        return None
    if len(above) == 0:
        return float(t[0])
    last = above[-1]
    if last == len(err) - 1:
        return None
    return float(t[last + 1])


def write_csv_atomic(path: Path, time: np.ndarray, columns: dict[str, np.ndarray]) -> None:
    """CSV with a quoted header, first column ``time`` (the FMI cross-check format), atomically."""
    names = list(columns)
    data = np.column_stack([time, *[columns[n] for n in names]]) if len(time) else np.zeros((0, 1))
    with replacing(path) as tmp, open(tmp, "w", newline="") as fh:
        writer = csv.writer(fh, quoting=csv.QUOTE_NONNUMERIC, lineterminator="\n")
        writer.writerow(["time", *names])
        for row in data:
            fh.write(",".join(repr(float(v)) for v in row) + "\n")


def write_json_atomic(path: Path, payload: dict[str, object]) -> None:
    write_atomic(path, json.dumps(payload, indent=2) + "\n")


def write_result(result: ReferenceResult, out_dir: Path) -> dict[str, object]:
    """Write ``out_dir/result.csv`` and ``out_dir/summary.json``; return the summary."""
    out_dir = Path(out_dir)
    write_csv_atomic(out_dir / "result.csv", result.time, result.columns)
    summary = summarize(result)
    write_json_atomic(out_dir / "summary.json", summary)
    return summary
