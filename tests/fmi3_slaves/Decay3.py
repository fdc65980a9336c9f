"""A small pythonfmu3 Model Exchange slave for the FMI 3 runtime tests (tests/test_fmu_runtime3.py).

x' = -k x, x(0) = 1, so x(t) = exp(-k t); one event indicator z = x - 1/2 (a state event at
t = ln 2 / k) and a counter of the fmi3UpdateDiscreteStates calls.
"""

from pythonfmu3 import (
    Float64,
    Fmi3Causality,
    Fmi3Initial,
    Fmi3SlaveBase,
    Fmi3Variability,
    Int32,
    ModelExchange,
)
from pythonfmu3.modelexchange import Fmi3UpdateDiscreteStatesResult


class Decay3(Fmi3SlaveBase, ModelExchange):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.time = 0.0
        self.k = 1.0
        self.x = 1.0
        self.derx = 0.0
        self.updates = 0
        self.register_variable(Float64("time", causality=Fmi3Causality.independent,
                                       variability=Fmi3Variability.continuous))
        self.register_variable(Float64("x", causality=Fmi3Causality.output, start=1.0,
                                       variability=Fmi3Variability.continuous,
                                       initial=Fmi3Initial.exact))
        self.register_variable(Float64("derx", causality=Fmi3Causality.local,
                                       variability=Fmi3Variability.continuous, derivative=1))
        self.register_variable(Float64("k", causality=Fmi3Causality.parameter,
                                       variability=Fmi3Variability.fixed, start=1.0))
        self.register_variable(Float64("z", causality=Fmi3Causality.local,
                                       variability=Fmi3Variability.continuous,
                                       getter=lambda: self.x - 0.5), has_event_indicator=True)
        self.register_variable(Int32("updates", causality=Fmi3Causality.output,
                                     variability=Fmi3Variability.discrete))

    def get_continuous_state_derivatives(self):
        self.derx = -self.k * self.x
        return [self.derx]

    def get_event_indicators(self):
        return [self.x - 0.5]

    def update_discrete_states(self):
        self.updates += 1
        return Fmi3UpdateDiscreteStatesResult()
