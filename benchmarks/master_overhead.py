"""Master overhead on a scenario at its default rates (default: ``scenarios/upcc.toml``).

Prints wall time, real-time factor, and the share of the stepping wall time spent inside FMU
calls (fmi2DoStep / Get / Set, measured around each raw C call) vs in the master itself.
Targets (issue 4): master share ≤ 15 %, whole scenario ≥ 50× faster than real time on one core.

Run: ``.venv/bin/python benchmarks/master_overhead.py [SCENARIO] [--stop-time T] [--repeat N]``
Two kinds of runs: *plain* (no instrumentation: wall time and real-time factor) and *timed*
(every FMU call wrapped with a ``perf_counter_ns`` pair, the wrapper's own per-call cost
calibrated on a trivial C function and removed from the wall time). The share with the wrapper
cost counted as master (an upper bound) is printed too. The plain runs are made with the
master's step loop in C (its default where it applies) and in Python (``WMR_FMU_STEP_LOOP=python``),
interleaved; a timed run always steps in Python (its wrappers see each call).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path

from wmr_fmu.master import Master, Observer, load_system
from wmr_fmu.master.observers import RawCall
from wmr_fmu.scenario import load_scenario, with_overrides

REPO = Path(__file__).resolve().parents[1]


class CallTimer(Observer):
    """Wraps raw FMI functions; accumulates nanoseconds and call counts per function name."""

    def __init__(self) -> None:
        self.ns: dict[str, int] = defaultdict(int)
        self.calls: dict[str, int] = defaultdict(int)

    def wrap_call(self, instance: str, function: str, call: RawCall) -> RawCall:
        return self.timed(function, call)

    def timed(self, name: str, fn: Callable[..., int]) -> Callable[..., int]:
        ns, calls = self.ns, self.calls
        clock = time.perf_counter_ns

        def timed(*args: object) -> int:
            t0 = clock()
            status = fn(*args)
            ns[name] += clock() - t0
            calls[name] += 1
            return status

        return timed

    @property
    def total_s(self) -> float:
        return sum(self.ns.values()) * 1e-9


def wrapper_overhead_s(n: int = 200_000) -> float:
    """Seconds a :class:`CallTimer` wrapper adds per call outside its own measured interval,
    calibrated on a trivial C function (libc ``abs``) through ctypes."""
    import ctypes

    libc_abs = ctypes.CDLL(None).abs
    libc_abs.argtypes = [ctypes.c_int]
    libc_abs.restype = ctypes.c_int
    timer = CallTimer()
    wrapped = timer.timed("abs", libc_abs)
    best = float("inf")
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(n):
            libc_abs(1)
        t1 = time.perf_counter()
        for _ in range(n):
            wrapped(1)
        t2 = time.perf_counter()
        inside = timer.ns["abs"] * 1e-9
        timer.ns.clear()
        # wrapped total = direct cost (inside the measured interval) + overhead outside it
        best = min(best, ((t2 - t1) - inside) / n)
        del t0
    return max(best, 0.0)


def run_once(scenario_path: Path, stop: str | None, timer: CallTimer | None,
             python_loop: bool = False) -> dict:
    """``python_loop``: the master's step loop in Python (``WMR_FMU_STEP_LOOP=python``; a timed
    run always has it: its wrappers see every call)."""
    sc = load_scenario(scenario_path)
    if stop is not None:
        sc = with_overrides(sc, stop_time=stop)
    system = load_system(sc)
    saved = os.environ.pop("WMR_FMU_STEP_LOOP", None)
    if python_loop:
        os.environ["WMR_FMU_STEP_LOOP"] = "python"
    try:
        with tempfile.TemporaryDirectory(prefix="wmr_bench_") as out:
            master = Master(system, Path(out), progress=False, observers=[timer] if timer else [])
            result = master.run()
    finally:
        os.environ.pop("WMR_FMU_STEP_LOOP", None)
        if saved is not None:
            os.environ["WMR_FMU_STEP_LOOP"] = saved
    return result.meta


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", nargs="?", default=str(REPO / "scenarios" / "upcc.toml"))
    ap.add_argument("--stop-time", default=None)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    path = Path(args.scenario)

    run_once(path, "0.1", None)  # warm-up: builds FMUs if needed, imports, caches
    # plain runs, the step loop in C and in Python interleaved (issue 14, round 5)
    runs: dict[bool, list[dict]] = {False: [], True: []}
    for r in range(args.repeat):
        for python_loop in ((False, True) if r % 2 == 0 else (True, False)):
            runs[python_loop].append(run_once(path, args.stop_time, None, python_loop))
    plain = runs[False]
    best = min(plain, key=lambda m: m["stepping_wall_time_s"])
    best_py = min(runs[True], key=lambda m: m["stepping_wall_time_s"])
    sim = best["simulated_until"] - best["start_time"]
    steps = {n: i["steps_done"] for n, i in best["instances"].items()}
    print(f"scenario {best['scenario']['name']}: {sim:g} s simulated, steps per FMU {steps}")
    print(f"  plain runs (best of {args.repeat}): stepping wall time "
          f"{best['stepping_wall_time_s']:.3f} s, whole run (load, init, write) "
          f"{best['wall_time_s']:.3f} s")
    print(f"  real-time factor: {best['real_time_factor']:.1f}x (stepping), "
          f"{sim / best['wall_time_s']:.1f}x (whole run)   target >= 50x")
    print(f"  step loop ({best['step_loop']}) vs the step loop in Python: stepping "
          f"{best['stepping_wall_time_s']:.3f} s vs {best_py['stepping_wall_time_s']:.3f} s "
          f"({best['stepping_wall_time_s'] / best_py['stepping_wall_time_s']:.2f}x; best of "
          f"{args.repeat} each, interleaved)")

    timer = CallTimer()
    timed = run_once(path, args.stop_time, timer)
    wall = timed["stepping_wall_time_s"]
    # calls made during set-up are included in the timer but are negligible (one per port)
    # the wrappers' own cost (calibrated) is neither FMU nor master time: remove it
    calls = sum(timer.calls.values())
    overhead = wrapper_overhead_s() * calls
    fmu_share = min(1.0, timer.total_s / (wall - overhead))
    wrapped_share = min(1.0, timer.total_s / wall)
    print(f"  timed run: stepping wall time {wall:.3f} s, inside FMU calls {timer.total_s:.3f} s")
    for name in sorted(timer.ns, key=timer.ns.get, reverse=True):  # type: ignore[arg-type]
        per = timer.ns[name] / max(timer.calls[name], 1) / 1e3
        print(f"    {name:16s} {timer.calls[name]:8d} calls {timer.ns[name] * 1e-9:8.3f} s "
              f"({per:6.1f} µs/call)")
    print(f"  timing wrappers: {calls} calls, {overhead:.3f} s of their own (calibrated)")
    print(f"  share of stepping wall time inside FMU calls: {100 * fmu_share:.1f} %, "
          f"in the master: {100 * (1 - fmu_share):.1f} %   target master <= 15 %")
    print(f"  (upper bound, wrappers counted as master: master "
          f"{100 * (1 - wrapped_share):.1f} %)")


if __name__ == "__main__":
    main()
