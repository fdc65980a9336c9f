"""The FMI adapter every wmr-fmu slave is built on (bundled into each FMU by the build).

- :mod:`.state` — the FMI 2.0 co-simulation state machine: :class:`FmiState` and the calls
  allowed in each state;
- :mod:`.ports` — :class:`Port` declarations, value coercion, the hot path's lookup tables;
- :mod:`.slave` — :class:`~.slave.WmrSlaveCore`, the framework-neutral slave base: the FMI entry
  points (each checked against the state machine), input/output checks, error handling, FMU state;
- :mod:`.fmi2` / :mod:`.fmi3` — :class:`WmrSlave`, the core on pythonfmu's ``Fmi2Slave`` (FMI 2.0)
  or pythonfmu3's ``Fmi3Slave`` (FMI 3.0). This package exports the FMI 2.0 one; an FMI 3.0 build
  (``wmr-fmu build --fmi 3``) bundles the package with the import below pointing at ``.fmi3``
  (and without ``fmi2.py``), so the slave scripts are the same for both.

Only the standard library and the framework (bundled in every FMU) are imported, and only relative
imports inside the package, so the build can copy it into each FMU under a unique package name.
"""

from .fmi2 import WmrSlave
from .ports import Port
from .slave import STATE_MAGIC, StepError
from .state import ALLOWED, FmiState

__all__ = ["ALLOWED", "STATE_MAGIC", "FmiState", "Port", "StepError", "WmrSlave"]
