"""FMI 3.0 model exchange FMU for the master: x' = -k x + u, x(0) = x0, output x.

With u = 0 the solution is x0 exp(-k t) (the master's RK4 converges to it with order 4).
"""

from pythonfmu3 import (
    Float64,
    Fmi3Causality,
    Fmi3Initial,
    Fmi3SlaveBase,
    Fmi3Variability,
    ModelExchange,
)


class WmrTest3Decay(Fmi3SlaveBase, ModelExchange):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.time = 0.0
        self.k = 1.0
        self.x0 = 1.0
        self.u = 0.0
        self.x = 1.0
        self.der_x = 0.0
        self.register_variable(Float64("time", causality=Fmi3Causality.independent,
                                       variability=Fmi3Variability.continuous))
        self.register_variable(Float64("x", causality=Fmi3Causality.output, start=1.0,
                                       variability=Fmi3Variability.continuous,
                                       initial=Fmi3Initial.exact))
        self.register_variable(Float64("der_x", causality=Fmi3Causality.local,
                                       variability=Fmi3Variability.continuous, derivative=1))
        self.register_variable(Float64("k", causality=Fmi3Causality.parameter,
                                       variability=Fmi3Variability.fixed, start=1.0))
        self.register_variable(Float64("x0", causality=Fmi3Causality.parameter,
                                       variability=Fmi3Variability.fixed, start=1.0))
        self.register_variable(Float64("u", causality=Fmi3Causality.input, start=0.0,
                                       variability=Fmi3Variability.continuous))

    def enter_initialization_mode(self):
        self.x = self.x0

    def exit_initialization_mode(self):
        self.x = self.x0

    def get_continuous_state_derivatives(self):
        self.der_x = -self.k * self.x + self.u
        return [self.der_x]
