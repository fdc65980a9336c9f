"""Parameter sweeps and Monte Carlo studies of our co-simulations on Dask (see docs/sweeps.md).

* :mod:`.spec` — sweep files (base scenario, grid, random distributions, samples, master seed);
* :mod:`.worker` — one co-simulation per Dask task, FMUs extracted once per worker process;
* :mod:`.driver` — the client: cluster, runs in flight, failures, retries, resume, progress;
* :mod:`.store` — ``runs.csv`` written row by row, durably;
* :mod:`.report` — plots and the worst runs of a finished sweep.
"""

from .driver import SweepSummary, run_sweep
from .spec import RunSpec, Sweep, load_sweep, parse_sweep
from .store import read_runs

__all__ = ["RunSpec", "Sweep", "SweepSummary", "load_sweep", "parse_sweep", "read_runs",
           "run_sweep"]
