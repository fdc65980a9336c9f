"""Property 1 (11)-(15), depth regressor (14), Property 3 and Property 4 (22), checked numerically."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wmr_fmu.model.avsdc import model_image_velocity
from wmr_fmu.model.avskc import avskc_adaptation_rates, avskc_command
from wmr_fmu.model.camera import Camera, CameraPose, Intrinsics, camera_from_preset, feature_jacobian
from wmr_fmu.model.regressors import (
    E_D,
    E_Ka,
    E_Kb,
    Ebar_Kb,
    depth_estimate,
    estimated_interaction,
    phi_a,
    phi_b,
)
from wmr_fmu.model.robot import RobotParameters, dynamics_acceleration, feature_point

D_OFFSET = 0.3


def random_camera(rng: np.random.Generator) -> Camera:
    """A random tilted, rotated camera above the floor, with random intrinsics and skew."""
    intr = Intrinsics(
        focal_length=rng.uniform(0.01, 0.08),
        scale_u=rng.uniform(1000, 4000),
        scale_v=rng.uniform(1000, 4000),
        principal_u=rng.uniform(200, 400),
        principal_v=rng.uniform(200, 400),
        skew_angle=rng.uniform(0.4 * math.pi, 0.6 * math.pi),
    )
    pose = CameraPose(
        position=(rng.uniform(0, 2), rng.uniform(0, 2), rng.uniform(2.5, 4)),
        roll=math.pi - rng.uniform(0.05, 0.5),
        pitch=rng.uniform(-0.3, 0.3),
        yaw=rng.uniform(-math.pi, math.pi),
    )
    return Camera(intr, pose)


CAMERAS = {
    "pcc": camera_from_preset("pcc"),
    "upcc": camera_from_preset("upcc"),
    "random": random_camera(np.random.default_rng(7)),
}


def rel(a: np.ndarray, b: np.ndarray) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b)) / max(1.0, float(np.max(np.abs(b)))))


def test_paper_projection_matrices_and_image_points() -> None:
    """D_PCC, D_UPCC and the image points of the math notes (PCC uses p_z = +3)."""
    d_pcc = np.array([[80, 0, -300, 820], [0, -80, -300, 980], [0, 0, -1, 3]], float)
    d_upcc = np.array(
        [[80, -92.7051, -285.3170, 868.6560], [0, -168.7896, -260.5956, 950.5764],
         [0, -0.309017, -0.951057, 3.162187]]
    )
    assert np.allclose(CAMERAS["pcc"].projection_matrix, d_pcc, atol=1e-9)
    assert np.allclose(CAMERAS["upcc"].projection_matrix, d_upcc, atol=5e-4)
    xp, yp = feature_point(0.1, 0.1, 0.0, D_OFFSET)
    u, v, z = CAMERAS["pcc"].project(xp, yp)
    assert (u, v, z) == pytest.approx((284.0, 324.0, 3.0), abs=1e-9)
    u, v, _ = CAMERAS["upcc"].project(xp, yp)
    assert (u, v) == pytest.approx((284.67, 298.18), abs=0.01)


@pytest.mark.parametrize("name", list(CAMERAS))
def test_property_1_identities(name: str) -> None:
    cam = CAMERAS[name]
    dmat = cam.projection_matrix
    pa, pb = phi_a(dmat, D_OFFSET), phi_b(dmat, D_OFFSET)
    dbar = cam.floor_matrix
    rng = np.random.default_rng(11)
    for _ in range(200):
        theta = rng.uniform(-math.pi, math.pi)
        xb, yb = rng.uniform(-0.5, 1.5, size=2)
        zeta = rng.normal(size=2) * rng.uniform(0.1, 10)
        xi = rng.normal(size=2) * 300
        jac = feature_jacobian(theta, D_OFFSET)
        n_a = dbar[:2] @ jac
        n_b = dbar[2] @ jac
        # (11)
        assert rel(E_Ka(theta, zeta) @ pa, n_a @ zeta) <= 1e-10
        # (12)-(13)
        assert rel(E_Kb(theta, zeta, xi) @ pb, np.diag(xi) @ np.outer(np.ones(2), n_b) @ zeta) <= 1e-10
        # (14): z ξ = Ē_Kb φ_b with the robot position
        xp, yp = feature_point(xb, yb, theta, D_OFFSET)
        z = cam.depth(xp, yp)
        assert rel(Ebar_Kb(theta, xb, yb, xi) @ pb, z * xi) <= 1e-10
        assert depth_estimate(pb, theta, xb, yb) == pytest.approx(z, rel=1e-12)
        # (15): N(y, θ) ζ = E_Ka(θ, ζ) φ_a + E_Kb(θ, ζ, −y) φ_b
        y = rng.uniform(0, 600, size=2)
        n_full = cam.interaction_matrix(y, theta, D_OFFSET)
        assert rel(n_full @ zeta, E_Ka(theta, zeta) @ pa + E_Kb(theta, zeta, -y) @ pb) <= 1e-10
        # N̂ with true parameters is N
        assert rel(estimated_interaction(pa, pb, y, theta), n_full) <= 1e-12


@pytest.mark.parametrize("name", list(CAMERAS))
def test_image_velocity_matches_finite_difference(name: str) -> None:
    """ẏ = N τ_K / z (8) against a central difference of the projection along (1)-(5)."""
    cam = CAMERAS[name]
    pa, pb = phi_a(cam.projection_matrix, D_OFFSET), phi_b(cam.projection_matrix, D_OFFSET)
    xb, yb, theta, v, w = 0.2, 0.4, 0.7, 0.3, -0.8
    h = 1e-6

    def image(t: float) -> np.ndarray:
        # exact unicycle motion with constant (v, ω)
        th = theta + w * t
        x = xb + v / w * (math.sin(th) - math.sin(theta))
        yy = yb - v / w * (math.cos(th) - math.cos(theta))
        return np.array(cam.project(*feature_point(x, yy, th, D_OFFSET))[:2])

    fd = (image(h) - image(-h)) / (2 * h)
    y0 = image(0.0)
    analytic = model_image_velocity(y0, theta, v, w, pa, pb, xb, yb)
    assert rel(analytic, fd) <= 1e-6


@pytest.mark.parametrize("name", list(CAMERAS))
def test_avskc_command_solves_24_with_implicit_depth_rate(name: str) -> None:
    """τ_K satisfies N̂ τ = ẑ ẏ_d − (α + ½ ẑ̇) Δy with ẑ̇ = N̂_b τ (24), in the plain-float path."""
    cam = CAMERAS[name]
    rng = np.random.default_rng(3)
    pa0, pb0 = phi_a(cam.projection_matrix, D_OFFSET), phi_b(cam.projection_matrix, D_OFFSET)
    for _ in range(50):
        pa = pa0 * rng.uniform(0.7, 1.2, 8)
        pb = pb0 * rng.uniform(0.7, 1.2, 5)
        theta, xb, yb = rng.uniform(-3, 3), rng.uniform(0, 0.5), rng.uniform(0, 0.5)
        y = rng.uniform(250, 350, 2)
        yd = rng.uniform(250, 350, 2)
        ydd = rng.normal(size=2) * 10
        alpha = 10.0
        v, w, z_hat = avskc_command(pa, pb, y, yd, ydd, theta, xb, yb, alpha)
        tau = np.array([v, w])
        n_hat = estimated_interaction(pa, pb, y, theta)
        c, s = math.cos(theta), math.sin(theta)
        nb_hat = np.array([pb[0] * c + pb[1] * s, -pb[2] * s + pb[3] * c])
        z_hat_dot = nb_hat @ tau
        lhs = n_hat @ tau
        rhs = z_hat * ydd - (alpha + 0.5 * z_hat_dot) * (y - yd)
        assert rel(lhs, rhs) <= 1e-9
        assert z_hat == pytest.approx(depth_estimate(pb, theta, xb, yb), rel=1e-14)
        # the plain-float adaptation rates equal the matrix form (32), (34)
        ua, ub = avskc_adaptation_rates(tau, y, yd, ydd, theta, xb, yb, 1e4, 1e8)
        e = y - yd
        assert rel(ua, E_Ka(theta, tau).T @ e / 1e4) <= 1e-12
        expected_b = (E_Kb(theta, tau, -(y + yd) / 2).T + Ebar_Kb(theta, xb, yb, -ydd).T) @ e / 1e8
        assert rel(ub, expected_b) <= 1e-12


def test_property_3_skew_symmetry_and_property_4_regressor() -> None:
    robot = RobotParameters(mass=12.0, inertia=0.7, com_offset=0.08, friction_linear=1.5,
                            friction_angular=0.2)
    rng = np.random.default_rng(5)
    pd = robot.phi_d()
    m_bar = robot.inertia_matrix()
    for _ in range(100):
        omega = rng.normal() * 3
        v_bar = robot.coriolis_matrix(omega)
        m_dot = np.zeros((2, 2))  # M̄ is constant for this robot
        skew = m_dot - 2 * v_bar
        assert np.allclose(skew, -skew.T, atol=1e-14)
        aleph = rng.normal(size=2)
        assert aleph @ skew @ aleph == pytest.approx(0.0, abs=1e-12)
        rho, rho_dot = rng.normal(size=2), rng.normal(size=2)
        lhs = m_bar @ rho_dot + v_bar @ rho + robot.friction_matrix() @ rho
        assert rel(E_D(omega, rho, rho_dot) @ pd, lhs) <= 1e-12


def test_dynamics_acceleration_inverts_19() -> None:
    robot = RobotParameters()
    v, w, force, torque = 0.4, -1.2, 3.0, -0.5
    f = (0.7, -0.2)
    v_dot, w_dot = dynamics_acceleration(robot, v, w, force, torque, *f)
    tau_dot = np.array([v_dot, w_dot])
    tau = np.array([v, w])
    lhs = robot.inertia_matrix() @ tau_dot + robot.coriolis_matrix(w) @ tau + robot.friction_matrix() @ tau
    assert rel(lhs, np.array([force, torque]) + f) <= 1e-12
