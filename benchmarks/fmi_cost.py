"""The price of FMI: the same closed loop monolithic (``wmr_fmu.model`` called directly) and
through the FMUs and our master.

(i) **monolithic** — one Python loop over the model objects the FMUs wrap, built as
    ``wmr_fmu.sampled`` builds them (``PlantModel``,
    ``Camera``, the trajectory, ``AvskcController`` / ``AvsdcController``, the disturbance (58) —
    a source instance, or built into the plant when the scenario says so),
    with the scenario's own step sizes and exactly the master's derived Gauss–Seidel schedule:
    at a communication point the camera samples the robot, the controller computes its command
    from that frame, the desired point and the odometry at that point and advances its
    estimates, then the plant integrates over its step with the command held. A row of the
    same recorded signals is written at every output interval with the master's chunked CSV
    recorder. (``wmr_fmu.sampled.simulate_sampled`` is the same loop recording every signal;
    this one stays inline as a lean timing kernel.)
(ii) **FMI** — the scenario through the FMUs and our master (``Master.run``), recording the same
    signals.

Both compute the same numbers (the final image point is printed for both; it agrees to the last
digit or nearly so). Printed: median stepping time of each over ``--repeat`` interleaved runs
and the ratio (ii)/(i), the price of FMI; per communication step of the loop.

``--before SRC`` measures (i) and (ii) also with ``PYTHONPATH=SRC`` (another checkout's ``src``,
its own FMU builds in its checkout), in child processes alternating with children of this tree,
so the before and after figures come from one invocation; printed per tree: medians, the price
of FMI and the foreign calls per FMU step. (Without it, "before" is ``Master(lean=False)``, the
master's call pattern before issue 14, in this process.)

(ii) is also measured with the master's step loop in Python (``WMR_FMU_STEP_LOOP=python``,
issue 14 round 5: by default it runs in C, :mod:`wmr_fmu.master.cloop`), interleaved.

Run: ``.venv/bin/python benchmarks/fmi_cost.py [--repeat 5] [--upcc-stop 20] [--tcc-stop 2]
[--before /tmp/old/src]``
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from fractions import Fraction
from pathlib import Path
from typing import Any

from _systems import fmu_steps, load

from wmr_fmu import fmubuild
from wmr_fmu.master import Master, Observer, load_system
from wmr_fmu.master.recorder import CsvRecorder
from wmr_fmu.model import PlantModel, camera_from_preset, trajectory_from_shape
from wmr_fmu.sampled import build_controller, build_plant
from wmr_fmu.scenario import PortRef, Scenario

RECORD = ("camera.u", "camera.v", "plant.x_b", "plant.y_b", "plant.theta")


def _plant(p: dict[str, Any]) -> tuple[PlantModel, bool]:
    """The plant as the WmrPlant FMU builds it (``wmr_fmu.sampled.build_plant``); True when it
    has a built-in disturbance (58) (evaluated at the RK4 stage times from the step's start)."""
    return build_plant(p), bool(float(p.get("disturbance_amplitude", 0.0)))


def _ticks(sc: Scenario) -> tuple[dict[str, int], int, int, Fraction]:
    tick = min(spec.step for spec in sc.instances.values())
    steps = {name: int(spec.step / tick) for name, spec in sc.instances.items()}
    for name, spec in sc.instances.items():
        if spec.step / tick != steps[name]:
            raise ValueError(f"{name}: step is not a multiple of the smallest step")
    return steps, int((sc.stop_time - sc.start_time) / tick), int(sc.output_interval / tick), tick


def _kernels() -> Any:
    """The compiled model kernels (``_wmr_kernels`` of this tree's runtime binary, loaded by
    ctypes as the FMUs' runtime offers them), or None (no compiler, or a tree without them)."""
    import ctypes

    try:
        binary = fmubuild.compile_runtime(Path(tempfile.gettempdir()) / "wmr_bench_kernels")
        make = ctypes.PyDLL(str(binary)).wmr_kernels_module if binary else None
    except AttributeError:  # a runtime without wmr_kernels.c
        return None
    if make is None:
        return None
    make.restype = ctypes.py_object
    try:
        return make()
    except ValueError:  # NULL: this Python lacks what the kernels need
        return None


def _use_kernels(law: Any, plant: PlantModel, dynamic: bool) -> bool:
    """Give the monolithic loop the kernels the FMUs use (where this tree has them)."""
    kernels = _kernels()
    if kernels is None or not hasattr(plant, "rk4_kernel"):
        return False
    from wmr_fmu.fmu_contract import avsdc_kernel

    plant.rk4_kernel = kernels.rk4_dynamic
    if dynamic:
        law.kernel = avsdc_kernel(law, kernels.avsdc_terms)
    return True


def monolithic(sc: Scenario, out: Path) -> tuple[float, float]:
    """The closed loop of ``sc`` (upcc- or tcc-like) without FMI. (stepping s, final u); with the
    compiled kernels (:func:`_use_kernels`) where the FMUs have them too."""
    inst = {name: dict(spec.parameters) for name, spec in sc.instances.items()}
    steps, n, out_every, tick = _ticks(sc)
    cam = camera_from_preset(str(inst["camera"].get("preset", "pcc")))
    plant, timed_plant = _plant(inst["plant"])
    tp = inst["trajectory"]
    traj = trajectory_from_shape(str(tp.get("shape", "circle")), **{
        k: float(v) for k, v in tp.items() if k != "shape"})
    dynamic = sc.instances["controller"].fmu == "AvsdcController"
    law: Any = build_controller(inst["controller"], sc.instances["controller"].fmu)
    _use_kernels(law, plant, dynamic)
    d = inst.get("disturbance", {})
    amp, rate, phase = (float(d.get("amplitude", 0.0)), float(d.get("rate", 1.0)),
                        float(d.get("phase", 0.0)))
    has_disturbance = "disturbance" in inst
    h = {name: float(spec.step) for name, spec in sc.instances.items()}
    n_cam, n_ctl, n_plant, n_traj = (steps["camera"], steps["controller"], steps["plant"],
                                     steps["trajectory"])
    substeps = int(inst["plant"].get("substeps", 1))
    num, den = tick.numerator, tick.denominator
    h_ctl, h_plant, h_dist = h["controller"], h["plant"], h.get("disturbance", 0.0)
    sin, cos = math.sin, math.cos

    recorder = CsvRecorder(out / "result.csv", list(RECORD))
    u = v = 0.0
    visible = True
    yd = yd_dot = yd_ddot = (0.0, 0.0)
    cmd = (0.0, 0.0)
    f1 = f2 = 0.0
    xb, yb, theta, vel, omega = plant.state
    t0 = time.perf_counter()
    for k in range(n + 1):
        t = (k * num) / den
        if k % n_plant == 0:
            xb, yb, theta, vel, omega = plant.state
        if k % n_traj == 0:
            yd, yd_dot, yd_ddot = traj.evaluate(t)
        if has_disturbance and k % steps["disturbance"] == 0:
            # the disturbance FMU's clock is its running sum current_time + step_size
            td = ((k - steps["disturbance"]) * num) / den + h_dist if k else 0.0
            f1, f2 = amp * sin(rate * td + phase), amp * cos(rate * td + phase)
        if k % n_cam == 0:
            xp, yp = plant.feature_point()
            depth = cam.depth(xp, yp)
            if depth > 0.0:
                uu, vv, _ = cam.project(xp, yp)
                uu += 0.0
                vv += 0.0
                if cam.in_image(uu, vv):
                    u, v, visible = uu, vv, True
                else:
                    visible = False
            else:
                visible = False
        if k % out_every == 0:
            recorder.append((t, u, v, xb, yb, theta))
        if k == n:
            break
        if k % n_ctl == 0 and visible:
            if dynamic:
                cmd = law.step(h_ctl, (u, v), yd, yd_dot, yd_ddot, theta, xb, yb, vel, omega)
            else:
                cmd = law.step(h_ctl, (u, v), yd, yd_dot, theta, xb, yb)
        if k % n_plant == 0:
            if timed_plant:
                plant.step(h_plant, cmd[0], cmd[1], f1, f2, substeps=substeps, t=t)
            elif dynamic:
                plant.step(h_plant, cmd[0], cmd[1], f1, f2, substeps=substeps)
            else:
                plant.step(h_plant, cmd[0], cmd[1], 0.0, 0.0, substeps=substeps)
    wall = time.perf_counter() - t0
    recorder.finish()
    return wall, u


def through_fmi(sc: Scenario, out: Path, counter: Observer | None = None,
                lean: bool = True, python_loop: bool = False) -> tuple[float, float]:
    """``lean=False``: the master as before issue 14 (every output read, every input set at
    every point, one foreign call per FMI function). ``python_loop``: the master's step loop in
    Python (``WMR_FMU_STEP_LOOP=python``), not in C (issue 14, round 5)."""
    sc = replace(sc, record=tuple(PortRef(*r.split(".")) for r in RECORD))
    saved = os.environ.get("WMR_FMU_STEP_LOOP")
    if python_loop:
        os.environ["WMR_FMU_STEP_LOOP"] = "python"
    try:
        result = Master(load_system(sc), out, progress=False, lean=lean,
                        observers=[counter] if counter else []).run()
    finally:
        if python_loop:
            if saved is None:
                del os.environ["WMR_FMU_STEP_LOOP"]
            else:
                os.environ["WMR_FMU_STEP_LOOP"] = saved
    if "step_loop" in result.meta:  # (a tree from before the step loop in C: always Python)
        assert result.meta["step_loop"] == ("python" if python_loop or not lean or counter
                                            else "c")
    with open(result.csv_path, encoding="utf-8") as f:
        header = [x.strip('"') for x in f.readline().strip().split(",")]
        last = ""
        for line in f:
            last = line
    return result.meta["stepping_wall_time_s"], float(last.split(",")[header.index("camera.u")])


class CallCounter(Observer):
    """Counts the foreign calls into the FMUs of a run (no timing): each fmi2 function, and
    each ``wmrFmi2Batch`` (several of them in one call) as one."""

    wraps_batches = True

    def __init__(self) -> None:
        self.calls = 0

    def wrap_call(self, instance: str, function: str, fn: Any) -> Any:
        def counted(*args: Any) -> int:
            self.calls += 1
            return fn(*args)

        return counted


def empty_call_us(number: int = 20000, repeat: int = 7, fmu_path: Path | None = None) -> float:
    """µs of the cheapest FMI call on one of our FMUs (``fmu_path``, default the current
    ImageTrajectory build): ``fmi2GetReal`` of no variable, through ctypes (FMPy), the FMU's
    binary and our ``get_real`` (min of ``repeat``). The floor of every FMI call, whatever the FMU
    computes."""
    import ctypes
    import timeit

    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    path = str(fmu_path or fmubuild.ensure_built("ImageTrajectory"))
    md = read_model_description(path)
    directory = extract(path)
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=directory,
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="floor")
    fmu.instantiate()
    try:
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        vr, value = (ctypes.c_uint * 1)(0), (ctypes.c_double * 1)()
        get, comp = fmu.fmi2GetReal, fmu.component
        best = min(timeit.repeat(lambda: get(comp, vr, 0, value), number=number, repeat=repeat))
        fmu.terminate()
    finally:
        fmu.freeInstance()
        fmu.freeLibrary()
    return best / number * 1e6


