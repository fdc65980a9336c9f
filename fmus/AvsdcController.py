"""AvsdcController FMU: the adaptive visual servoing dynamic controller (39)-(51).

A sampled controller like the AVSKC FMU (command from the inputs at each communication point,
direct feedthrough, held over the step; estimates φ̂_a, φ̂_b (projected) and φ̂_d (free, (48),
or projected with ``phi_d_bounded``) advanced by ``fmi2DoStep``; last command held and
adaptation frozen while ``visible`` is false; ``visible`` false when initialisation ends is
fmi2Error: there is nothing to hold yet).

**Image velocity ẏ.** The law needs ẏ, which no sensor gives. The controller estimates it only
from what it receives (``wmr_fmu.model.avsdc.ImageVelocityEstimator``), selected by
``velocity_estimator``:

Measured wheel velocities arrive on ``v_measured``, ``omega_measured`` (the contract's ``v`` is
the image coordinate).

- ``model`` (default): a camera frame arrives every ``frame_period`` seconds (0 = a fresh frame
  at every controller step). At a frame the image point is taken as measured; between frames
  ŷ is propagated with ẏ̂ = N̂(ŷ, θ) τ_K / ẑ from the measured wheel velocities τ_K = (v, ω)
  through the *estimated* camera model (encoder dead-reckoning in image space): no frame delay,
  but only as good as N̂ and ẑ.
- ``finite_difference``: ẏ̂ = (y_k − y_{k−1}) / frame_period over consecutive frames, held
  between frames: no model, about half a frame of delay, amplifies pixel noise.
- ``fused``: like ``model`` (frame resets, encoder dead-reckoning between frames), but through
  the *fixed* nominal camera model of the initial estimates φ̂_a(0), φ̂_b(0) instead of the
  adapting N̂, ẑ, plus a velocity bias learnt from each frame's prediction error
  (``wmr_fmu.model.avsdc.FusedImageVelocityEstimator``). At the paper's Φ_b = 1e4 the adapting
  estimates move fast in the first few hundred ms; this estimator does not depend on them.

The held torque makes the loop stable only for controller steps below ≈ 0.3 ms at β_y = 10
whatever the source of ẏ (the velocity feedback −N̂ᵀβ_y ẑ r_y is stiff): run this FMU at that
rate with a slower camera; ``docs/fidelity.md`` gives the camera-rate × estimator table.

For hosts that set no String or Boolean: ``velocity_estimator_code`` (0 = use
``velocity_estimator``, 1 = model, 2 = finite_difference, 3 = fused) and ``phi_d_bounded_code``
(0 = use ``phi_d_bounded``, 1 = false, 2 = true).
"""

from pythonfmu import DefaultExperiment

from wmr_fmu.fmu_adapter import WmrSlave
from wmr_fmu.fmu_contract import (
    DEFAULT_ESTIMATES,
    PHI_D_UNITS,
    avsdc_kernel,
    declare_estimate_parameters,
    declare_kinematic_inputs,
    declare_logging_outputs,
    require_measurement_at_start,
    write_logging_outputs,
)
from wmr_fmu.model.avsdc import VELOCITY_ESTIMATORS, AvsdcGains
from wmr_fmu.model.avsdc import AvsdcController as AvsdcLaw
from wmr_fmu.model.choices import PHI_D_BOUNDED, VELOCITY_ESTIMATOR
from wmr_fmu.model.projection import ParameterBox
from wmr_fmu.model.robot import RobotParameters

#: φ_d of the default (true) robot: the default φ̂_d box is [0.6 φ_d, 1.3 φ_d], as for φ_a, φ_b.
_TRUE_PHI_D = RobotParameters().phi_d_values()


