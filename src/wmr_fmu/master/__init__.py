"""Multi-rate co-simulation master on :class:`fmpy.fmi2.FMU2Slave`.

The parts, each in its own module:

* :mod:`.checks` — loading a scenario's FMUs and every static check (connections, parameters,
  units, recorded signals, algebraic loops): :func:`load_system`;
* :mod:`.signals` — the signal tables and each instance's prepared FMI calls;
* :mod:`.coupling` — one class per coupling scheme (Jacobi, derived and ordered Gauss–Seidel),
  each giving the actions at a communication point;
* :mod:`.runner` — the life of a run and its hot loop: :class:`Master`, :func:`run_scenario`;
* :mod:`.observers` — what watches a run (recorders, watchdog, sweep guard, timers) and may ask
  it to stop;
* :mod:`.record` — ``meta.json``;
* :mod:`.pool` — warm instances reset between the runs of one process (sweep workers);
* :mod:`.fmu`, :mod:`.graph`, :mod:`.timebase`, :mod:`.recorder` — FMU instances, the connection
  graph, the integer time base, ``result.csv``.
"""

from .checks import LoadedSystem, check_scenario, default_fmu_resolver, load_system
from .observers import Observer
from .pool import InstancePool
from .record import RunResult
from .recorder import MemoryRecorder
from .runner import Master, SimulationFailedError, run_scenario
from .timebase import TimeBase, build_time_base, exact_seconds

__all__ = [
    "InstancePool",
    "LoadedSystem",
    "Master",
    "MemoryRecorder",
    "Observer",
    "RunResult",
    "SimulationFailedError",
    "TimeBase",
    "build_time_base",
    "check_scenario",
    "default_fmu_resolver",
    "exact_seconds",
    "load_system",
    "run_scenario",
]
