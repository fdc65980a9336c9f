"""Stepping speed of the AVSDC scenarios (issue 14, target 5: ``tcc`` ≥ 5× real time), against
another checkout, interleaved in one run.

Every measurement is a fresh process that loads a scenario, runs it with our master
(``Master.run``: ``result.csv`` and ``meta.json`` into a temporary folder, no progress bar)
``--runs`` times and reports the best ``stepping_wall_time_s`` of the meta (the step loop only:
no loading, instantiation or final CSV flush). Candidates: *now* (this checkout, its
``fmus/build``) and, with ``--before SRC``, the ``src`` folder of another checkout run with
``PYTHONPATH=SRC`` (its own FMU builds in its checkout's ``fmus/build``; build them first, see
``benchmarks/README.md``). Scenarios and trees alternate with a rotating order, ``--repeat``
times; printed: medians (min–max) of the per-process bests, × real time (simulated seconds per
second of stepping), µs per FMU step and the ratio before / now, for the stepping wall time and
for the process's CPU time from the end of initialisation to the end of the run (an observer's
``initialized`` and ``run_finished``: the step loop plus the last CSV chunk and the clean-up),
which a loaded machine disturbs less than the wall time.

``--split``: where the stepping time of this checkout goes instead, per scenario, in-process:
an observer that sees the batched calls (``wraps_batches``) times every foreign call per
instance (``wmrFmi2Batch`` included: the FMU's Python, pythonfmu's C++ layer and the ctypes
call); the rest of the stepping wall time, less the wrappers' own calibrated cost, is the
master's loop (plan, signal table, recording). Best of ``--runs``.

Run: ``.venv/bin/python benchmarks/avsdc_speed.py --before /tmp/tcc_before/src [--repeat 5]
[--cases tcc:2,tlc:2,upcc:20]`` or ``.venv/bin/python benchmarks/avsdc_speed.py --split``
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

from wmr_fmu import fmubuild

CHILD = r"""
import json, sys, tempfile
from pathlib import Path
import wmr_fmu
from wmr_fmu.master import Master, load_system
from wmr_fmu.scenario import load_scenario, with_overrides
root, name, stop, runs = Path(sys.argv[1]), sys.argv[2], sys.argv[3], int(sys.argv[4])
scenario = with_overrides(load_scenario(root / "scenarios" / f"{name}.toml"), stop_time=stop)
import time
from wmr_fmu.master import Observer
class CpuClock(Observer):  # CPU time of this process from initialised to finished
    reads_table = False  # (it reads no outputs: the master may read recorded ones only where recorded)
    def initialized(self, run):
        self.t0 = time.process_time()
    def run_finished(self, run):
        self.cpu = time.process_time() - self.t0
stepping, cpu = [], []
for _ in range(runs):
    system = load_system(scenario)
    clock = CpuClock()
    with tempfile.TemporaryDirectory(prefix="wmr_bench_avsdc_") as out:
        meta = Master(system, Path(out), progress=False, observers=[clock]).run().meta
    assert meta["status"] == "ok", meta["status"]
    stepping.append(meta["stepping_wall_time_s"])
    cpu.append(clock.cpu)
print(json.dumps({"package": wmr_fmu.__file__, "stepping": min(stepping), "cpu": min(cpu),
                  "simulated": meta["simulated_until"] - meta["start_time"],
                  "fmu_steps": sum(i["steps_done"] for i in meta["instances"].values())}))
