"""SinusoidalDisturbance: the disturbance f = [A sin(r t + φ), A cos(r t + φ)] of (58).

A source FMU (no inputs) for scenario ``tcc``: ``force`` [N] and ``torque`` [N·m] feed the dynamic
plant's ``disturbance_force`` / ``disturbance_torque``. The outputs are valid at the FMU's current
time (after ``fmi2DoStep(t, h)`` they are f(t + h); in initialisation mode f(start)); the plant
holds them over its step. Built on demand by ``wmr-fmu run`` from this script (pythonfmu); the
module name is unique because pythonfmu FMUs in one process share ``sys.modules``.
"""

import math

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real

#: Units and output dependencies, added to the XML by the on-demand build (wmr_fmu.master.scripts).
PORT_UNITS = {"amplitude": "N", "rate": "rad/s", "phase": "rad", "force": "N", "torque": "N.m"}
OUTPUT_DEPENDENCIES = {"force": [], "torque": []}


class SinusoidalDisturbance(Fmi2Slave):
    description = "Disturbance (58) of the paper: f = [A sin(r t + phase), A cos(r t + phase)]"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.amplitude = 3.0
        self.rate = 1.0
        self.phase = 0.0
        self.time = 0.0
        fixed = {"causality": Fmi2Causality.parameter, "variability": Fmi2Variability.fixed}
        self.register_variable(Real("amplitude", description="amplitude A [N, N.m]", **fixed))
        self.register_variable(Real("rate", description="angular rate r [rad/s]", **fixed))
        self.register_variable(Real("phase", description="phase at t = 0 [rad]", **fixed))
        self.register_variable(Real(
            "force", causality=Fmi2Causality.output, description="f_1 [N]",
            getter=lambda: self.amplitude * math.sin(self.rate * self.time + self.phase)))
        self.register_variable(Real(
            "torque", causality=Fmi2Causality.output, description="f_2 [N.m]",
            getter=lambda: self.amplitude * math.cos(self.rate * self.time + self.phase)))

    def setup_experiment(self, start_time, stop_time, tolerance):
        self.time = start_time

    def do_step(self, current_time, step_size):
        self.time = current_time + step_size
        return True