def measure_tree(repeat: int, stops: dict[str, str]) -> dict[str, dict[str, float]]:
    """(i) and (ii) of this process's ``wmr_fmu`` (medians), its calls per FMU step and the
    final image point of each (the ``--before`` children print it)."""
    fmubuild.build_all()
    out: dict[str, dict[str, float]] = {}
    for name, stop in stops.items():
        sc = load(name, stop)
        with tempfile.TemporaryDirectory(prefix="wmr_bench_") as tmp:
            through_fmi(load(name, "0.1"), Path(tmp) / "warm")
            walls: dict[str, list[float]] = {"mono": [], "fmi": []}
            finals: dict[str, float] = {}
            for r in range(repeat):
                for kind in (("mono", "fmi") if r % 2 == 0 else ("fmi", "mono")):
                    dest = Path(tmp) / f"{kind}{r}"
                    wall, last = monolithic(sc, dest) if kind == "mono" else through_fmi(sc, dest)
                    walls[kind].append(wall)
                    finals[kind] = last
            counter = CallCounter()
            through_fmi(sc, Path(tmp) / "count", counter=counter)
        out[name] = {"mono": statistics.median(walls["mono"]), "fmi": statistics.median(walls["fmi"]),
                     "calls": counter.calls, "steps": fmu_steps(sc), "final": finals["fmi"]}
    return out


