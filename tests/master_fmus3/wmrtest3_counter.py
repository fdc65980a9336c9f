"""FMI 3.0 types for the master: Int32, Boolean and Enumeration ports.

Inputs ``count`` (Int32) and ``flag`` (Boolean); parameter ``mode`` (Enumeration Mode: slow = 1,
fast = 2, start slow). After ``do_step``: ``steps`` (Int32) = mode x the number of steps so far,
``odd`` (Boolean) = the number of steps is odd, ``seen_count`` / ``seen_flag`` = the inputs it
had during the step, ``level`` (Enumeration Mode output) = mode, ``y`` (Float64) = steps / 2.
"""

import enum

from pythonfmu3 import (
    Boolean,
    Enumeration,
    EnumerationType,
    Float64,
    Fmi3Causality,
    Fmi3Slave,
    Fmi3Variability,
    Int32,
)


class Mode(enum.Enum):
    slow = 1
    fast = 2


def enumeration(name, **kwargs):
    var = Enumeration(name, **kwargs)
    # pythonfmu3 0.3 reads dimensions and size() of every Int64/Enumeration (Arrayable's), which
    # its Enumeration lacks
    var.dimensions = []
    var.size = lambda variables: 1
    return var


class WmrTest3Counter(Fmi3Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.time = 0.0
        self.count = 0
        self.flag = False
        self.mode = 1
        self.n = 0
        self.seen_count = 0
        self.seen_flag = False
        self.register_variable(Float64("time", causality=Fmi3Causality.independent,
                                       variability=Fmi3Variability.continuous))
        self.register_variable(Int32("count", causality=Fmi3Causality.input,
                                     variability=Fmi3Variability.discrete, start=0))
        self.register_variable(Boolean("flag", causality=Fmi3Causality.input,
                                       variability=Fmi3Variability.discrete, start=False))
        self.register_variable(enumeration("mode", causality=Fmi3Causality.parameter,
                                           variability=Fmi3Variability.fixed, start=1),
                               var_type=EnumerationType("Mode", values=Mode))
        self.register_variable(Int32("steps", causality=Fmi3Causality.output,
                                     variability=Fmi3Variability.discrete,
                                     getter=lambda: self.mode * self.n))
        self.register_variable(Boolean("odd", causality=Fmi3Causality.output,
                                       variability=Fmi3Variability.discrete,
                                       getter=lambda: self.n % 2 == 1))
        self.register_variable(Int32("seen_count", causality=Fmi3Causality.output,
                                     variability=Fmi3Variability.discrete))
        self.register_variable(Boolean("seen_flag", causality=Fmi3Causality.output,
                                       variability=Fmi3Variability.discrete))
        self.register_variable(enumeration("level", causality=Fmi3Causality.output,
                                           variability=Fmi3Variability.discrete,
                                           getter=lambda: self.mode),
                               var_type=EnumerationType("Mode", values=Mode))
        self.register_variable(Float64("y", causality=Fmi3Causality.output,
                                       getter=lambda: self.mode * self.n / 2.0))

    def do_step(self, current_time, step_size):
        self.n += 1
        self.seen_count = self.count
        self.seen_flag = self.flag
        return True
