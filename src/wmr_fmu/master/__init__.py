"""Multi-rate co-simulation master on :class:`fmpy.fmi2.FMU2Slave` (see :mod:`.system`)."""

from .system import (
    LoadedSystem,
    Master,
    RunResult,
    SimulationFailedError,
    default_fmu_resolver,
    load_system,
    run_scenario,
)
from .timebase import TimeBase, build_time_base, exact_seconds

__all__ = [
    "LoadedSystem",
    "Master",
    "RunResult",
    "SimulationFailedError",
    "TimeBase",
    "build_time_base",
    "default_fmu_resolver",
    "exact_seconds",
    "load_system",
    "run_scenario",
]
