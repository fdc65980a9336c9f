"""A small pythonfmu3 Model Exchange slave for the FMI 3 runtime tests (tests/test_fmu_runtime3.py)."""

from pythonfmu3 import Float64, Fmi3Causality, Fmi3Initial, Fmi3SlaveBase, Fmi3Variability, ModelExchange


class Decay3(Fmi3SlaveBase, ModelExchange):
    """x' = -k x, x(0) = 1: x(t) = exp(-k t)."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.time = 0.0
        self.k = 1.0
        self.x = 1.0
        self.derx = 0.0
        self.register_variable(Float64("time", causality=Fmi3Causality.independent,
                                       variability=Fmi3Variability.continuous))
        self.register_variable(Float64("x", causality=Fmi3Causality.output, start=1.0,
                                       variability=Fmi3Variability.continuous,
                                       initial=Fmi3Initial.exact))
        self.register_variable(Float64("derx", causality=Fmi3Causality.local,
                                       variability=Fmi3Variability.continuous, derivative=1))
        self.register_variable(Float64("k", causality=Fmi3Causality.parameter,
                                       variability=Fmi3Variability.fixed, start=1.0))

    def get_continuous_state_derivatives(self):
        self.derx = -self.k * self.x
        return [self.derx]
