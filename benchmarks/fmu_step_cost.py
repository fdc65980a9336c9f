"""Cost of one FMU step through FMI, per instance, for one or more builds of our FMUs.

For each scenario (default ``upcc`` 20 s and ``tlc`` 1 s at their own rates) and each FMU build
(default: the current build in ``fmus/build``; ``--fmus DIR=LABEL`` adds others, e.g. FMUs built
from an older commit), the master runs the scenario with every raw FMI call of the hot loop
timed per instance. Printed per instance: µs of FMI calls (``fmi2DoStep`` + ``fmi2Get*`` +
``fmi2Set*``) per step of that instance, median over ``--repeat`` runs; the builds are run
interleaved (build A, build B, A, B, …) so the ratio holds on a noisy machine. Also the untimed
stepping wall time of each build.

Run: ``.venv/bin/python benchmarks/fmu_step_cost.py [--fmus /tmp/old=before] [--repeat 5]``

To compare against the FMUs of another commit::

    git archive <commit> | tar -x -C /tmp/old-src
    PYTHONPATH=/tmp/old-src/src .venv/bin/python -c \
        "from pathlib import Path; from wmr_fmu.fmubuild import build_all; build_all(Path('/tmp/old'))"
    .venv/bin/python benchmarks/fmu_step_cost.py --fmus /tmp/old=before
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path

from wmr_fmu import fmubuild
from wmr_fmu.master import Master, Observer, load_system
from wmr_fmu.master.observers import RawCall
from wmr_fmu.scenario import load_scenario, with_overrides

REPO = Path(__file__).resolve().parents[1]
DEFAULT_CASES = ("upcc:20", "tlc:1")


class PerInstanceTimer(Observer):
    """Wraps raw FMI functions; accumulates ns per (instance, function)."""

    def __init__(self) -> None:
        self.ns: dict[tuple[str, str], int] = defaultdict(int)
        self.calls: dict[tuple[str, str], int] = defaultdict(int)

    def wrap_call(self, instance: str, function: str, call: RawCall) -> RawCall:
        ns, calls = self.ns, self.calls
        clock = time.perf_counter_ns
        key = (instance, function)

        def timed(*args: object) -> int:
            t0 = clock()
            status = call(*args)
            ns[key] += clock() - t0
            calls[key] += 1
            return status

        return timed


def resolver_for(directory: Path | None) -> Callable[[str], Path] | None:
    if directory is None:
        return None

    def resolve(name: str) -> Path:
        return directory / f"{name}.fmu"

    return resolve


def run(scenario: Path, stop: str, fmu_dir: Path | None, timed: bool) -> dict:
    sc = with_overrides(load_scenario(scenario), stop_time=stop)
    system = load_system(sc, resolver_for(fmu_dir))
    timer = PerInstanceTimer() if timed else None
    with tempfile.TemporaryDirectory(prefix="wmr_bench_") as out:
        master = Master(system, Path(out), progress=False, observers=[timer] if timer else [])
        result = master.run()
    meta = result.meta
    per_step: dict[str, float] = {}
    fmu_of: dict[str, str] = {}
    if timer is not None:
        for name, info in meta["instances"].items():
            total = sum(v for (inst, _), v in timer.ns.items() if inst == name)
            per_step[name] = total / max(info["steps_done"], 1) / 1e3
            fmu_of[name] = Path(str(info["fmu"])).stem
    return {"stepping": meta["stepping_wall_time_s"], "per_step": per_step, "fmu": fmu_of,
            "steps": {n: i["steps_done"] for n, i in meta["instances"].items()}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fmus", action="append", default=[],
                    help="DIR=LABEL: another directory of built FMUs to compare (repeatable)")
    ap.add_argument("--case", action="append", default=None,
                    help="SCENARIO:STOP_TIME (default: upcc:20 and tlc:1)")
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()

    fmubuild.build_all()  # current sources, into fmus/build (no-op when up to date)
    builds: list[tuple[str, Path | None]] = [("current", None)]
    for item in args.fmus:
        d, _, label = item.partition("=")
        builds.append((label or d, Path(d).resolve()))
    for case in args.case or DEFAULT_CASES:
        name, _, stop = case.partition(":")
        path = Path(name) if name.endswith(".toml") else REPO / "scenarios" / f"{name}.toml"
        for _, d in builds:  # warm-up: extraction caches, imports
            run(path, "0.1", d, timed=False)
        plain: dict[str, list[float]] = {label: [] for label, _ in builds}
        per: dict[str, dict[str, list[float]]] = {label: defaultdict(list) for label, _ in builds}
        last: dict[str, dict] = {}
        for _ in range(args.repeat):
            for label, d in builds:
                plain[label].append(run(path, stop, d, timed=False)["stepping"])
                r = run(path, stop, d, timed=True)
                last[label] = r
                for inst, us in r["per_step"].items():
                    per[label][inst].append(us)
        first = builds[0][0]
        info = last[first]
        print(f"\n{path.stem} ({stop} s), steps {info['steps']}, median of {args.repeat}")
        head = "".join(f"{label:>14s}" for label, _ in builds)
        ratios = "".join(f"{label + '/' + first:>16s}" for label, _ in builds[1:])
        print(f"  {'instance':12s} {'FMU':18s}{head}{ratios}   (µs of FMI calls per step)")
        for inst in info["per_step"]:
            meds = [statistics.median(per[label][inst]) for label, _ in builds]
            cells = "".join(f"{m:14.1f}" for m in meds)
            rcells = "".join(f"{m / meds[0]:16.2f}" for m in meds[1:])
            print(f"  {inst:12s} {info['fmu'][inst]:18s}{cells}{rcells}")
        meds = [statistics.median(plain[label]) for label, _ in builds]
        cells = "".join(f"{m:14.3f}" for m in meds)
        rcells = "".join(f"{m / meds[0]:16.2f}" for m in meds[1:])
        print(f"  {'stepping wall time [s], untimed':31s}{cells}{rcells}")


if __name__ == "__main__":
    main()
