"""Unit tests: projection operator, trajectories, plant integrator, discrete controllers, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wmr_fmu.model import (
    ActuatorLimits,
    AvsdcController,
    AvsdcGains,
    AvskcController,
    AvskcGains,
    Camera,
    CameraPose,
    Circle,
    FigureEight,
    ImageVelocityEstimator,
    Intrinsics,
    Line,
    ParameterBox,
    PlantModel,
    RobotParameters,
    box_from_nominal,
    camera_from_preset,
    project_rate,
    trajectory_from_shape,
)
from wmr_fmu.model.avskc import SingularInteractionError, avskc_command
from wmr_fmu.model.projection import integrate_projected, project_rates
from wmr_fmu.model.robot import feature_point
from wmr_fmu.model.settings import estimates_with_factors


def test_projection_operator_branches() -> None:
    assert project_rate(1.0, 5.0, 0.0, 2.0) == 5.0
    assert project_rate(2.0, 5.0, 0.0, 2.0) == 0.0
    assert project_rate(2.0, -5.0, 0.0, 2.0) == -5.0
    assert project_rate(0.0, -5.0, 0.0, 2.0) == 0.0
    assert project_rate(0.0, 5.0, 0.0, 2.0) == 5.0
    assert project_rate(0.0, 5.0, 0.0, 0.0) == 0.0  # box {0}: never moves
    assert project_rate(0.0, -5.0, 0.0, 0.0) == 0.0


def test_box_from_nominal_handles_negative_and_zero() -> None:
    box = box_from_nominal([10.0, -10.0, 0.0])
    assert box.lower == pytest.approx((6.0, -13.0, 0.0))
    assert box.upper == pytest.approx((13.0, -6.0, 0.0))
    wide = box_from_nominal([0.0], margin=0.5)
    assert (wide.lower, wide.upper) == ((-0.5,), (0.5,))


def test_integrate_projected_clips_and_reports() -> None:
    box = ParameterBox((0.0, 0.0), (1.0, 1.0))
    x = [0.95, 0.5]
    active = integrate_projected(x, [10.0, 1.0], box, 0.01)
    assert x == [1.0, 0.51] and active
    active = integrate_projected(x, [1.0, -1.0], box, 0.01)
    assert x == [1.0, 0.5] and active
    frozen = ParameterBox((0.0, 0.0), (0.0, 1.0))
    y = [0.0, 0.5]
    assert not integrate_projected(y, [5.0, 1.0], frozen, 0.01)  # a {0} box is not a bound hit
    assert y == [0.0, 0.51]
    rates, hit = project_rates([0.0, 0.5], [5.0, 1.0], frozen)
    assert rates == [0.0, 1.0] and not hit


@pytest.mark.parametrize(
    "traj", [Circle(), Line(), FigureEight(), trajectory_from_shape("figure_eight", phase=0.3)]
)
def test_trajectory_derivatives(traj) -> None:
    h = 1e-5
    for t in (0.0, 0.7, 3.2):
        _, yd0, ydd0 = (np.array(a) for a in traj.evaluate(t))
        yp, ydp, _ = (np.array(a) for a in traj.evaluate(t + h))
        ym, ydm, _ = (np.array(a) for a in traj.evaluate(t - h))
        assert np.allclose((yp - ym) / (2 * h), yd0, atol=1e-5)
        assert np.allclose((ydp - ydm) / (2 * h), ydd0, atol=1e-5)


def test_paper_trajectories() -> None:
    assert Circle().evaluate(0.0)[0] == pytest.approx((310.0, 350.0))
    assert Circle().evaluate(math.pi / 2)[0] == pytest.approx((320.0, 340.0))
    assert Line().evaluate(2.0)[0] == pytest.approx((316.0, 346.0))
    with pytest.raises(ValueError, match="shape"):
        trajectory_from_shape("square")


def test_plant_rk4_matches_exact_unicycle() -> None:
    robot = RobotParameters()
    plant = PlantModel(robot, "kinematic", x0=0.0, y0=0.0, theta0=0.3)
    v, w = 0.5, 0.8
    for _ in range(100):
        plant.step(0.01, v, w, substeps=4)
    th = 0.3 + w * 1.0
    exact = (v / w * (math.sin(th) - math.sin(0.3)), -v / w * (math.cos(th) - math.cos(0.3)), th)
    assert plant.state[:3] == pytest.approx(exact, abs=1e-10)


def test_plant_lag_and_limits() -> None:
    robot = RobotParameters()
    plant = PlantModel(robot, "kinematic", actuator_time_constant=0.1,
                       limits=ActuatorLimits(max_linear_velocity=0.2))
    for _ in range(100):
        plant.step(0.01, 1.0, 0.5, substeps=5)
    assert plant.state[3] == pytest.approx(0.2 * (1 - math.exp(-10)), rel=1e-6)
    assert plant.state[4] == pytest.approx(0.5 * (1 - math.exp(-10)), rel=1e-6)


def test_dynamic_plant_reaches_friction_equilibrium() -> None:
    robot = RobotParameters()
    plant = PlantModel(robot, "dynamic", limits=ActuatorLimits(max_force=2.0))
    for _ in range(400):
        plant.step(0.01, 5.0, 0.0, substeps=2)  # force saturated at 2 N
    # m v̇ = F − f_v v  ⇒  v(t) = F/f_v (1 − exp(−f_v t / m))
    expected = 2.0 / robot.friction_linear * (1 - math.exp(-robot.friction_linear * 4.0 / robot.mass))
    assert plant.state[3] == pytest.approx(expected, rel=1e-9)


@pytest.mark.parametrize(
    "factory,match",
    [
        (lambda: Intrinsics(focal_length=0.0), "focal_length"),
        (lambda: Intrinsics(scale_u=-1.0), "scale_u"),
        (lambda: RobotParameters(mass=0.0), "mass"),
        (lambda: RobotParameters(feature_offset=-0.3), "feature_offset"),
        (lambda: RobotParameters(inertia=float("nan")), "inertia"),
        (lambda: ParameterBox((1.0,), (0.0,), "phi_a"), "phi_a_lower_1"),
        (lambda: PlantModel(RobotParameters(), "flying"), "mode"),
        (lambda: AvskcGains(alpha=-1.0), "alpha"),
        (lambda: ActuatorLimits(max_force=-1.0), "max_force"),
        (lambda: ImageVelocityEstimator("psychic"), "velocity_estimator"),
    ],
)
def test_non_physical_values_raise_naming_the_parameter(factory, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        factory()


def test_initial_estimate_outside_bounds_raises() -> None:
    cam = camera_from_preset("upcc")
    est = estimates_with_factors(cam, 0.3)
    bad = list(est.phi_a_initial)
    bad[2] = est.box_a.upper[2] * 1.5
    with pytest.raises(ValueError, match="phi_a_initial_3"):
        AvskcController(AvskcGains(), est.box_a, est.box_b, bad, est.phi_b_initial)


def test_camera_behind_or_edge_on_raises() -> None:
    below = Camera(Intrinsics(), CameraPose(position=(1.0, 1.0, -3.0), roll=math.pi))
    with pytest.raises(ValueError, match="depth"):
        below.project(0.4, 0.1)
    with pytest.raises(ValueError, match="robot position"):
        below.require_in_front(0.1, 0.1)


def test_singular_estimate_raises_instead_of_nan() -> None:
    with pytest.raises(SingularInteractionError, match="singular"):
        avskc_command([0.0] * 8, [0.0, 0.0, 0.0, 0.0, 3.0], (300, 300), (310, 340), (1, 1),
                      0.0, 0.1, 0.1, 10.0)


def closed_loop_discrete(controller, preset: str, dt: float, steps: int, dynamic: bool):
    cam = camera_from_preset(preset)
    robot = RobotParameters()
    plant = PlantModel(robot, "dynamic" if dynamic else "kinematic")
    traj = Circle()
    errs = []
    for k in range(steps):
        t = k * dt
        u, v, _ = cam.project(*plant.feature_point())
        yd, ydd, yddd = traj.evaluate(t)
        xb, yb, th, vel, om = plant.state
        if dynamic:
            cmd = controller.step(dt, (u, v), yd, ydd, yddd, th, xb, yb, vel, om)
        else:
            cmd = controller.step(dt, (u, v), yd, ydd, th, xb, yb)
        plant.step(dt, *cmd, substeps=2)
        errs.append(math.hypot(u - yd[0], v - yd[1]))
    return np.array(errs)


def test_discrete_avskc_per_element_errors_reduces_error_but_slowly() -> None:
    """Per-element initial errors: the error drops by > 20× in 2.5 s but stays ~1 px (adaptation
    with Φ = 1e4..1e8 is slow); the paper's uniform 0.8 case hides this (see test below)."""
    cam = camera_from_preset("upcc")
    est = estimates_with_factors(cam, 0.3, (0.85, 1.1, 0.9, 1.15, 0.95, 0.88, 1.05, 0.92))
    ctl = AvskcController(AvskcGains(adaptation_gain_b=1e8), est.box_a, est.box_b,
                          est.phi_a_initial, est.phi_b_initial)
    errs = closed_loop_discrete(ctl, "upcc", 0.005, 1000, dynamic=False)
    assert errs[0] > 50 and np.all(errs[500:] < errs[0] / 20) and np.all(errs[500:] < 3.0)


