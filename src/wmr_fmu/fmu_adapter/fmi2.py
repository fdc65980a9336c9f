"""``WmrSlave`` for FMI 2.0: :class:`~.slave.WmrSlaveCore` on pythonfmu's ``Fmi2Slave``.

pythonfmu calls the core's entry points by their FMI 2.0 names (``get_real``, ``do_step``
returning a bool, ...); what is left here is registering the ports as pythonfmu variables.
Imports only the standard library and pythonfmu (bundled in every FMI 2.0 FMU).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from pythonfmu import Fmi2Slave
from pythonfmu.enums import Fmi2Causality, Fmi2Initial, Fmi2Variability
from pythonfmu.variables import Boolean, Integer, Real, ScalarVariable, String

from .ports import Port
from .slave import WmrSlaveCore

VARIABLE_CLASSES: dict[str, type[ScalarVariable]] = {
    "Real": Real,
    "Integer": Integer,
    "Boolean": Boolean,
    "String": String,
}


class WmrSlave(WmrSlaveCore, Fmi2Slave):
    """Base class of every wmr-fmu slave, FMI 2.0 co-simulation (pythonfmu)."""

    def _register_port(self, port: Port, get: Callable[[], Any],
                       set_: Callable[[Any], None]) -> int:
        variable = VARIABLE_CLASSES[port.type](
            port.name,
            causality=Fmi2Causality[port.causality],
            variability=Fmi2Variability[port.variability],
            description=port.description,
            initial=Fmi2Initial.calculated if port.causality == "output" else None,
            getter=get,
            setter=set_,
        )
        self.register_variable(variable, nested=False)
        return variable.value_reference
