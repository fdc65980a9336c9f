"""Test FMU for the master: x' = u with the input held over the step (exact for sample-and-hold).

No direct feed-through: x(t + h) = x(t) + h * u(t).
"""

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class WmrTestIntegrator(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.x0 = 0.0
        self.u = 0.0
        self.x = 0.0
        self.register_variable(Real("x0", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed))
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("x", causality=Fmi2Causality.output))

    def exit_initialization_mode(self):
        self.x = self.x0

    def enter_initialization_mode(self):
        self.x = self.x0

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):  # (our runtime: start only)
        pass

    def do_step(self, current_time, step_size):
        self.x = self.x + step_size * self.u
        return True