def test_discrete_avskc_converges_and_state_round_trips() -> None:
    cam = camera_from_preset("upcc")
    est = estimates_with_factors(cam, 0.3)
    ctl = AvskcController(AvskcGains(adaptation_gain_b=1e8), est.box_a, est.box_b,
                          est.phi_a_initial, est.phi_b_initial)
    errs = closed_loop_discrete(ctl, "upcc", 0.005, 1000, dynamic=False)
    assert errs[0] > 20 and np.all(errs[500:] < 1.0)
    state = ctl.get_state()
    ctl2 = AvskcController(AvskcGains(adaptation_gain_b=1e8), est.box_a, est.box_b,
                           est.phi_a_initial, est.phi_b_initial)
    ctl2.set_state(state)
    args = (0.005, (300.0, 330.0), (310.0, 340.0), (1.0, 0.0), 0.2, 0.1, 0.1)
    assert ctl.step(*args) == ctl2.step(*args)
    assert ctl.get_state() == ctl2.get_state()


def test_discrete_avsdc_converges_with_model_velocity_at_fast_rate() -> None:
    cam = camera_from_preset("upcc")
    robot = RobotParameters()
    est = estimates_with_factors(cam, 0.3, robot=robot)
    ctl = AvsdcController(AvsdcGains(adaptation_gain_b=1e8), est.box_a, est.box_b,
                          est.phi_a_initial, est.phi_b_initial, est.phi_d_initial,
                          velocity_estimator="model", frame_period=0.0)
    errs = closed_loop_discrete(ctl, "upcc", 1e-4, 20000, dynamic=True)
    assert np.all(np.isfinite(errs))
    assert np.all(errs[15000:] < 1.0)


