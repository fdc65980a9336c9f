"""Lyapunov identities of Theorems 1 and 2 with the corrected adaptation signs (math notes).

Pointwise: V̇_k of (29) equals −α|Δy|² (31) and V̇_D of (52) equals
−β_τ|r_τ|² − β_y ẑ²|r_y|² − r_τᵀ F r_τ + r_τᵀ f (55) while no bound is active. Along the
integrated closed loop: V is non-increasing and V(t) − V(0) = −∫ α|Δy|² to integration accuracy.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from wmr_fmu.model.avsdc import AvsdcGains, avsdc_terms
from wmr_fmu.model.avskc import AvskcGains, avskc_rhs
from wmr_fmu.model.camera import camera_from_preset
from wmr_fmu.model.projection import ParameterBox
from wmr_fmu.model.robot import RobotParameters, dynamics_acceleration, feature_point
from wmr_fmu.model.settings import estimates_with_factors, nominal_phi
from wmr_fmu.model.trajectory import Circle
from wmr_fmu.reference import ReferenceScenario, _avsdc_rhs_factory, _avskc_rhs_factory

ROBOT = RobotParameters()
D = ROBOT.feature_offset
FACTORS_A = (0.85, 1.1, 0.9, 1.15, 0.95, 0.88, 1.05, 0.92)
FACTORS_B = (0.9, 1.1, 0.95, 1.08, 0.93)


def wide_box(n: int, name: str) -> ParameterBox:
    return ParameterBox((-1e9,) * n, (1e9,) * n, name)


def avskc_v_dot(cam, pa_hat, pb_hat, xb, yb, theta, t, gains, box_a, box_b):
    """(V̇_k, −α|Δy|², any bound active) at one state, from the true plant and camera."""
    pa, pb = nominal_phi(cam, D)
    traj = Circle()
    xp, yp = feature_point(xb, yb, theta, D)
    u, v, z = cam.project(xp, yp)
    y = np.array([u, v])
    yd, ydd, _ = (np.array(a) for a in traj.evaluate(t))
    (vc, wc), ra, rb, active = avskc_rhs(pa_hat, pb_hat, y, yd, ydd, theta, xb, yb, gains,
                                         box_a, box_b)
    tau = np.array([vc, wc])
    n = cam.interaction_matrix(y, theta, D)
    y_dot = n @ tau / z
    c, s = math.cos(theta), math.sin(theta)
    z_dot = cam.floor_matrix[2] @ np.array([[c, -D * s], [s, D * c]]) @ tau
    e = y - yd
    e_dot = y_dot - ydd
    v_dot = (e @ (z * e_dot + 0.5 * z_dot * e)
             - gains.adaptation_gain_a * (pa - pa_hat) @ np.asarray(ra)
             - gains.adaptation_gain_b * (pb - pb_hat) @ np.asarray(rb))
    return v_dot, -gains.alpha * (e @ e), active


@pytest.mark.parametrize("preset", ["pcc", "upcc"])
def test_avskc_lyapunov_derivative_pointwise(preset: str) -> None:
    cam = camera_from_preset(preset)
    pa, pb = nominal_phi(cam, D)
    gains = AvskcGains(adaptation_gain_b=1e8)
    rng = np.random.default_rng(1)
    for _ in range(100):
        pa_hat = pa * rng.uniform(0.7, 1.25, 8)
        pb_hat = pb * rng.uniform(0.7, 1.25, 5)
        xb, yb = rng.uniform(0, 0.4, 2)
        theta = rng.uniform(-math.pi, math.pi)
        t = rng.uniform(0, 10)
        v_dot, expected, _ = avskc_v_dot(cam, pa_hat, pb_hat, xb, yb, theta, t, gains,
                                         wide_box(8, "phi_a"), wide_box(5, "phi_b"))
        assert v_dot == pytest.approx(expected, rel=1e-8, abs=1e-9)


def test_avskc_printed_minus_sign_breaks_the_identity() -> None:
    """With the paper's printed minus in (27)-(28) V̇_k ≠ −α|Δy|²: our sign is the one that works."""
    cam = camera_from_preset("upcc")
    pa, pb = nominal_phi(cam, D)
    gains = AvskcGains(adaptation_gain_b=1e8)
    pa_hat, pb_hat = pa * np.array(FACTORS_A), pb * np.array(FACTORS_B)
    traj = Circle()
    xb, yb, theta, t = 0.1, 0.1, 0.0, 0.0
    xp, yp = feature_point(xb, yb, theta, D)
    u, v, z = cam.project(xp, yp)
    y = np.array([u, v])
    yd, ydd, _ = (np.array(a) for a in traj.evaluate(t))
    (vc, wc), ra, rb, _ = avskc_rhs(pa_hat, pb_hat, y, yd, ydd, theta, xb, yb, gains,
                                    wide_box(8, "a"), wide_box(5, "b"))
    tau = np.array([vc, wc])
    c, s = math.cos(theta), math.sin(theta)
    z_dot = cam.floor_matrix[2] @ np.array([[c, -D * s], [s, D * c]]) @ tau
    e, e_dot = y - yd, cam.interaction_matrix(y, theta, D) @ tau / z - ydd
    kin = e @ (z * e_dot + 0.5 * z_dot * e)
    printed = kin + gains.adaptation_gain_a * (pa - pa_hat) @ np.asarray(ra) \
        + gains.adaptation_gain_b * (pb - pb_hat) @ np.asarray(rb)
    expected = -gains.alpha * (e @ e)
    assert abs(printed - expected) > 0.5 * abs(expected)


