"""Test FMU for the master: a ramp source y = offset + slope * t (no inputs).

The output is valid at the FMU's current time: after ``do_step(t, h)`` it is y(t + h); in
initialisation mode it is y(start).
"""

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class WmrTestRamp(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.slope = 1.0
        self.offset = 0.0
        self.time = 0.0
        self.register_variable(Real("slope", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed))
        self.register_variable(Real("offset", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed))
        self.register_variable(Real("y", causality=Fmi2Causality.output,
                                    getter=lambda: self.offset + self.slope * self.time))

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):  # (our runtime: start only)
        self.time = start_time

    def do_step(self, current_time, step_size):
        self.time = current_time + step_size
        return True