def test_velocity_estimator_finite_difference_holds_between_frames() -> None:
    est = ImageVelocityEstimator("finite_difference", frame_period=0.01)
    pa, pb = [0.0] * 8, [0.0, 0.0, 0.0, 0.0, 3.0]
    seen = []
    for k in range(30):
        t = k * 0.001
        y = (100.0 + 5.0 * (math.floor(t / 0.01 + 1e-9) * 0.01), 0.0)
        _, ydot = est.update(y, 0.0, 0.0, 0.0, pa, pb, 0.0, 0.0)
        seen.append(ydot[0])
        est.advance(0.001)
    assert seen[0] == 0.0  # no previous frame yet
    assert seen[10:20] == pytest.approx([5.0] * 10)
    assert seen[20:] == pytest.approx([5.0] * 10)


def test_feature_point_geometry() -> None:
    assert feature_point(1.0, 2.0, math.pi / 2, 0.3) == pytest.approx((1.0, 2.3))


@pytest.mark.parametrize("method,frame_period", [("model", 0.01), ("finite_difference", 0.002)])
def test_avsdc_evaluate_is_side_effect_free_and_step_reuses_it(method: str, frame_period: float) -> None:
    cam = camera_from_preset("upcc")
    robot = RobotParameters()
    est = estimates_with_factors(cam, 0.3, robot=robot)

    def make() -> AvsdcController:
        return AvsdcController(AvsdcGains(adaptation_gain_b=1e8), est.box_a, est.box_b,
                               est.phi_a_initial, est.phi_b_initial, est.phi_d_initial,
                               velocity_estimator=method, frame_period=frame_period)

    a, b = make(), make()
    for k in range(30):
        meas = ((284.0 + 0.3 * k, 298.0 + 0.1 * k), (310.0, 350.0), (10.0, 0.0), (0.0, -10.0),
                0.01 * k, 0.1, 0.1, 0.2, 0.05 * k)
        before = a.get_state()
        sample = a.evaluate(*meas)
        assert a.get_state() == before
        assert a.evaluate(*meas) is sample  # cached
        assert a.step(1e-3, *meas) == b.step(1e-3, *meas) == (sample.terms.force, sample.terms.torque)
        assert a.get_state() == b.get_state()


