"""Test FMU for the master: y = t; fails in the step starting at ``fail_at``.

``raise_exception`` true: a Python exception (pythonfmu turns it into fmi2Fatal; pythonfmu's
exception path is not clean enough to keep a test process healthy, so it is only used in a
subprocess). False: it logs an error and returns False from ``do_step`` (fmi2Error).
It logs one message per step, so the logger route can be checked too. ``fail_in_get`` true: the
step at ``fail_at`` succeeds and the ``fmi2GetReal`` of ``y`` after it logs an error instead
(fmi2Error with a runtime that returns the worst status logged during a call, as ours).
"""

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Status


class WmrTestFailing(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.fail_at = 1.0
        self.y = 0.0
        self.raise_exception = True
        self.fail_in_get = False
        self._get_fails = False
        self.register_variable(Boolean("raise_exception", causality=Fmi2Causality.parameter,
                                       variability=Fmi2Variability.fixed))
        self.register_variable(Real("fail_at", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed))
        self.register_variable(Boolean("fail_in_get", causality=Fmi2Causality.parameter,
                                       variability=Fmi2Variability.fixed))
        self.register_variable(Real("y", causality=Fmi2Causality.output, getter=self._y))

    def _y(self):
        if self._get_fails:
            self.log(f"deliberate failure getting y = {self.y:g}", Fmi2Status.error)
        return self.y

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):  # (our runtime: start only)
        pass

    def do_step(self, current_time, step_size):
        if current_time >= self.fail_at - 1e-12:
            if self.fail_in_get:
                self._get_fails = True
                self.y = current_time + step_size
                return True
            if self.raise_exception:
                raise RuntimeError(f"deliberate failure at t={current_time:g}")
            self.log(f"deliberate failure at t={current_time:g}", Fmi2Status.error)
            return False
        self.y = current_time + step_size
        self.log(f"stepped to {self.y:g}", Fmi2Status.warning if self.y > 0.5 else Fmi2Status.ok)
        return True
