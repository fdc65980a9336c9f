"""WmrPlant FMU: the differential-drive robot, kinematics (1)-(5) and reduced dynamics (19), (58).

``mode = kinematic``: inputs ``v_cmd``, ``omega_cmd`` (saturated by the velocity limits) reach
v, ω through a first-order actuator lag of time constant ``actuator_time_constant`` (0 = ideal).
``mode = dynamic``: inputs ``force_cmd``, ``torque_cmd`` = τ_D (saturated by the force/torque
limits) plus the disturbance f of (58) drive (19): ``disturbance_force``, ``disturbance_torque``
inputs (held over a step) plus the built-in f(t) = [A sin(r t + φ), A cos(r t + φ)] with
A = ``disturbance_amplitude`` (0 = off; the paper's TCC uses 3), evaluated at every RK4 stage.
Inputs are held over a communication step, integrated with ``substeps`` fixed RK4 steps
(``wmr_fmu.model.robot.PlantModel``). The true mass, inertia, friction and feature offset are
parameters of this FMU only: the controllers never see them. ``mode_code`` (Integer: 0 = use
``mode``, 1 = kinematic, 2 = dynamic) selects the mode for hosts that set no String.
"""

from pythonfmu import DefaultExperiment

from wmr_fmu.fmu_adapter import WmrSlave
from wmr_fmu.fmu_contract import rk4_kernel
from wmr_fmu.model.choices import PLANT_MODE
from wmr_fmu.model.robot import (
    PLANT_MODES,
    ActuatorLimits,
    PlantModel,
    RobotParameters,
    SinusoidalDisturbance,
)

_TRUE = RobotParameters()


class WmrPlant(WmrSlave):
    description = (
        "Nonholonomic wheeled mobile robot with a feature point d ahead of the axle: kinematic "
        "(v, ω commands, optional actuator lag) or dynamic (force/torque, disturbance) mode, "
        "fixed-step RK4 with sub-steps."
    )
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=20.0, step_size=0.001)
    state_attributes = ("plant",)

    def declare(self) -> None:
        self.choice(PLANT_MODE, f"plant mode: {' | '.join(PLANT_MODES)}")
        self.parameter("x0", 0.1, "initial axle midpoint x_b", "m")
        self.parameter("y0", 0.1, "initial axle midpoint y_b", "m")
        self.parameter("theta0", 0.0, "initial heading θ", "rad")
        self.parameter("v0", 0.0, "initial linear velocity", "m/s")
        self.parameter("omega0", 0.0, "initial angular velocity", "rad/s")
        self.parameter("mass", _TRUE.mass, "true mass m", "kg", minimum=0.0)
        self.parameter("inertia", _TRUE.inertia, "true inertia I_c about the centre of mass",
                       "kg.m2", minimum=0.0)
        self.parameter("com_offset", _TRUE.com_offset,
                       "distance a of the centre of mass ahead of the axle", "m")
        self.parameter("friction_linear", _TRUE.friction_linear, "viscous friction f_v", "N.s/m",
                       minimum=0.0)
        self.parameter("friction_angular", _TRUE.friction_angular, "viscous friction f_ω",
                       "N.m.s", minimum=0.0)
        self.parameter("feature_offset", _TRUE.feature_offset,
                       "distance d of the feature point ahead of the axle", "m", minimum=0.0)
        self.parameter("actuator_time_constant", 0.0,
                       "first-order actuator lag on v, ω in kinematic mode (0 = ideal)", "s",
                       minimum=0.0)
        self.parameter("max_force", 0.0, "force limit |τ_D1| (0 = unlimited)", "N", minimum=0.0)
        self.parameter("max_torque", 0.0, "torque limit |τ_D2| (0 = unlimited)", "N.m",
                       minimum=0.0)
        self.parameter("max_linear_velocity", 0.0,
                       "limit on |v_cmd| in kinematic mode (0 = unlimited)", "m/s", minimum=0.0)
        self.parameter("max_angular_velocity", 0.0,
                       "limit on |omega_cmd| in kinematic mode (0 = unlimited)", "rad/s",
                       minimum=0.0)
        self.parameter("disturbance_amplitude", 0.0,
                       "built-in disturbance (58) amplitude A (dynamic mode; 0 = off)", "N")
        self.parameter("disturbance_rate", 1.0, "built-in disturbance (58) angular rate r",
                       "rad/s")
        self.parameter("disturbance_phase", 0.0, "built-in disturbance (58) phase φ", "rad")
        self.parameter("substeps", 1, "RK4 steps per communication step", kind="Integer",
                       minimum=1)
        self.input("v_cmd", 0.0, "commanded linear velocity (kinematic mode)", "m/s")
        self.input("omega_cmd", 0.0, "commanded angular velocity (kinematic mode)", "rad/s")
        self.input("force_cmd", 0.0, "commanded force τ_D1 (dynamic mode)", "N")
        self.input("torque_cmd", 0.0, "commanded torque τ_D2 (dynamic mode)", "N.m")
        self.input("disturbance_force", 0.0, "disturbance force f_1 of (58) (dynamic mode)", "N")
        self.input("disturbance_torque", 0.0, "disturbance torque f_2 of (58) (dynamic mode)",
                   "N.m")
        self.output("x_b", 0.0, "axle midpoint x_b", "m")
        self.output("y_b", 0.0, "axle midpoint y_b", "m")
        self.output("theta", 0.0, "heading θ", "rad")
        self.output("v", 0.0, "linear velocity", "m/s")
        self.output("omega", 0.0, "angular velocity", "rad/s")
        self.output("x_p", 0.0, "feature point on the floor, x", "m")
        self.output("y_p", 0.0, "feature point on the floor, y", "m")

    def setup(self) -> None:
        p = self.values
        if p["substeps"] < 1:
            raise ValueError(f"substeps must be >= 1, got {p['substeps']!r}")
        robot = RobotParameters(
            mass=p["mass"], inertia=p["inertia"], com_offset=p["com_offset"],
            friction_linear=p["friction_linear"], friction_angular=p["friction_angular"],
            feature_offset=p["feature_offset"],
        )
        limits = ActuatorLimits(
            max_force=p["max_force"], max_torque=p["max_torque"],
            max_linear_velocity=p["max_linear_velocity"],
            max_angular_velocity=p["max_angular_velocity"],
        )
        self.plant = PlantModel(
            robot, self.choice_value("mode"), x0=p["x0"], y0=p["y0"], theta0=p["theta0"], v0=p["v0"],
            omega0=p["omega0"], actuator_time_constant=p["actuator_time_constant"], limits=limits,
            disturbance=SinusoidalDisturbance(p["disturbance_amplitude"], p["disturbance_rate"],
                                              p["disturbance_phase"])
            if p["disturbance_amplitude"] else None,
        )
        self.plant.rk4_kernel = rk4_kernel()  # compiled (wmr_kernels.c) when the runtime has it

    def update_outputs(self) -> None:
        out = self.values
        out["x_b"], out["y_b"], out["theta"], out["v"], out["omega"] = self.plant.state
        out["x_p"], out["y_p"] = self.plant.feature_point()

    def advance(self, t: float, h: float) -> None:
        p = self.values
        plant = self.plant
        if plant.mode == "kinematic":
            plant.step(h, p["v_cmd"], p["omega_cmd"], 0.0, 0.0, int(p["substeps"]), t)
        else:
            plant.step(h, p["force_cmd"], p["torque_cmd"], p["disturbance_force"],
                       p["disturbance_torque"], int(p["substeps"]), t)