def test_built_in_disturbance_is_integrated_at_stage_times() -> None:
    """A sinusoidal force on a frictionless mass: v(t) = (A/m)(1 − cos t) exactly; RK4 ≤ 1e-10."""
    from wmr_fmu.model.robot import SinusoidalDisturbance

    robot = RobotParameters(friction_linear=0.0, friction_angular=0.0, com_offset=0.0)
    plant = PlantModel(robot, "dynamic", disturbance=SinusoidalDisturbance(3.0, 1.0, 0.0))
    for _ in range(200):
        plant.step(0.01, 0.0, 0.0, substeps=2)
    assert plant.time == pytest.approx(2.0)
    assert plant.state[3] == pytest.approx(3.0 / robot.mass * (1 - math.cos(2.0)), abs=1e-10)
    # f_2 = 3 cos t on the rotation: ω(t) = (3 / I) sin t
    assert plant.state[4] == pytest.approx(3.0 / robot.rotational_inertia * math.sin(2.0), abs=1e-10)


def test_avskc_evaluate_is_side_effect_free_and_step_reuses_it() -> None:
    cam = camera_from_preset("upcc")
    est = estimates_with_factors(cam, 0.3, (0.85, 1.1, 0.9, 1.15, 0.95, 0.88, 1.05, 0.92))

    def make() -> AvskcController:
        return AvskcController(AvskcGains(adaptation_gain_b=1e8), est.box_a, est.box_b,
                               est.phi_a_initial, est.phi_b_initial)

    a, b = make(), make()
    for k in range(20):
        meas = ((284.0 + 0.5 * k, 298.0 + 0.2 * k), (310.0, 350.0), (10.0, 0.0), 0.02 * k, 0.1, 0.1)
        before = a.get_state()
        v, w, z_hat = a.evaluate(*meas)
        assert a.get_state() == before
        assert a.step(0.01, *meas) == b.step(0.01, *meas) == (v, w)
        assert a.get_state() == b.get_state()
        assert a.depth_estimate == z_hat


def test_camera_observe_adds_noise_quantises_and_flags_visibility() -> None:
    cam = camera_from_preset("pcc")
    assert cam.observe(0.4, 0.1) == (284.0, 324.0, 3.0, True)
    u, v, z, visible = cam.observe(0.4, 0.1, noise=(0.3, -0.2), quantization=0.5)
    assert (u, v, z, visible) == (284.5, 324.0, 3.0, True)
    assert cam.observe(50.0, 0.1)[3] is False  # far outside the image
    behind = Camera(Intrinsics(), CameraPose(position=(1.0, 1.0, -3.0), roll=math.pi))
    assert behind.observe(0.4, 0.1) == (0.0, 0.0, -3.0, False)
