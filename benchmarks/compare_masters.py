"""Our master vs libcosim vs FMPy's ``simulate_ssp`` on the same exported systems.

Every configuration is exported once as an SSP 1.0 archive (``wmr_fmu.ssp.export_ssp``, FMUs
from ``fmus/build``) and each tool runs *that archive*, interleaved (the order rotates every
repetition), ``--repeat`` times; printed: median wall times and the ratios to ours.

* **ours** — ``wmr_fmu.ssp.load_ssp`` + the master, in this process (FMPy ``FMU2Slave``);
* **libcosim** — ``python -m wmr_fmu.libcosim_run ARCHIVE`` in a subprocess (libcosim 0.11
  through libcosimpy; its stepping and whole-run times are read from its ``meta.json``, so
  Python's start-up is not counted; libcosim initialises inside its first step, so its stepping
  time includes initialisation);
* **simulate_ssp** — ``fmpy.ssp.simulation.simulate_ssp`` in this process, at its one step size.
  It ignores the SSD's parameter bindings, so the parameters are passed as a ``ParameterSet``;
  its ``set_value`` cannot set String parameters (camera ``preset``, plant ``mode``), so it is
  given one that also calls ``fmi2SetString`` — otherwise tcc would run a kinematic plant and
  upcc the pcc camera. Its stepping loop is untouched; the stepping time is measured from the
  start of its first ``do_step`` to the end of its last.

Configurations (the couplings are the same for every tool in a row):

* ``upcc`` at its own multi-rate steps (plant 5 ms, camera/controller/trajectory 10 ms), 20 s:
  ours with Jacobi (what libcosim does: sample-and-hold at shared communication points) and with
  the scenario's derived Gauss–Seidel; simulate_ssp cannot run several step sizes.
* ``upcc`` with every FMU at 10 ms (plant 10 RK4 sub-steps of 1 ms), 20 s: equal step counts
  for all three tools, Jacobi (simulate_ssp's scheme: all FMUs step, then all connections).
* ``tcc`` with every FMU at 0.1 ms (tcc's own multi-rate steps diverge under Jacobi, in
  libcosim and in our Jacobi alike — docs/interop.md), ``--tcc-stop`` s
  (default 1): equal step counts, Jacobi.

``--before SRC`` adds our master of another checkout (``PYTHONPATH=SRC``, e.g. a ``git archive``
of an older commit: its ``src``) as the tools ``before-jacobi`` / ``before-gs``, interleaved with
the others: a child process per repetition that runs the same archive once to warm up and once
timed (the times are measured inside it, as ours in this process; the FMUs are the archive's).

Run: ``.venv/bin/python benchmarks/compare_masters.py [--repeat 5] [--tcc-stop 1]
[--before /tmp/old/src]``
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from _systems import equal_rates, fmu_steps, load, with_coupling

from wmr_fmu import fmubuild
from wmr_fmu.master import Master, load_system
from wmr_fmu.scenario import Scenario
from wmr_fmu.ssp import export_ssp, load_ssp


@dataclass
class Config:
    label: str
    scenario: Scenario
    tools: tuple[str, ...]
    archive: Path | None = None


def run_ours(archive: Path, coupling: str | None) -> tuple[float, float, float]:
    """(stepping s, whole run s, final camera.u) of our master on ``archive``."""
    t0 = time.perf_counter()
    scenario = load_ssp(archive)
    if coupling is not None:
        scenario = with_coupling(scenario, coupling)
    system = load_system(scenario)
    with tempfile.TemporaryDirectory(prefix="wmr_bench_") as out:
        result = Master(system, Path(out), progress=False).run()
        last = _last_value(result.csv_path, "camera.u")
    whole = time.perf_counter() - t0
    return result.meta["stepping_wall_time_s"], whole, last


BEFORE_CHILD = """
import json, sys, tempfile, time
from pathlib import Path
sys.path.insert(0, sys.argv[3])
from _systems import with_coupling
from wmr_fmu.master import Master, load_system
from wmr_fmu.ssp import load_ssp
for k in range(2):  # warm-up, then the timed run
    t0 = time.perf_counter()
    scenario = with_coupling(load_ssp(Path(sys.argv[1])), sys.argv[2])
    with tempfile.TemporaryDirectory(prefix="wmr_bench_") as out:
        result = Master(load_system(scenario), Path(out), progress=False).run()
        with open(result.csv_path, encoding="utf-8") as f:
            header = [h.strip('"') for h in f.readline().strip().split(",")]
            for line in f:
                last = line
    whole = time.perf_counter() - t0
