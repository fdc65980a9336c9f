"""FMI 3.0 twin of ``tests/master_fmus/wmrtest_ramp.py``: y = offset + slope * t (no inputs)."""

from pythonfmu3 import Float64, Fmi3Causality, Fmi3Slave, Fmi3Variability


class WmrTest3Ramp(Fmi3Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.slope = 1.0
        self.offset = 0.0
        self.time = 0.0
        self.register_variable(Float64("time", causality=Fmi3Causality.independent,
                                       variability=Fmi3Variability.continuous))
        self.register_variable(Float64("slope", causality=Fmi3Causality.parameter,
                                       variability=Fmi3Variability.fixed, start=1.0))
        self.register_variable(Float64("offset", causality=Fmi3Causality.parameter,
                                       variability=Fmi3Variability.fixed, start=0.0))
        self.register_variable(Float64("y", causality=Fmi3Causality.output,
                                       getter=lambda: self.offset + self.slope * self.time))

    def setup_experiment(self, start_time):
        self.time = start_time

    def do_step(self, current_time, step_size):
        self.time = current_time + step_size
        return True