"""


def measure(root: Path, env: dict[str, str], name: str, stop: str, runs: int) -> dict:
    done = subprocess.run([sys.executable, "-c", CHILD, str(root), name, stop, str(runs)],
                          env=env, cwd=root, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise SystemExit(f"{name} in {root} failed ({done.returncode}):\n{done.stderr[-2000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def split(cases: list[tuple[str, str]], runs: int) -> None:
    """Per-instance time inside foreign calls (batches included) and the master's remainder."""
    import tempfile
    import time
    from collections import defaultdict
    from collections.abc import Callable

    from master_overhead import wrapper_overhead_s

    from wmr_fmu.master import Master, Observer, load_system
    from wmr_fmu.scenario import load_scenario, with_overrides

    class BatchTimer(Observer):
        wraps_batches = True

        def __init__(self) -> None:
            self.ns: dict[str, int] = defaultdict(int)
            self.calls = 0

        def wrap_call(self, instance: str, function: str, call: Callable[..., int]
                      ) -> Callable[..., int]:
            ns, clock = self.ns, time.perf_counter_ns

            def timed(*args: object) -> int:
                t0 = clock()
                status = call(*args)
                ns[instance] += clock() - t0
                self.calls += 1
                return status

            return timed

    root = Path(__file__).resolve().parent.parent
    overhead = wrapper_overhead_s()
    for name, stop in cases:
        scenario = with_overrides(load_scenario(root / "scenarios" / f"{name}.toml"),
                                  stop_time=stop)
        best: tuple[float, BatchTimer, dict] | None = None
        for _ in range(runs):
            timer = BatchTimer()
            with tempfile.TemporaryDirectory(prefix="wmr_bench_avsdc_") as out:
                meta = Master(load_system(scenario), Path(out), progress=False,
                              observers=[timer]).run().meta
            if best is None or meta["stepping_wall_time_s"] < best[0]:
                best = (meta["stepping_wall_time_s"], timer, meta)
        assert best is not None
        wall, timer, meta = best
        steps = {n: i["steps_done"] for n, i in meta["instances"].items()}
        inside = sum(timer.ns.values()) * 1e-9
        wrappers = overhead * timer.calls
        master = wall - inside - wrappers
        sim = meta["simulated_until"] - meta["start_time"]
        print(f"{name} {stop} s: stepping {wall:.3f} s ({sim / wall:.2f}× real time, "
              f"{timer.calls} foreign calls, {timer.calls / sum(steps.values()):.2f} per FMU step)")
        for inst, ns in sorted(timer.ns.items(), key=lambda kv: -kv[1]):
            print(f"  {inst:12s} {ns * 1e-9:7.3f} s {100 * ns * 1e-9 / wall:5.1f} %  "
                  f"{ns / 1e3 / max(steps[inst], 1):6.2f} µs per step ({steps[inst]} steps)")
        print(f"  {'master':12s} {master:7.3f} s {100 * master / wall:5.1f} %  "
              f"(timing wrappers {wrappers:.3f} s, removed)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", type=Path, default=None,
                    help="src folder of another checkout (its FMUs built in its fmus/build)")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--runs", type=int, default=2, help="runs per process (best taken)")
    ap.add_argument("--cases", default="tcc:2,tlc:2,upcc:20",
                    help="scenario:stop_time list (default tcc:2,tlc:2,upcc:20)")
    ap.add_argument("--split", action="store_true",
                    help="where this checkout's stepping time goes (in-process), no --before")
    args = ap.parse_args()
    fmubuild.build_all()
    if args.split:
        split([tuple(c.split(":", 1)) for c in args.cases.split(",")], max(args.runs, 3))
        return
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env.pop("PYTHONPATH", None)
    root = Path(__file__).resolve().parent.parent
    trees: dict[str, tuple[Path, dict[str, str]]] = {"now": (root, env)}
    if args.before is not None:
        src = args.before.resolve()
        trees["before"] = (src.parent, {**env, "PYTHONPATH": str(src)})
    cases = [tuple(c.split(":", 1)) for c in args.cases.split(",")]
    keys = [(case, tree) for case in cases for tree in trees]
    for (name, _stop), tree in keys:  # warm-up, and which package each tree really runs
        got = measure(*trees[tree], name, "0.05", 1)
        print(f"  {tree}: {got['package']}")
    results: dict[tuple, list[dict]] = {k: [] for k in keys}
    for r in range(args.repeat):
        k = r % len(keys)
        for (name, stop), tree in keys[k:] + keys[:k]:
            results[((name, stop), tree)].append(measure(*trees[tree], name, stop, args.runs))
    print(f"stepping wall time, median (min–max) of {args.repeat} processes, each the best of "
          f"{args.runs} runs:")
    for case in cases:
        name, stop = case
        for what, key in (("stepping wall", "stepping"), ("CPU, initialised to finished", "cpu")):
            line = []
            med: dict[str, float] = {}
            for tree in trees:
                rows = results[(case, tree)]
                times = [x[key] for x in rows]
                med[tree] = m = statistics.median(times)
                sim, steps = rows[0]["simulated"], rows[0]["fmu_steps"]
                line.append(f"{tree} {m:.3f} s ({min(times):.3f}–{max(times):.3f}) = "
                            f"{sim / m:.2f}× real time, {m / steps * 1e6:.1f} µs/FMU step")
            print(f"  {name} {stop} s ({rows[0]['fmu_steps']} FMU steps), {what}: "
                  + "; ".join(line))
            if "before" in med:
                best = min(x[key] for x in results[(case, "before")]) / min(
                    x[key] for x in results[(case, "now")])
                print(f"    before / now = {med['before'] / med['now']:.2f} (medians), "
                      f"{best:.2f} (minimums)")


if __name__ == "__main__":
    main()