@pytest.mark.parametrize("preset", ["pcc", "upcc"])
def test_avskc_lyapunov_along_closed_loop(preset: str) -> None:
    cam = camera_from_preset(preset)
    est = estimates_with_factors(cam, D, FACTORS_A, FACTORS_B)
    sc = ReferenceScenario(preset, "avskc", cam, Circle(),
                           avskc_gains=AvskcGains(adaptation_gain_b=1e8), estimates=est)
    rhs, x0 = _avskc_rhs_factory(sc, est)
    t_grid = np.linspace(0.0, 3.0, 3001)
    sol = solve_ivp(rhs, (0, 3.0), x0, method="DOP853", t_eval=t_grid, rtol=1e-11, atol=1e-11)
    assert sol.status == 0
    pa, pb = nominal_phi(cam, D)
    g = sc.avskc_gains
    values, dissipation = [], []
    for t, x in zip(sol.t, sol.y.T, strict=True):
        xb, yb, theta = x[:3]
        u, v, z = cam.project(*feature_point(xb, yb, theta, D))
        yd = np.array(Circle().evaluate(t)[0])
        e = np.array([u, v]) - yd
        dpa, dpb = pa - x[3:11], pb - x[11:16]
        values.append(0.5 * z * e @ e + 0.5 * g.adaptation_gain_a * dpa @ dpa
                      + 0.5 * g.adaptation_gain_b * dpb @ dpb)
        dissipation.append(g.alpha * e @ e)
        # the identity holds only while no bound is active: the run must stay inside the boxes
        inside_a = all(lo < p < hi for p, lo, hi in zip(x[3:11], est.box_a.lower, est.box_a.upper,
                                                        strict=True) if lo != hi)
        assert inside_a and est.box_b.contains(x[11:16])
    values = np.array(values)
    assert np.all(np.diff(values) <= 1e-9 * values[0])
    integral = np.concatenate([[0.0], np.cumsum(0.5 * (np.array(dissipation[1:])
                                                       + np.array(dissipation[:-1])) * np.diff(sol.t))])
    drop = values[0] - values
    assert np.max(np.abs(drop - integral)) <= 1e-4 * values[0]


def avsdc_state_v_dot(cam, x, t, gains, f_amp=0.0):
    """(V̇_D, expected (55), τ̇_r) at one state of the continuous AVSDC loop."""
    xb, yb, theta, v, w = x[:5]
    pa_hat, pb_hat, pd_hat = x[5:13], x[13:18], x[18:23]
    pa, pb = nominal_phi(cam, D)
    pd = ROBOT.phi_d()
    u, vv, z = cam.project(*feature_point(xb, yb, theta, D))
    y = np.array([u, vv])
    tau = np.array([v, w])
    y_dot = cam.interaction_matrix(y, theta, D) @ tau / z
    yd, ydd, yddd = Circle().evaluate(t)
    terms = avsdc_terms(pa_hat, pb_hat, pd_hat, y, y_dot, yd, ydd, yddd, theta, xb, yb, v, w,
                        gains, wide_box(8, "a"), wide_box(5, "b"))
    f = np.array([f_amp * math.sin(t), f_amp * math.cos(t)])
    tau_dot = np.array(dynamics_acceleration(ROBOT, v, w, terms.force, terms.torque, *f))
    r_tau = np.array(terms.r_tau)
    r_tau_dot = tau_dot - np.array(terms.tau_r_dot)
    v_dot = (r_tau @ ROBOT.inertia_matrix() @ r_tau_dot
             - gains.adaptation_gain_a * (pa - pa_hat) @ np.asarray(terms.rates_a)
             - gains.adaptation_gain_b * (pb - pb_hat) @ np.asarray(terms.rates_b)
             - gains.adaptation_gain_d * (pd - pd_hat) @ np.asarray(terms.rates_d))
    r_y = np.array(terms.r_y)
    expected = (-gains.beta_tau * r_tau @ r_tau
                - gains.beta_y * terms.depth_estimate**2 * r_y @ r_y
                - r_tau @ ROBOT.friction_matrix() @ r_tau + r_tau @ f)
    return v_dot, expected, np.array(terms.tau_r_dot), terms


