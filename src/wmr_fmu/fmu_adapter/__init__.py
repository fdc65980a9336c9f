"""The FMI adapter every wmr-fmu slave is built on (bundled into each FMU by the build).

- :mod:`.state` — the FMI 2.0 co-simulation state machine: :class:`FmiState` and the calls
  allowed in each state;
- :mod:`.ports` — :class:`Port` declarations, value coercion, the hot path's lookup tables;
- :mod:`.slave` — :class:`WmrSlave`, the pythonfmu slave base class: the FMI entry points (each
  checked against the state machine), input/output checks, error handling, FMU state.

Only the standard library and pythonfmu (bundled in every FMU) are imported, and only relative
imports inside the package, so the build can copy it into each FMU under a unique package name.
"""

from .ports import Port
from .slave import STATE_MAGIC, StepError, WmrSlave
from .state import ALLOWED, FmiState

__all__ = ["ALLOWED", "STATE_MAGIC", "FmiState", "Port", "StepError", "WmrSlave"]
