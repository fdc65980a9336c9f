"""FMI 3.0 twin of ``tests/master_fmus/wmrtest_integrator.py``: x(t + h) = x(t) + h * u(t)."""

from pythonfmu3 import Float64, Fmi3Causality, Fmi3Slave, Fmi3Variability


class WmrTest3Integrator(Fmi3Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.x0 = 0.0
        self.u = 0.0
        self.x = 0.0
        self.time = 0.0
        self.register_variable(Float64("time", causality=Fmi3Causality.independent,
                                       variability=Fmi3Variability.continuous))
        self.register_variable(Float64("x0", causality=Fmi3Causality.parameter,
                                       variability=Fmi3Variability.fixed, start=0.0))
        self.register_variable(Float64("u", causality=Fmi3Causality.input, start=0.0))
        self.register_variable(Float64("x", causality=Fmi3Causality.output))

    def enter_initialization_mode(self):
        self.x = self.x0

    def exit_initialization_mode(self):
        self.x = self.x0

    def do_step(self, current_time, step_size):
        self.x = self.x + step_size * self.u
        return True