@pytest.mark.parametrize("f_amp", [0.0, 3.0])
def test_avsdc_lyapunov_derivative_pointwise(f_amp: float) -> None:
    cam = camera_from_preset("upcc")
    pa, pb = nominal_phi(cam, D)
    gains = AvsdcGains(adaptation_gain_b=1e8)
    rng = np.random.default_rng(2)
    for _ in range(100):
        x = np.concatenate([
            rng.uniform(0, 0.4, 2), [rng.uniform(-math.pi, math.pi)], rng.normal(size=2) * 0.5,
            pa * rng.uniform(0.7, 1.25, 8), pb * rng.uniform(0.7, 1.25, 5),
            ROBOT.phi_d() * rng.uniform(0.5, 1.5, 5),
        ])
        v_dot, expected, _, _ = avsdc_state_v_dot(cam, x, rng.uniform(0, 10), gains, f_amp)
        assert v_dot == pytest.approx(expected, rel=1e-7, abs=1e-7)


def test_avsdc_tau_r_dot_is_the_time_derivative_of_tau_r() -> None:
    """τ̇_r of (42, corrected) equals d/dt τ_r along the closed loop (central difference)."""
    cam = camera_from_preset("upcc")
    robot = ROBOT
    est = estimates_with_factors(cam, D, FACTORS_A, FACTORS_B, robot=robot)
    gains = AvsdcGains(adaptation_gain_b=1e8)
    sc = ReferenceScenario("tcc", "avsdc", cam, Circle(), avsdc_gains=gains, estimates=est,
                           disturbance_amplitude=3.0)
    rhs, x0 = _avsdc_rhs_factory(sc, est)
    sol = solve_ivp(rhs, (0, 0.6), x0, method="LSODA", dense_output=True, rtol=1e-12, atol=1e-12)
    h = 1e-5
    for t in (0.2, 0.4, 0.55):
        _, _, trd, _ = avsdc_state_v_dot(cam, sol.sol(t), t, gains, 3.0)
        tr_plus = avsdc_state_v_dot(cam, sol.sol(t + h), t + h, gains, 3.0)[3].tau_r
        tr_minus = avsdc_state_v_dot(cam, sol.sol(t - h), t - h, gains, 3.0)[3].tau_r
        fd = (np.array(tr_plus) - np.array(tr_minus)) / (2 * h)
        assert np.allclose(trd, fd, rtol=1e-4, atol=1e-4 * max(1.0, np.max(np.abs(trd))))


def test_avsdc_lyapunov_non_increasing_along_closed_loop() -> None:
    cam = camera_from_preset("upcc")
    est = estimates_with_factors(cam, D, FACTORS_A, FACTORS_B, robot=ROBOT)
    gains = AvsdcGains(adaptation_gain_b=1e8)
    sc = ReferenceScenario("tlc", "avsdc", cam, Circle(), avsdc_gains=gains, estimates=est)
    rhs, x0 = _avsdc_rhs_factory(sc, est)
    t_grid = np.linspace(0, 2.0, 2001)
    sol = solve_ivp(rhs, (0, 2.0), x0, method="LSODA", t_eval=t_grid, rtol=1e-11, atol=1e-11)
    pa, pb = nominal_phi(cam, D)
    pd = ROBOT.phi_d()
    values = []
    for t, x in zip(sol.t, sol.y.T, strict=True):
        _, _, _, terms = avsdc_state_v_dot(cam, x, t, gains)
        r_tau = np.array(terms.r_tau)
        values.append(0.5 * r_tau @ ROBOT.inertia_matrix() @ r_tau
                      + 0.5 * gains.adaptation_gain_a * np.sum((pa - x[5:13]) ** 2)
                      + 0.5 * gains.adaptation_gain_b * np.sum((pb - x[13:18]) ** 2)
                      + 0.5 * gains.adaptation_gain_d * np.sum((pd - x[18:23]) ** 2))
    values = np.array(values)
    assert np.all(np.diff(values) <= 1e-7 * values[0])
    assert values[-1] < values[0]
