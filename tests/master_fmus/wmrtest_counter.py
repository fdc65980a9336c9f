"""Test FMU for the master: reports the communication points and inputs it was given.

Outputs after ``do_step(t, h)``: ``steps`` (Integer, number of steps so far), ``last_time`` = t,
``last_step`` = h, ``end_time`` = t + h, ``seen`` = the Real input ``u`` it had during the step,
``seen_flag`` / ``seen_count`` = the Boolean / Integer inputs it had, ``odd`` = steps is odd.
"""

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Integer, Real


class WmrTestCounter(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.flag = False
        self.count = 0
        self.steps = 0
        self.last_time = -1.0
        self.last_step = -1.0
        self.end_time = 0.0
        self.seen = 0.0
        self.seen_flag = False
        self.seen_count = 0
        self.odd = False
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Boolean("flag", causality=Fmi2Causality.input))
        self.register_variable(Integer("count", causality=Fmi2Causality.input))
        self.register_variable(Integer("steps", causality=Fmi2Causality.output))
        self.register_variable(Real("last_time", causality=Fmi2Causality.output))
        self.register_variable(Real("last_step", causality=Fmi2Causality.output))
        self.register_variable(Real("end_time", causality=Fmi2Causality.output))
        self.register_variable(Real("seen", causality=Fmi2Causality.output))
        self.register_variable(Boolean("seen_flag", causality=Fmi2Causality.output))
        self.register_variable(Integer("seen_count", causality=Fmi2Causality.output))
        self.register_variable(Boolean("odd", causality=Fmi2Causality.output))

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):  # (our runtime: start only)
        self.end_time = start_time

    def do_step(self, current_time, step_size):
        self.steps += 1
        self.last_time = current_time
        self.last_step = step_size
        self.end_time = current_time + step_size
        self.seen = self.u
        self.seen_flag = bool(self.flag)
        self.seen_count = int(self.count)
        self.odd = self.steps % 2 == 1
        return True