class AvsdcController(WmrSlave):
    description = (
        "Adaptive visual servoing dynamic controller (AVSDC, eq. 39-51): image point, desired "
        "trajectory, odometry and measured v, ω in, force/torque out; adapts camera and "
        "dynamics parameters; estimates the image velocity from sampled image points."
    )
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=20.0, step_size=0.0001)
    direct_feedthrough = True
    lazy_outputs_after_step = True
    state_attributes = ("law", "held_command", "held_error", "held_velocity")

    def declare(self) -> None:
        gains = AvsdcGains()
        self.parameter("gamma", gains.gamma, "gain γ of the reference ẏ_r = ẏ_d − γΔy", "1/s",
                       minimum=0.0)
        self.parameter("beta_tau", gains.beta_tau, "velocity error gain β_τ", "N.s/m",
                       minimum=0.0)
        self.parameter("beta_y", gains.beta_y, "image velocity error gain β_y", "1",
                       minimum=0.0)
        self.parameter("adaptation_gain_a", gains.adaptation_gain_a, "adaptation gain Φ_a", "1",
                       minimum=0.0)
        self.parameter("adaptation_gain_b", gains.adaptation_gain_b, "adaptation gain Φ_b", "1",
                       minimum=0.0)
        self.parameter("adaptation_gain_d", gains.adaptation_gain_d, "adaptation gain Φ_d", "1",
                       minimum=0.0)
        self.choice(VELOCITY_ESTIMATOR,
                    f"image velocity estimate: {' | '.join(VELOCITY_ESTIMATORS)}")
        self.parameter("frame_period", 0.0,
                       "camera frame period seen by the estimator (0 = every controller step)",
                       "s", minimum=0.0)
        declare_estimate_parameters(self)
        for i, unit in enumerate(PHI_D_UNITS, 1):
            self.parameter(f"phi_d_initial_{i}", DEFAULT_ESTIMATES.phi_d_initial[i - 1],
                           f"initial estimate of φ_d element {i}", unit)
        self.choice(PHI_D_BOUNDED,
                    "project φ̂_d onto [phi_d_lower, phi_d_upper] (beyond the paper; false = "
                    "free, as (48))")
        for kind, factor in (("lower", 0.6), ("upper", 1.3)):
            for i, unit in enumerate(PHI_D_UNITS, 1):
                self.parameter(f"phi_d_{kind}_{i}", factor * _TRUE_PHI_D[i - 1],
                               f"{kind} bound of φ_d element {i} (with phi_d_bounded)", unit)
        declare_kinematic_inputs(self)
        # Not "v"/"omega": "v" is already the image coordinate of the kinematic contract.
        self.input("v_measured", 0.0, "measured linear velocity v (wheel encoders)", "m/s")
        self.input("omega_measured", 0.0, "measured angular velocity ω (wheel encoders)",
                   "rad/s")
        self.output("force_cmd", 0.0, "commanded force τ_D1", "N")
        self.output("torque_cmd", 0.0, "commanded torque τ_D2", "N.m")
        declare_logging_outputs(self)
        for i, unit in enumerate(PHI_D_UNITS, 1):
            self.output(f"phi_d_{i}", 0.0, f"estimate of φ_d element {i}", unit)
        self.output("image_velocity_u", 0.0, "estimated image velocity u̇ used by the law", "px/s")
        self.output("image_velocity_v", 0.0, "estimated image velocity v̇ used by the law", "px/s")

    def setup(self) -> None:
        require_measurement_at_start(self)  # fmi2Error: no measurement to start from
        p = self.values
        gains = AvsdcGains(p["gamma"], p["beta_tau"], p["beta_y"], p["adaptation_gain_a"],
                           p["adaptation_gain_b"], p["adaptation_gain_d"])
        box_a = ParameterBox(tuple(self.vector("phi_a_lower_", 8)),
                             tuple(self.vector("phi_a_upper_", 8)), name="phi_a")
        box_b = ParameterBox(tuple(self.vector("phi_b_lower_", 5)),
                             tuple(self.vector("phi_b_upper_", 5)), name="phi_b")
        # the φ̂_d bounds are checked (finite, lower ≤ upper) even when unused
        box_d: ParameterBox | None = ParameterBox(tuple(self.vector("phi_d_lower_", 5)),
                                                  tuple(self.vector("phi_d_upper_", 5)),
                                                  name="phi_d")
        if not self.choice_value("phi_d_bounded"):
            box_d = None
        self.law = AvsdcLaw(
            gains, box_a, box_b, self.vector("phi_a_initial_", 8), self.vector("phi_b_initial_", 5),
            self.vector("phi_d_initial_", 5),
            velocity_estimator=self.choice_value("velocity_estimator"),
            frame_period=p["frame_period"], box_d=box_d,
        )
        self.law.kernel = avsdc_kernel(self.law)  # compiled (wmr_kernels.c) when the runtime has it
        self.held_command = (0.0, 0.0)
        self.held_error = (0.0, 0.0)
        self.held_velocity = (0.0, 0.0)
        #: (law, its evaluate() of the inputs at the last update_outputs), or None
        self.evaluated: tuple | None = None

    def _measurement(self) -> tuple:
        p = self.values
        return ((p["u"], p["v"]), (p["u_d"], p["v_d"]), (p["u_d_dot"], p["v_d_dot"]),
                (p["u_d_ddot"], p["v_d_ddot"]), p["theta"], p["x_b"], p["y_b"], p["v_measured"],
                p["omega_measured"])

    def update_outputs(self) -> None:
        if self.values["visible"]:
            # The command of this sample, from the inputs at this communication point; only
            # fmi2DoStep advances the law (and reuses this evaluation: see advance).
            law = self.law
            sample = law.evaluate(*self._measurement())
            self.evaluated = (law, sample)
            command = (sample.terms.force, sample.terms.torque)
            error, velocity = sample.image_error, sample.y_dot
            depth, active = sample.terms.depth_estimate, sample.terms.projection_active
        else:
            law = self.law
            command, error, velocity = self.held_command, self.held_error, self.held_velocity
            depth, active = law.depth_estimate, law.projection_active
        out = self.values
        out["force_cmd"], out["torque_cmd"] = command
        out["image_velocity_u"], out["image_velocity_v"] = velocity
        write_logging_outputs(self, error, depth, law.phi_a, law.phi_b, active)
        out["phi_d_1"], out["phi_d_2"], out["phi_d_3"], out["phi_d_4"], out["phi_d_5"] = map(
            float, law.phi_d)

    def advance(self, t: float, h: float) -> None:
        if not self.values["visible"]:
            return  # hold the last command, no adaptation on a missing measurement
        law = self.law
        evaluated = self.evaluated
        if not self.outputs_stale and evaluated is not None and evaluated[0] is law:
            # no input set since update_outputs evaluated this law: its sample is this step's
            self.held_command = law.advance_with(evaluated[1], h)
        else:
            self.held_command = law.step(h, *self._measurement())
        self.evaluated = None
        self.held_error = law.image_error
        self.held_velocity = law.image_velocity
