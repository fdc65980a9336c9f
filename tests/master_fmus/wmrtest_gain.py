"""Test FMU for the master: a static gain y = k * u with direct feed-through.

The output is computed when it is read, so it reflects the input set at the same instant
(also in initialisation mode).
"""

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class WmrTestGain(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.k = 1.0
        self.u = 0.0
        self.register_variable(Real("k", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed))
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output,
                                    getter=lambda: self.k * self.u))

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):  # (our runtime: start only)
        pass

    def do_step(self, current_time, step_size):
        return True
