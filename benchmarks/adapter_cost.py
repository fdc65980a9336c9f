"""Python-side cost of one FMU step of each of our slaves, for one or more FMU builds.

What an FMI host's calls cost *inside Python* (pythonfmu's C++ layer and ctypes excluded): the
slave class is imported from the FMU's own ``resources/`` (its module and bundled packages have
names unique to the build, so several builds load side by side in one process, as pythonfmu
itself loads them) and driven directly, through the same methods pythonfmu calls — per step, as
the master drives it: feed-through slaves (camera, controllers) ``set_real`` + ``set_boolean``
of their inputs, ``get_real`` + ``get_boolean`` of all outputs, ``do_step``; state-only slaves
(plant, trajectory) ``get_real`` of all outputs, ``set_real`` of their inputs, ``do_step``.
Inputs are representative constant values; parameters those of ``upcc`` / ``tlc``.

Printed: µs per step, min and median over ``--repeat`` blocks of ``--steps`` steps (each block
on a fresh instance, from initialisation), builds interleaved block by block; the ratio of each
build to the first. The min is the figure to compare on a loaded machine (a block that was
preempted only gets slower).

Run: ``.venv/bin/python benchmarks/adapter_cost.py --fmus /tmp/old=before [--repeat 9]``
(the first column is always the current build in ``fmus/build``; see ``fmu_step_cost.py`` for
how to build the FMUs of another commit).
"""

from __future__ import annotations

import argparse
import importlib
import statistics
import sys
import tempfile
import time
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from _systems import load

from wmr_fmu import fmubuild

#: Representative inputs (the image point ~30 px from the desired one, robot near the start).
INPUTS: dict[str, float | bool] = {
    "u": 284.7, "v": 298.2, "visible": True, "u_d": 310.0, "v_d": 350.0, "u_d_dot": 10.0,
    "v_d_dot": 0.0, "u_d_ddot": 0.0, "v_d_ddot": -10.0, "theta": 0.1, "x_b": 0.1, "y_b": 0.1,
    "v_measured": 0.2, "omega_measured": 0.1, "x_p": 0.4, "y_p": 0.1, "v_cmd": 0.1,
    "omega_cmd": 0.1, "force_cmd": 0.5, "torque_cmd": 0.05,
}
CASES = (("upcc", "plant"), ("upcc", "camera"), ("upcc", "trajectory"), ("upcc", "controller"),
         ("tlc", "plant"), ("tlc", "controller"))


def load_slave_class(fmu: Path, where: Path) -> type:
    """The slave class of ``fmu``, imported from its extracted resources."""
    target = where / fmu.stem
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(target)
    resources = target / "resources"
    module_name = (resources / "slavemodule.txt").read_text().strip()
    sys.path.insert(0, str(resources))
    try:
        module = importlib.import_module(module_name)
    finally:
        sys.path.remove(str(resources))
    return getattr(module, fmu.stem)


def make_step(cls: type, parameters: dict[str, Any], h: float) -> Callable[[], None]:
    """An initialised slave and a function doing one host step on it."""
    slave = cls(instance_name="bench", resources="", logger=None, visible=False)
    by_vr = slave._ports_by_vr
    setters = {"Real": slave.set_real, "Integer": slave.set_integer,
               "Boolean": slave.set_boolean, "String": slave.set_string}
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    for kind, ports in by_vr.items():
        for vr, port in ports.items():
            if port.causality == "parameter" and port.name in parameters:
                setters[kind]([vr], [parameters[port.name]])
    in_r = [vr for vr, p in by_vr["Real"].items() if p.causality == "input"]
    in_b = [vr for vr, p in by_vr["Boolean"].items() if p.causality == "input"]
    out_r = [vr for vr, p in by_vr["Real"].items() if p.causality == "output"]
    out_b = [vr for vr, p in by_vr["Boolean"].items() if p.causality == "output"]
    val_r = [float(INPUTS.get(by_vr["Real"][vr].name, 0.0)) for vr in in_r]
    val_b = [bool(INPUTS.get(by_vr["Boolean"][vr].name, True)) for vr in in_b]
    setters["Real"](in_r, val_r)
    if in_b:
        setters["Boolean"](in_b, val_b)
    slave.exit_initialization_mode()
    if _failed(slave):
        raise RuntimeError(f"{cls.__name__}: initialisation failed")
    set_real, set_boolean = slave.set_real, slave.set_boolean
    get_real, get_boolean, do_step = slave.get_real, slave.get_boolean, slave.do_step
    clock = [0.0]
    if slave.direct_feedthrough:
        def step() -> None:
            set_real(in_r, val_r)
            if in_b:
                set_boolean(in_b, val_b)
            get_real(out_r)
            if out_b:
                get_boolean(out_b)
            do_step(clock[0], h)
            clock[0] += h
    else:
        def step() -> None:
            get_real(out_r)
            if in_r:
                set_real(in_r, val_r)
            do_step(clock[0], h)
            clock[0] += h
    step()
    if _failed(slave):
        raise RuntimeError(f"{cls.__name__}: step failed")
    return step


def _failed(slave: Any) -> bool:
    """The slave is in error: its FMI state (this build), or the ``failed`` flag of builds from
    before the adapter's state machine."""
    state = getattr(slave, "state", None)
    if state is None:
        return bool(slave.failed)
    return state.value in ("error", "fatal")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fmus", action="append", default=[],
                    help="DIR=LABEL: another directory of built FMUs to compare (repeatable)")
    ap.add_argument("--repeat", type=int, default=9)
    ap.add_argument("--steps", type=int, default=500)
    args = ap.parse_args()
    fmubuild.build_all()
    builds = [("current", fmubuild.DEFAULT_BUILD_DIR)]
    for item in args.fmus:
        d, _, label = item.partition("=")
        builds.append((label or d, Path(d)))
    scenarios = {name: load(name) for name in {c[0] for c in CASES}}
    labels = [label for label, _ in builds]
    print(f"µs per host step inside Python (min | median of {args.repeat} blocks of "
          f"{args.steps} steps)")
    head = "".join(f"{label:>18s}" for label in labels)
    ratios = "".join(f"{label + '/' + labels[0]:>24s}" for label in labels[1:])
    print(f"  {'case':36s}{head}{ratios}   (ratios of the mins)")
    with tempfile.TemporaryDirectory(prefix="wmr_bench_adapter_") as tmp:
        for scenario_name, instance in CASES:
            spec = scenarios[scenario_name].instances[instance]
            classes = [load_slave_class(directory / f"{spec.fmu}.fmu", Path(tmp) / str(k))
                       for k, (_, directory) in enumerate(builds)]
            times: list[list[float]] = [[] for _ in builds]
            for _ in range(args.repeat):
                for k, cls in enumerate(classes):
                    # a fresh instance per block: every block is the first steps after
                    # initialisation (constant inputs would drive the estimates far away)
                    step = make_step(cls, dict(spec.parameters), float(spec.step))
                    t0 = time.perf_counter()
                    for _ in range(args.steps):
                        step()
                    times[k].append((time.perf_counter() - t0) / args.steps * 1e6)
            mins = [min(t) for t in times]
            cells = "".join(f"{min(t):8.2f} | {statistics.median(t):6.2f} " for t in times)
            rcells = "".join(f"{m / mins[0]:24.2f}" for m in mins[1:])
            print(f"  {scenario_name + ' ' + instance + ' (' + spec.fmu + ')':36s}{cells}{rcells}")


if __name__ == "__main__":
    main()
