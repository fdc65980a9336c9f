"""A small pythonfmu3 Co-Simulation slave for the FMI 3 runtime tests (tests/test_fmu_runtime3.py).

y advances by gain * u * h per step (explicit Euler); a value of every type pythonfmu3 has; and
parameters that make a chosen step fail in each way a slave can fail.
"""

from pythonfmu3 import (
    Boolean,
    Float64,
    Fmi3Causality,
    Fmi3Slave,
    Fmi3Status,
    Fmi3StepResult,
    Fmi3Variability,
    Int32,
    Int64,
    String,
    UInt64,
)

TUNABLE = {"causality": Fmi3Causality.parameter, "variability": Fmi3Variability.tunable}


class Counter3(Fmi3Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.time = 0.0
        self.gain = 2.0
        self.u = 0.0
        self.y = 0.0
        self.steps = 0
        self.fail_at = -1  # do_step raises RuntimeError (an escaped exception: Fatal)
        self.interrupt_at = -1  # do_step raises KeyboardInterrupt (Error)
        self.error_at = -1  # do_step logs an error and returns True (Error)
        self.stop_at = -1  # do_step asks to terminate, with a warning
        self.event_at = -1  # do_step reports an event and an early return (the host allows none)
        self.discard_at = -1  # do_step returns False (Discard)
        self.big = -(2**40)
        self.ubig = 2**63 + 5
        self.active = True
        self.label = "start"
        self.register_variable(Float64("time", causality=Fmi3Causality.independent,
                                       variability=Fmi3Variability.continuous))
        self.register_variable(Float64("gain", start=2.0, **TUNABLE))
        self.register_variable(Float64("u", causality=Fmi3Causality.input, start=0.0))
        self.register_variable(Float64("y", causality=Fmi3Causality.output))
        self.register_variable(Int32("steps", causality=Fmi3Causality.output,
                                     variability=Fmi3Variability.discrete))
        for name in ("fail_at", "interrupt_at", "error_at", "stop_at", "event_at", "discard_at"):
            self.register_variable(Int32(name, start=-1, **TUNABLE))
        self.register_variable(Int64("big", start=-(2**40), **TUNABLE))
        self.register_variable(UInt64("ubig", start=2**63 + 5, **TUNABLE))
        self.register_variable(Boolean("active", start=True, **TUNABLE))
        self.register_variable(String("label", causality=Fmi3Causality.output,
                                      variability=Fmi3Variability.discrete))

    def do_step(self, current_time: float, step_size: float):
        if self.steps == self.fail_at:
            raise RuntimeError(f"boom at step {self.steps}")
        if self.steps == self.interrupt_at:
            raise KeyboardInterrupt
        if self.steps == self.discard_at:
            return False
        if self.active:
            self.y += self.gain * self.u * step_size
        self.steps += 1
        self.time = current_time + step_size
        self.label = f"step {self.steps}"
        if self.steps - 1 == self.error_at:
            self.log(f"bad input at step {self.steps - 1}", Fmi3Status.error)
        if self.steps == self.stop_at:
            self.log("stopping", Fmi3Status.warning)
            return Fmi3StepResult(status=Fmi3Status.warning, terminateSimulation=True)
        if self.steps - 1 == self.event_at:
            return Fmi3StepResult(eventHandlingNeeded=True, earlyReturn=True)
        return True
