"""ImageTrajectory FMU: the desired image trajectory y_d(t) with ẏ_d and ÿ_d.

Shapes: ``circle`` (56), ``line`` (57) and ``figure_eight`` (a Lissajous curve), from
``wmr_fmu.model.trajectory``. Outputs are evaluated at the communication points. Parameters set
to a value other than their default that the chosen shape does not use are ignored, with a
warning at the end of initialisation naming them. ``shape_code`` (Integer: 0 = use ``shape``,
1 = circle, 2 = line, 3 = figure_eight) selects the shape for hosts that set no String.
"""

from pythonfmu import DefaultExperiment

from wmr_fmu.fmu_adapter import WmrSlave
from wmr_fmu.model.choices import TRAJECTORY_SHAPE
from wmr_fmu.model.trajectory import (
    ALL_TRAJECTORY_PARAMETERS,
    TRAJECTORY_SHAPES,
    trajectory_from_shape,
    trajectory_parameters_ignored,
)


class ImageTrajectory(WmrSlave):
    description = (
        "Desired image trajectory y_d(t) [px] with first and second time derivatives: "
        "circle (56), line (57) or figure eight."
    )
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=20.0, step_size=0.01)
    state_attributes = ("trajectory",)

    def declare(self) -> None:
        self.choice(TRAJECTORY_SHAPE, f"trajectory shape: {' | '.join(TRAJECTORY_SHAPES)}")
        self.parameter("center_u", 310.0, "centre (circle, figure eight) or start (line), u", "px")
        self.parameter("center_v", 340.0, "centre (circle, figure eight) or start (line), v", "px")
        self.parameter("amplitude_u", 10.0, "amplitude along u (circle, figure eight)", "px")
        self.parameter("amplitude_v", 10.0, "amplitude along v (circle, figure eight)", "px")
        self.parameter("angular_rate", 1.0, "angular rate ω (circle, figure eight)", "rad/s")
        self.parameter("phase", 0.0, "phase φ at t = 0 (circle, figure eight)", "rad")
        self.parameter("velocity_u", 3.0, "image velocity along u (line)", "px/s")
        self.parameter("velocity_v", 3.0, "image velocity along v (line)", "px/s")
        self.output("u_d", 0.0, "desired image point, u", "px")
        self.output("v_d", 0.0, "desired image point, v", "px")
        self.output("u_d_dot", 0.0, "desired image velocity, u", "px/s")
        self.output("v_d_dot", 0.0, "desired image velocity, v", "px/s")
        self.output("u_d_ddot", 0.0, "desired image acceleration, u", "px/s2")
        self.output("v_d_ddot", 0.0, "desired image acceleration, v", "px/s2")

    def setup(self) -> None:
        p = self.values
        self.trajectory = trajectory_from_shape(
            self.choice_value("shape"),  # shape, or shape_code
            center_u=p["center_u"],
            center_v=p["center_v"],
            amplitude_u=p["amplitude_u"],
            amplitude_v=p["amplitude_v"],
            angular_rate=p["angular_rate"],
            phase=p["phase"],
            velocity_u=p["velocity_u"],
            velocity_v=p["velocity_v"],
        )

    def parameter_warnings(self) -> list[str]:
        shape = str(self.choice_value("shape"))
        ignored = trajectory_parameters_ignored(
            shape, self.changed_parameters(ALL_TRAJECTORY_PARAMETERS))
        if not ignored:
            return []
        given = ", ".join(f"{n} = {self.values[n]!r}" for n in ignored)
        return [f"parameters not used by shape = {shape!r}, ignored: {given}"]

    def update_outputs(self) -> None:
        (u, v), (du, dv), (ddu, ddv) = self.trajectory.evaluate(self.time)
        out = self.values
        out["u_d"], out["v_d"] = u, v
        out["u_d_dot"], out["v_d_dot"] = du, dv
        out["u_d_ddot"], out["v_d_ddot"] = ddu, ddv

    def advance(self, t: float, h: float) -> None:
        """Nothing to integrate: the outputs are a function of time."""