def compare_trees(args: argparse.Namespace) -> None:
    """This tree against ``--before`` in alternating child processes (2 each)."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    runs: dict[str, list[dict[str, dict[str, float]]]] = {"now": [], "before": []}
    for r in range(2):
        for label in (("now", "before") if r % 2 == 0 else ("before", "now")):
            child_env = dict(env)
            if label == "before":
                child_env["PYTHONPATH"] = str(args.before.resolve())
            done = subprocess.run([sys.executable, __file__, "--child", "--repeat", str(args.repeat),
                                   "--upcc-stop", args.upcc_stop, "--tcc-stop", args.tcc_stop],
                                  env=child_env, capture_output=True, text=True, check=False)
            if done.returncode != 0:
                raise SystemExit(f"{label} child failed:\n{done.stderr[-2000:]}")
            runs[label].append(json.loads(done.stdout.strip().splitlines()[-1]))
    print(f"price of FMI, this tree vs --before {args.before}: 2 alternating processes each, "
          f"median of {args.repeat} runs in each")
    for name in ("upcc", "tcc"):
        for label, ms in runs.items():
            mono = statistics.median(m[name]["mono"] for m in ms)
            fmi = statistics.median(m[name]["fmi"] for m in ms)
            m0 = ms[0][name]
            print(f"  {name:4s} {label:6s} (i) {mono:7.3f} s  (ii) {fmi:7.3f} s  (ii)/(i) "
                  f"{fmi / mono:5.2f}x  {m0['calls'] / m0['steps']:.2f} foreign calls per FMU step "
                  f"({int(m0['steps'])} FMU steps)  final camera.u {m0['final']:.12g}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--upcc-stop", default="20")
    ap.add_argument("--tcc-stop", default="2")
    ap.add_argument("--before", type=Path, default=None,
                    help="src folder of another checkout to measure the same way")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(measure_tree(args.repeat, {"upcc": args.upcc_stop, "tcc": args.tcc_stop})))
        return
    if args.before is not None:
        compare_trees(args)
        return
    fmubuild.build_all()
    floor_us = empty_call_us()
    print(f"cheapest FMI call (fmi2GetReal of no variable, ctypes + shim + pythonfmu): "
          f"{floor_us:.2f} µs")
    kinds = ("mono", "fmi", "pyloop", "before")
    for name, stop in (("upcc", args.upcc_stop), ("tcc", args.tcc_stop)):
        sc = load(name, stop)
        with tempfile.TemporaryDirectory(prefix="wmr_bench_") as tmp:
            through_fmi(load(name, "0.1"), Path(tmp) / "warm")
            walls: dict[str, list[float]] = {k: [] for k in kinds}
            finals: dict[str, float] = {}
            for r in range(args.repeat):
                for kind in kinds[r % 4:] + kinds[:r % 4]:  # rotating order
                    out = Path(tmp) / f"{kind}{r}"
                    wall, last = (monolithic(sc, out) if kind == "mono"
                                  else through_fmi(sc, out, lean=kind != "before",
                                                   python_loop=kind == "pyloop"))
                    walls[kind].append(wall)
                    finals[kind] = last
            counts = {}
            for lean in (True, False):
                counter = CallCounter()
                through_fmi(sc, Path(tmp) / f"count{lean}", counter=counter, lean=lean)
                counts[lean] = counter.calls
        m, f, p, b = (statistics.median(walls[k]) for k in kinds)
        steps = fmu_steps(sc)
        rates = ", ".join(f"{n} {float(s.step) * 1e3:g} ms" for n, s in sc.instances.items())
        print(f"\n{name} ({stop} s; {rates}; {steps} FMU steps), median of {args.repeat}")
        print(f"  (i)  monolithic loop over wmr_fmu.model: {m:8.3f} s   final camera.u "
              f"{finals['mono']:.12g}")
        print(f"  (ii) FMUs + our master:                  {f:8.3f} s   final camera.u "
              f"{finals['fmi']:.12g}")
        print(f"       its step loop in Python:            {p:8.3f} s   final camera.u "
              f"{finals['pyloop']:.12g}")
        print(f"       before (Master(lean=False)):        {b:8.3f} s   final camera.u "
              f"{finals['before']:.12g}")
        print(f"  price of FMI (ii)/(i): {f / m:.2f}x (step loop in Python {p / m:.2f}x, before "
              f"{b / m:.2f}x)   target <= 2.0x;  "
              f"FMI adds {(f - m) / steps * 1e6:.1f} µs per FMU step ({f / steps * 1e6:.1f} µs "
              f"through FMI vs {m / steps * 1e6:.1f} µs monolithic)")
        for lean, label in ((True, "now"), (False, "before")):
            calls = counts[lean]
            floor = calls * floor_us * 1e-6
            print(f"  foreign calls into the FMUs ({label}): {calls} ({calls / steps:.2f} per FMU "
                  f"step) x {floor_us:.2f} µs per empty call = {floor:.3f} s; (i + calls)/(i) = "
                  f"{(m + floor) / m:.2f}x")

if __name__ == "__main__":
    main()