print(json.dumps([result.meta["stepping_wall_time_s"], whole,
                  float(last.split(",")[header.index("camera.u")])]))
"""


def run_before(archive: Path, coupling: str, src: Path) -> tuple[float, float, float]:
    """(stepping s, whole run s, final camera.u) of the master of ``src`` (a child process)."""
    env = {**{k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"},
           "PYTHONPATH": str(src)}
    done = subprocess.run([sys.executable, "-c", BEFORE_CHILD, str(archive), coupling,
                           str(Path(__file__).resolve().parent)], env=env, capture_output=True,
                          text=True, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"before failed: {done.stderr.strip()[-500:]}")
    stepping, whole, last = json.loads(done.stdout.strip().splitlines()[-1])
    return stepping, whole, last


def run_libcosim(archive: Path) -> tuple[float, float, float]:
    with tempfile.TemporaryDirectory(prefix="wmr_bench_cosim_") as out:
        done = subprocess.run([sys.executable, "-m", "wmr_fmu.libcosim_run", str(archive),
                               "--out", out], capture_output=True, text=True, check=False)
        if done.returncode != 0:
            raise RuntimeError(f"libcosim failed: {done.stderr.strip()[-500:]}")
        meta = json.loads((Path(out) / "meta.json").read_text())
        last = _last_value(Path(out) / "result.csv", "camera.u")
    return meta["stepping_wall_time_s"], meta["wall_time_s"], last


def _last_value(csv_path: Path, column: str) -> float:
    with open(csv_path, encoding="utf-8") as f:
        header = [h.strip('"') for h in f.readline().strip().split(",")]
        last = ""
        for line in f:
            last = line
    return float(last.split(",")[header.index(column)])


def _simulate_ssp_parameters(scenario: Scenario) -> Any:
    from fmpy import read_model_description
    from fmpy.ssp.ssd import Parameter, ParameterSet

    parameters = ParameterSet(name="benchmark")
    for name, spec in scenario.instances.items():
        md = read_model_description(str(scenario.resolve_fmu_path(spec)), validate=False)
        types = {v.name: v.type for v in md.modelVariables}
        for key, value in spec.parameters.items():
            parameters.parameters.append(Parameter(name=f"{name}.{key}", type=types[key],
                                                   value=value))
    return parameters


def run_simulate_ssp(archive: Path, scenario: Scenario) -> tuple[float, float, float]:
    import fmpy.ssp.simulation as sim

    step = float(next(iter(scenario.instances.values())).step)
    parameters = _simulate_ssp_parameters(load_ssp(archive))
    window = [0.0, 0.0]
    original_do_step: Callable[..., Any] = sim.do_step
    original_set_value: Callable[..., Any] = sim.set_value
    clock = time.perf_counter

    def do_step(component: Any, t: float, h: float) -> None:
        t0 = clock()
        if window[0] == 0.0:
            window[0] = t0
        original_do_step(component, t, h)
        window[1] = clock()

    def set_value(component: Any, name: str, value: Any) -> None:
        variable = component.variables[name]
        if variable.type == "String":
            component.fmu.setString([variable.valueReference], [str(value)])
        else:
            original_set_value(component, name, value)

    sim.do_step, sim.set_value = do_step, set_value
    try:
        t0 = clock()
        result = sim.simulate_ssp(str(archive), start_time=float(scenario.start_time),
                                  stop_time=float(scenario.stop_time), step_size=step,
                                  parameter_set=parameters)
        whole = clock() - t0
    finally:
        sim.do_step, sim.set_value = original_do_step, original_set_value
    return window[1] - window[0], whole, float(result["camera.u"][-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--upcc-stop", default="20")
    ap.add_argument("--tcc-stop", default="1")
    ap.add_argument("--before", type=Path, default=None,
                    help="src folder of another checkout: its master as before-jacobi/before-gs")
    args = ap.parse_args()
    fmubuild.build_all()
    upcc = load("upcc", args.upcc_stop)
    before: tuple[str, ...] = ()
    configs = [
        Config("upcc, own multi-rate steps (plant 5 ms, others 10 ms)", upcc,
               ("ours-jacobi", "ours-gs", "libcosim")),
        Config("upcc, every FMU at 10 ms", with_coupling(equal_rates(upcc, "0.01"), "jacobi"),
               ("ours-jacobi", "libcosim", "simulate_ssp")),
        Config("tcc, every FMU at 0.1 ms",
               with_coupling(equal_rates(load("tcc", args.tcc_stop), "0.0001"), "jacobi"),
               ("ours-jacobi", "libcosim", "simulate_ssp")),
    ]
    if args.before is not None:
        for c in configs:
            before = tuple(t.replace("ours", "before") for t in c.tools if t.startswith("ours"))
            c.tools = c.tools + before
    with tempfile.TemporaryDirectory(prefix="wmr_bench_ssp_") as tmp:
        for k, c in enumerate(configs):
            c.archive = export_ssp(c.scenario, Path(tmp) / f"system{k}.ssp")
        for c in configs:
            assert c.archive is not None
            runners: dict[str, Callable[[], tuple[float, float, float]]] = {
                "ours-jacobi": lambda c=c: run_ours(c.archive, "jacobi"),
                "ours-gs": lambda c=c: run_ours(c.archive, "gauss-seidel"),
                "libcosim": lambda c=c: run_libcosim(c.archive),
                "simulate_ssp": lambda c=c: run_simulate_ssp(c.archive, c.scenario),
            }
            if args.before is not None:
                src = args.before.resolve()
                runners["before-jacobi"] = lambda c=c, src=src: run_before(c.archive, "jacobi", src)
                runners["before-gs"] = lambda c=c, src=src: run_before(c.archive, "gauss-seidel",
                                                                       src)
            for tool in c.tools:  # warm-up (imports, extraction caches)
                if tool.startswith("ours"):
                    runners[tool]()
            stepping: dict[str, list[float]] = {t: [] for t in c.tools}
            whole: dict[str, list[float]] = {t: [] for t in c.tools}
            final: dict[str, float] = {}
            for r in range(args.repeat):
                order = c.tools[r % len(c.tools):] + c.tools[:r % len(c.tools)]
                for tool in order:
                    s, w, last = runners[tool]()
                    stepping[tool].append(s)
                    whole[tool].append(w)
                    final[tool] = last
            steps = fmu_steps(c.scenario)
            sim = float(c.scenario.stop_time - c.scenario.start_time)
            print(f"\n{c.label}: {sim:g} s simulated, {steps} FMU steps, "
                  f"median of {args.repeat}")
            print(f"  {'tool':14s} {'stepping s':>11s} {'µs/FMU step':>12s} {'x ours':>7s} "
                  f"{'whole run s':>12s} {'x ours':>7s}  final camera.u [px]")
            ref = c.tools[0]
            ref_s = statistics.median(stepping[ref])
            ref_w = statistics.median(whole[ref])
            for tool in c.tools:
                s = statistics.median(stepping[tool])
                w = statistics.median(whole[tool])
                print(f"  {tool:14s} {s:11.3f} {s / steps * 1e6:12.1f} {s / ref_s:7.2f} "
                      f"{w:12.3f} {w / ref_w:7.2f}  {final[tool]:.9g}")


if __name__ == "__main__":
    main()
