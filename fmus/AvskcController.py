"""AvskcController FMU: the adaptive visual servoing kinematic controller (24), (32)-(37).

A sampled controller: its communication step is the control period. At each communication point
the command τ_K = (v_cmd, omega_cmd) of (24) is computed from the inputs at that point (direct
feedthrough) and held until the next; ``fmi2DoStep`` then advances the estimates φ̂_a, φ̂_b over
the step (explicit Euler of the projected laws). When ``visible`` is false the controller holds
its last command and freezes adaptation: an image point that is not a measurement is never used.
At the start there is nothing to hold: ``visible`` false when initialisation ends is fmi2Error.
Ports follow the published kinematic controller contract (``wmr_fmu.fmu_contract``).
"""

from pythonfmu import DefaultExperiment

from wmr_fmu.fmu_adapter import WmrSlave
from wmr_fmu.fmu_contract import (
    declare_estimate_parameters,
    declare_kinematic_inputs,
    declare_logging_outputs,
    require_measurement_at_start,
    write_logging_outputs,
)
from wmr_fmu.model.avskc import AvskcController as AvskcLaw
from wmr_fmu.model.avskc import AvskcGains
from wmr_fmu.model.projection import ParameterBox

#: False for the baseline: the same law with the estimates frozen at their initial values.
ADAPT = True


class AvskcController(WmrSlave):
    description = (
        "Adaptive visual servoing kinematic controller (AVSKC, eq. 24 with adaptation 32-37): "
        "image point and desired trajectory in, velocity command out; uncalibrated camera."
    )
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=20.0, step_size=0.001)
    direct_feedthrough = True
    lazy_outputs_after_step = True
    state_attributes = ("law", "held_command", "held_error")

    def declare(self) -> None:
        self.parameter("alpha", 10.0, "image error gain α of (24)", "1/s", minimum=0.0)
        gain_use = "" if ADAPT else " (unused: no adaptation)"
        self.parameter("adaptation_gain_a", 1e4, f"adaptation gain Φ_a (Φ_a I){gain_use}", "1",
                       minimum=0.0)
        self.parameter("adaptation_gain_b", 1e4, f"adaptation gain Φ_b (Φ_b I){gain_use}", "1",
                       minimum=0.0)
        declare_estimate_parameters(self)
        declare_kinematic_inputs(self)
        self.output("v_cmd", 0.0, "commanded linear velocity", "m/s")
        self.output("omega_cmd", 0.0, "commanded angular velocity", "rad/s")
        declare_logging_outputs(self)

    def setup(self) -> None:
        require_measurement_at_start(self)  # fmi2Error: no measurement to start from
        p = self.values
        gains = AvskcGains(p["alpha"], p["adaptation_gain_a"], p["adaptation_gain_b"])
        box_a = ParameterBox(tuple(self.vector("phi_a_lower_", 8)),
                             tuple(self.vector("phi_a_upper_", 8)), name="phi_a")
        box_b = ParameterBox(tuple(self.vector("phi_b_lower_", 5)),
                             tuple(self.vector("phi_b_upper_", 5)), name="phi_b")
        self.law = AvskcLaw(gains, box_a, box_b, self.vector("phi_a_initial_", 8),
                            self.vector("phi_b_initial_", 5), adapt=ADAPT)
        self.held_command = (0.0, 0.0)
        self.held_error = (0.0, 0.0)

    def _measurement(self) -> tuple:
        p = self.values
        return ((p["u"], p["v"]), (p["u_d"], p["v_d"]), (p["u_d_dot"], p["v_d_dot"]),
                p["theta"], p["x_b"], p["y_b"])

    def update_outputs(self) -> None:
        law = self.law
        if self.values["visible"]:
            y, y_d, yd_dot, theta, xb, yb = self._measurement()
            # this sample's command; fmi2DoStep's law.step reuses it (the law caches it)
            v, w, z_hat = law.evaluate(y, y_d, yd_dot, theta, xb, yb)
            command, error = (v, w), (y[0] - y_d[0], y[1] - y_d[1])
        else:
            command, error, z_hat = self.held_command, self.held_error, law.depth_estimate
        self.values["v_cmd"], self.values["omega_cmd"] = command
        write_logging_outputs(self, error, z_hat, law.phi_a, law.phi_b, law.projection_active)

    def advance(self, t: float, h: float) -> None:
        if not self.values["visible"]:
            return  # hold the last command, no adaptation on a missing measurement
        y, y_d, yd_dot, theta, xb, yb = self._measurement()
        self.held_command = self.law.step(h, y, y_d, yd_dot, theta, xb, yb)
        self.held_error = self.law.image_error
