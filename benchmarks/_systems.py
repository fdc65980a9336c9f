"""Systems the benchmarks run: scenario variants and an N-robot scenario generator.

Not a benchmark itself (imported by ``compare_masters.py``, ``fmi_cost.py`` and ``scale.py``).
"""

from __future__ import annotations

import tomllib
from dataclasses import replace
from fractions import Fraction
from pathlib import Path

from wmr_fmu.scenario import Scenario, load_scenario, with_overrides

REPO = Path(__file__).resolve().parents[1]
SCENARIOS = REPO / "scenarios"


def load(name: str, stop_time: str | None = None) -> Scenario:
    """``scenarios/<name>.toml``, optionally with another stop time."""
    scenario = load_scenario(SCENARIOS / f"{name}.toml")
    return with_overrides(scenario, stop_time=stop_time) if stop_time is not None else scenario


def with_coupling(scenario: Scenario, coupling: str) -> Scenario:
    """The same scenario with another coupling (derived order: no explicit ``order``)."""
    return replace(scenario, coupling=coupling, order=None)


def equal_rates(scenario: Scenario, step: str) -> Scenario:
    """Every instance at the communication step ``step``. The plant keeps its RK4 step (its
    ``substeps`` scale with the step); an AVSDC ``frame_period`` follows the camera."""
    h = Fraction(step)
    instances = {}
    for name, spec in scenario.instances.items():
        params = dict(spec.parameters)
        if spec.fmu == "WmrPlant":
            rk4 = spec.step / int(params.get("substeps", 1))
            params["substeps"] = max(1, round(h / rk4))
        if "frame_period" in params:
            params["frame_period"] = float(h)
        instances[name] = replace(spec, step=h, parameters=params)
    changed = replace(scenario, instances=instances, name=f"{scenario.name}-eq")
    return with_overrides(changed)  # rebuilds the time base


def fmu_steps(scenario: Scenario) -> int:
    """Total number of FMU steps of a run of ``scenario`` (every instance, start to stop)."""
    duration = scenario.stop_time - scenario.start_time
    return sum(int(duration / spec.step) for spec in scenario.instances.values())


# ------------------------------------------------------------------------- N robots


def _toml_value(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + " }"
    raise TypeError(f"unsupported TOML value {value!r}")


def n_robot_toml(base: str, n: int, stop_time: float | None = None) -> str:
    """TOML text of a scenario with ``n`` independent copies of ``scenarios/<base>.toml``'s
    groups (plant, camera, controller, trajectory, …) in one system: instance ``plant`` becomes
    ``r1_plant`` … ``rN_plant``, connections stay within a group. Robot k starts 2 cm further
    along x and y than robot k − 1, so the copies do not compute identical numbers."""
    data = tomllib.loads((SCENARIOS / f"{base}.toml").read_text(encoding="utf-8"))
    lines = [
        f'name = "{data.get("name", base)}-x{n}"',
        f'description = "{n} copies of {base} in one co-simulation (benchmarks/_systems.py)"',
        f"start_time = {_toml_value(float(data.get('start_time', 0.0)))}",
        f"stop_time = {_toml_value(float(stop_time if stop_time is not None else data['stop_time']))}",
        f"output_interval = {_toml_value(float(data['output_interval']))}",
        f'coupling = "{data.get("coupling", "gauss-seidel")}"',
        "connections = [",
    ]
    for k in range(1, n + 1):
        for c in data["connections"]:
            src, dst = (part.strip() for part in c.split("->"))
            lines.append(f'  "r{k}_{src} -> r{k}_{dst}",')
    lines.append("]")
    if "record" in data:
        rec = ", ".join(f'"r{k}_{r}"' for k in range(1, n + 1) for r in data["record"])
        lines.append(f"record = [{rec}]")
    for k in range(1, n + 1):
        for name, spec in data["instances"].items():
            inst = f"r{k}_{name}"
            fmu = spec["fmu"]
            if fmu.endswith(".py") or fmu.endswith(".fmu"):
                fmu = str((SCENARIOS / fmu).resolve())
            lines += ["", f"[instances.{inst}]", f"fmu = {_toml_value(fmu)}",
                      f"step = {_toml_value(spec['step'])}"]
            params = dict(spec.get("parameters", {}))
            if fmu == "WmrPlant":
                for key in ("x0", "y0"):
                    params[key] = float(params.get(key, 0.1)) + 0.02 * (k - 1)
            if params:
                lines.append(f"[instances.{inst}.parameters]")
                lines += [f"{key} = {_toml_value(value)}" for key, value in params.items()]
            estimates = dict(spec.get("estimates", {}))
            if isinstance(estimates.get("camera"), str) and estimates["camera"] in data["instances"]:
                estimates["camera"] = f"r{k}_{estimates['camera']}"  # a camera instance of group k
            if estimates:
                lines.append(f"[instances.{inst}.estimates]")
                lines += [f"{key} = {_toml_value(value)}" for key, value in estimates.items()]
    return "\n".join(lines) + "\n"


def n_robot_scenario(base: str, n: int, directory: Path, stop_time: float | None = None) -> Scenario:
    """Write :func:`n_robot_toml` to ``directory`` and load it."""
    path = directory / f"{base}-x{n}.toml"
    path.write_text(n_robot_toml(base, n, stop_time), encoding="utf-8")
    return load_scenario(path)
