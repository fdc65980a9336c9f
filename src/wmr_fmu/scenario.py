"""Scenario files: which FMUs, their parameters and steps, how they are connected, what to record.

A scenario is a TOML file read with :mod:`tomllib` (no code execution). Layout::

    name = "upcc"                      # optional, defaults to the file stem
    description = "..."                # optional
    reference = "upcc"                 # optional: the `wmr-fmu reference` case it matches
    start_time = 0.0                   # s
    stop_time = 20.0                   # s
    output_interval = 0.01             # s, recording interval
    coupling = "gauss-seidel"          # or "jacobi"
    order = ["plant", "camera"]        # optional: classic Gauss–Seidel in this order (default:
                                       # derived from the graph, see docs/master.md)
    connections = ["plant.x_p -> camera.x_p", ...]
    record = ["camera.u", ...]         # optional, default: every output of every instance

    [instances.plant]
    fmu = "WmrPlant"                   # one of ours (built on demand), a path to a .fmu, or
                                       # a pythonfmu slave script (.py, built on demand)
    step = 0.001                       # communication step, s (number or "1/300")
    [instances.plant.parameters]
    mode = "kinematic"

    [instances.controller.estimates]   # optional: initial estimates and boxes as a rule
    camera = "upcc"                    # nominal camera: preset, instance name or a table
    feature_offset = 0.3               # nominal d, m
    factor = 0.8                       # φ̂(0) = factor·φ (or factors_a/_b/_d, per element)
    low_factor = 0.6                   # boxes [low·φ, high·φ] (± margin)
    high_factor = 1.3

The full reference of the file (the estimate rule, ``rotation``/``position`` arrays of a camera,
overrides) is ``docs/scenarios.md``. A parsed instance keeps the parameters as written
(:attr:`InstanceSpec.given`) and its rule (:class:`EstimateSpec`); :attr:`InstanceSpec.parameters`
is what the FMU gets: the rule's values, with every explicit literal winning over the rule for
its element. Overrides (``--set``, sweeps) are typed :class:`Override` values applied by
:func:`apply_overrides`, which re-derives the rule's values afterwards.

Parsing is strict: an unknown key, a value of the wrong type, a step ≤ 0 or stop ≤ start, a
malformed or duplicate connection is a :class:`~wmr_fmu.errors.WmrFmuError` whose one-line
message names the file, the item and what is wrong. Checks that need the FMUs (variables exist,
causality, types, units; parameters one of our FMUs would ignore, :mod:`wmr_fmu.parameter_use`) are
done by :mod:`wmr_fmu.master` before any FMU runs.
"""

from __future__ import annotations

import math
import re
import sys
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from fractions import Fraction
from pathlib import Path
from typing import Any, Literal

from .errors import WmrFmuError, one_line
from .master.timebase import TimeBase, TimeBaseError, build_time_base, exact_seconds
from .model.camera import (
    CAMERA_PARAMETERS,
    CAMERA_PRESETS,
    angles_from_rotation,
    camera_from_parameters,
    camera_parameters_ignored,
)
from .model.choices import enumeration_codes
from .model.robot import RobotParameters
from .model.settings import EstimateRule

ParameterValue = bool | int | float | str
#: The shipped scenarios (``wmr-fmu run upcc`` and ``wmr-fmu reference upcc`` read
#: ``scenarios/upcc.toml``).
SCENARIO_DIR = Path(__file__).resolve().parents[2] / "scenarios"
Coupling = Literal["gauss-seidel", "jacobi"]
COUPLINGS: tuple[str, ...] = ("gauss-seidel", "jacobi")

_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_PORT = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*)\.([A-Za-z_][A-Za-z0-9_.\[\]]*)\s*$")
_TOP_KEYS = frozenset(
    {
        "name",
        "description",
        "reference",
        "start_time",
        "stop_time",
        "output_interval",
        "coupling",
        "order",
        "connections",
        "record",
        "instances",
        "fmi",
    }
)
_INSTANCE_KEYS = frozenset({"fmu", "step", "parameters", "description", "estimates", "fmi",
                            "solver_steps"})
#: FMI versions an instance may use (``fmi`` key; ``wmr-fmu run --fmi``)
FMI_VERSIONS = (2, 3)
_ESTIMATE_KEYS = frozenset({"camera", "feature_offset", "factor", "factors_a", "factors_b",
                            "factors_d", "low_factor", "high_factor", "margin", "robot"})
#: Elements of φ_a, φ_b, φ_d (the sizes of ``factors_a``/``_b``/``_d``).
_FACTOR_SIZES = {"factors_a": 8, "factors_b": 5, "factors_d": 5}
#: Nominal robot parameters of a rule's ``robot`` table (φ_d of the dynamic controller).
_ROBOT_KEYS = ("mass", "inertia", "com_offset", "friction_linear", "friction_angular")
#: Our controllers that have φ̂_d (the dynamic one): the rule sets ``phi_d_initial_*`` for them.
DYNAMIC_CONTROLLERS = frozenset({"AvsdcController"})
#: Array-valued camera parameters, given to the FMU as scalars: ``rotation`` (3 x 3, R =
#: Rz(yaw) Ry(pitch) Rx(roll)) → roll, pitch, yaw; ``position`` (3) → position_x/_y/_z.
_POSE_ARRAYS = {"rotation": ("roll", "pitch", "yaw"),
                "position": ("position_x", "position_y", "position_z")}
#: Keys of a rule's ``camera`` table: the CameraSensor's camera parameters.
_CAMERA_TABLE_KEYS = frozenset({"preset", *CAMERA_PARAMETERS, *_POSE_ARRAYS})


@dataclass(frozen=True)
class PortRef:
    """``instance.variable``."""

    instance: str
    variable: str

    def __str__(self) -> str:
        return f"{self.instance}.{self.variable}"


@dataclass(frozen=True)
class Connection:
    """An output → input connection, with where it was written (for messages)."""

    source: PortRef
    target: PortRef
    item: str

    def __str__(self) -> str:
        return f"{self.source} -> {self.target}"


@dataclass(frozen=True)
class EstimateSpec:
    """An instance's ``estimates`` table, checked but not yet resolved against the scenario (the
    nominal camera may be another instance, d the plant's): see :func:`resolve_estimates`."""

    table: dict[str, Any]  # as written (kept for overrides of single keys)
    camera: str | dict[str, ParameterValue] | None  # preset or instance name, table, None = find
    feature_offset: float | None  # None: the instance with a feature_offset parameter, else 0.3
    factors_a: float | tuple[float, ...]
    factors_b: float | tuple[float, ...]
    factors_d: float | tuple[float, ...]
    low_factor: float
    high_factor: float
    margin: float
    robot: RobotParameters | None  # nominal robot for φ̂_d(0), when given


@dataclass(frozen=True)
class InstanceSpec:
    """One FMU instance of a scenario.

    ``parameters`` is what the FMU gets; ``given`` the parameters as written (and overridden),
    which differ only when ``estimates`` is a rule (its values fill the estimate parameters that
    ``given`` leaves out).
    """

    name: str
    fmu: str
    step: Fraction
    parameters: dict[str, ParameterValue] = field(default_factory=dict)
    description: str = ""
    estimates: EstimateSpec | None = None
    given: dict[str, ParameterValue] | None = None
    #: the instance's own ``fmi`` key (2 or 3; ``None``: the scenario's, see :meth:`Scenario.fmi_of`)
    fmi: int | None = None
    #: model exchange FMUs only: RK4 steps per communication step (docs/master.md; ``None``: 1)
    solver_steps: int | None = None

    @property
    def fmu_is_path(self) -> bool:
        return is_fmu_path(self.fmu)

    @property
    def written(self) -> dict[str, ParameterValue]:
        """The explicit parameters (``given``, or ``parameters`` when there is no rule)."""
        return self.given if self.given is not None else self.parameters


@dataclass(frozen=True)
class Scenario:
    """A parsed, structurally valid scenario file."""

    path: Path
    name: str
    description: str
    reference: str | None
    start_time: Fraction
    stop_time: Fraction
    output_interval: Fraction
    coupling: Coupling
    order: tuple[str, ...] | None
    instances: dict[str, InstanceSpec]
    connections: tuple[Connection, ...]
    record: tuple[PortRef, ...] | None
    time_base: TimeBase
    #: the scenario's ``fmi`` key (or ``wmr-fmu run --fmi``): the FMI version of its instances
    #: that name one of our FMUs and have no ``fmi`` of their own (``None``: 2)
    fmi: int | None = None

    def fmi_of(self, instance: str) -> int:
        """The FMI version (2 or 3) instance ``instance`` asks for: its own ``fmi``, else the
        scenario's, else 2. (An FMU given as a file is what the file is; see
        :func:`wmr_fmu.master.checks.resolve_fmus`.)"""
        spec = self.instances[instance]
        return spec.fmi or self.fmi or 2

    def where(self, item: str) -> str:
        """``file: item`` prefix for messages (one line, see :func:`one_line`)."""
        return one_line(f"{self.path}: {item}")

    def resolve_fmu_path(self, spec: InstanceSpec) -> Path:
        """Absolute path of an instance's FMU given as a path (relative to the scenario file)."""
        p = Path(spec.fmu).expanduser()
        return p if p.is_absolute() else (self.path.parent / p).resolve()


def is_fmu_path(text: str) -> bool:
    """Whether an instance's ``fmu`` value is a file path rather than the name of one of ours."""
    return text.endswith((".fmu", ".py")) or "/" in text or "\\" in text


def _fail(path: Path, item: str, what: str) -> WmrFmuError:
    return WmrFmuError(one_line(f"{path}: {item}: {what}"))


def _type_name(value: object) -> str:
    return {
        bool: "boolean",
        int: "integer",
        float: "float",
        str: "string",
        list: "array",
        dict: "table",
    }.get(type(value), type(value).__name__)


def _check_keys(path: Path, item: str, table: dict[str, Any], allowed: frozenset[str]) -> None:
    unknown = sorted(set(table) - allowed)
    if unknown:
        where = f"{item}." if item else ""
        raise _fail(
            path,
            f"{where}{unknown[0]}",
            f"unknown key (allowed: {', '.join(sorted(allowed))})",
        )


def _get(
    path: Path, table: dict[str, Any], key: str, kinds: tuple[type, ...], item: str,
    default: Any = ...,
) -> Any:
    if key not in table:
        if default is ...:
            raise _fail(path, item, "missing")
        return default
    value = table[key]
    ok = isinstance(value, kinds) and not (isinstance(value, bool) and bool not in kinds)
    if not ok:
        expected = " or ".join(_type_name(k()) if k is not Fraction else "fraction" for k in kinds)
        raise _fail(path, item, f"expected {expected}, got {_type_name(value)} {value!r}")
    return value


def _seconds(path: Path, table: dict[str, Any], key: str, item: str, default: Any = ...) -> Any:
    value = _get(path, table, key, (int, float, str), item, default)
    if value is default and default is not ...:
        return default
    try:
        return exact_seconds(value)
    except (TypeError, ValueError) as exc:
        raise _fail(path, item, str(exc)) from None


def parse_port(text: str) -> PortRef | None:
    """``"inst.var"`` → :class:`PortRef` (``None`` if malformed)."""
    m = _PORT.match(text)
    return PortRef(m.group(1), m.group(2)) if m else None


def parse_connection(path: Path, item: str, text: object) -> Connection:
    if not isinstance(text, str):
        raise _fail(
            path, item, f"expected a string 'a.out -> b.in', got {_type_name(text)} {text!r}"
        )
    parts = text.split("->")
    if len(parts) != 2:
        raise _fail(path, item, f"expected 'instance.output -> instance.input', got {text!r}")
    source, target = parse_port(parts[0]), parse_port(parts[1])
    if source is None or target is None:
        raise _fail(path, item, f"expected 'instance.output -> instance.input', got {text!r}")
    return Connection(source, target, item)


def _number(path: Path, item: str, value: object, *, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise _fail(path, item, f"expected a number, got {_type_name(value)} {value!r}")
    try:
        number = float(value)
    except OverflowError:
        raise _fail(path, item, f"out of range for a double: {value!r}") from None
    if not math.isfinite(number):
        raise _fail(path, item, f"must be finite, got {value!r}")
    if positive and not number > 0.0:
        raise _fail(path, item, f"must be > 0, got {value!r}")
    return number


def _pose_array(path: Path, item: str, key: str, value: object) -> dict[str, float]:
    """``rotation`` (3 x 3) or ``position`` (3) → the camera's scalar pose parameters."""
    names = _POSE_ARRAYS[key]
    if key == "position":
        if not isinstance(value, list) or len(value) != 3:
            raise _fail(path, item, f"expected an array of 3 numbers [x, y, z], got {value!r}")
        return {n: _number(path, f"{item}[{i}]", x) for i, (n, x) in enumerate(
            zip(names, value, strict=True))}
    if not (isinstance(value, list) and len(value) == 3
            and all(isinstance(row, list) and len(row) == 3 for row in value)):
        raise _fail(path, item, "expected a 3 x 3 array [[r11, r12, r13], [r21, r22, r23], "
                    f"[r31, r32, r33]], got {value!r}")
    rows = [[_number(path, f"{item}[{i}][{j}]", x) for j, x in enumerate(row)]
            for i, row in enumerate(value)]
    try:
        angles = angles_from_rotation(rows)
    except ValueError as exc:
        raise _fail(path, item, str(exc)) from None
    return dict(zip(names, angles, strict=True))


def _parse_parameters(path: Path, item: str, table: object) -> dict[str, ParameterValue]:
    if not isinstance(table, dict):
        raise _fail(path, item, f"expected a table, got {_type_name(table)}")
    params: dict[str, ParameterValue] = {}
    for key, value in table.items():
        if key in _POSE_ARRAYS and isinstance(value, list):
            expanded = _pose_array(path, f"{item}.{key}", key, value)
            clash = [n for n in expanded if n in table]
            if clash:
                raise _fail(path, f"{item}.{key}", f"give {key} or {', '.join(expanded)}, not "
                            f"both ({clash[0]} is given too)")
            params.update(expanded)
            continue
        if not isinstance(value, bool | int | float | str):
            raise _fail(
                path, f"{item}.{key}",
                f"expected a number, boolean or string, got {_type_name(value)} {value!r}",
            )
        params[key] = value
    return params


def _factors(path: Path, item: str, value: object, size: int) -> float | tuple[float, ...]:
    if isinstance(value, list):
        if len(value) != size:
            raise _fail(path, item, f"expected one factor or an array of {size}, got "
                        f"{len(value)} elements")
        return tuple(_number(path, f"{item}[{i}]", x, positive=True) for i, x in enumerate(value))
    return _number(path, item, value, positive=True)


def parse_estimates(path: Path, item: str, table: object) -> EstimateSpec:
    """Check an ``estimates`` table (keys, types, sizes; see ``docs/scenarios.md``)."""
    if not isinstance(table, dict):
        raise _fail(path, item, f"expected a table, got {_type_name(table)}")
    _check_keys(path, item, table, _ESTIMATE_KEYS)
    camera = table.get("camera")
    if camera is not None and not isinstance(camera, str | dict):
        raise _fail(path, f"{item}.camera", "expected a preset or instance name, or a table of "
                    f"camera parameters, got {_type_name(camera)} {camera!r}")
    if isinstance(camera, dict):
        _check_keys(path, f"{item}.camera", camera, _CAMERA_TABLE_KEYS)
        camera = _parse_parameters(path, f"{item}.camera", camera)
        preset = str(camera.get("preset", "custom")).lower()
        ignored = camera_parameters_ignored(preset, camera)
        if ignored:
            raise _fail(path, f"{item}.camera.{ignored[0]}", f"ignored with preset = {preset!r}: "
                        "a preset fixes the pose and intrinsics (leave preset out for a custom "
                        "camera)")
    feature_offset = table.get("feature_offset")
    if feature_offset is not None:
        feature_offset = _number(path, f"{item}.feature_offset", feature_offset, positive=True)
    factor = table.get("factor", 0.8)
    factor = _number(path, f"{item}.factor", factor, positive=True)
    factors = {k: _factors(path, f"{item}.{k}", table[k], n) if k in table else factor
               for k, n in _FACTOR_SIZES.items()}
    low = _number(path, f"{item}.low_factor", table.get("low_factor", 0.6), positive=True)
    high = _number(path, f"{item}.high_factor", table.get("high_factor", 1.3), positive=True)
    if not high >= low:
        raise _fail(path, f"{item}.high_factor", f"must be >= low_factor ({low!r}), got {high!r}")
    margin = _number(path, f"{item}.margin", table.get("margin", 0.0))
    if margin < 0.0:
        raise _fail(path, f"{item}.margin", f"must be >= 0, got {margin!r}")
    robot = None
    if "robot" in table:
        raw = table["robot"]
        if not isinstance(raw, dict):
            raise _fail(path, f"{item}.robot", f"expected a table, got {_type_name(raw)}")
        _check_keys(path, f"{item}.robot", raw, frozenset(_ROBOT_KEYS))
        values = {k: _number(path, f"{item}.robot.{k}", v) for k, v in raw.items()}
        try:
            robot = RobotParameters(**values)
        except ValueError as exc:
            raise _fail(path, f"{item}.robot", str(exc)) from None
    return EstimateSpec(dict(table), camera, feature_offset, factors["factors_a"],
                        factors["factors_b"], factors["factors_d"], low, high, margin, robot)


def _fmu_model(fmu: str) -> str:
    """The model name an ``fmu`` value suggests (its stem for a path)."""
    return Path(fmu).stem if is_fmu_path(fmu) else fmu


def resolve_estimates(
    path: Path, name: str, spec: EstimateSpec, fmu: str, instances: dict[str, InstanceSpec],
) -> EstimateRule:
    """The :class:`~wmr_fmu.model.settings.EstimateRule` of instance ``name``'s table.

    The nominal camera: ``camera`` a preset name (``pcc``, ``upcc``), the name of a camera
    instance (its parameters as the FMU takes them: nominal = true), a table of camera
    parameters (``preset``, the intrinsics, the pose, ``rotation``/``position``), or, when
    omitted, the scenario's one ``CameraSensor`` instance (its ``preset_code`` also by FMI 3.0
    item name, ``"upcc"``: the version is known only at run time, whose check refuses a name for
    an FMI 2.0 Integer). d: ``feature_offset``, else the
    ``feature_offset`` parameter of the instance that has one, else 0.3 m.
    """
    item = f"instances.{name}.estimates"
    cam = spec.camera
    try:
        if cam is None:
            cams = [n for n, s in instances.items() if _fmu_model(s.fmu) == "CameraSensor"]
            if len(cams) != 1:
                raise _fail(path, f"{item}.camera", "missing: name the nominal camera (a preset "
                            f"such as \"upcc\", a camera instance or a table); the scenario has "
                            f"{len(cams)} CameraSensor instances to take it from")
            camera = camera_from_parameters(enumeration_codes(instances[cams[0]].written))
        elif isinstance(cam, dict):
            camera = camera_from_parameters({"preset": "custom", **cam})
        elif cam in instances:
            if cam.lower() in CAMERA_PRESETS:
                raise _fail(path, f"{item}.camera", f"'{cam}' is both a preset and an instance; "
                            "rename the instance")
            camera = camera_from_parameters(enumeration_codes(instances[cam].written))
        elif cam.lower() in CAMERA_PRESETS:
            camera = camera_from_parameters({"preset": cam})
        else:
            raise _fail(path, f"{item}.camera", f"'{cam}' is neither a camera preset "
                        f"({', '.join(CAMERA_PRESETS)}) nor an instance of the scenario")
    except ValueError as exc:
        raise _fail(path, f"{item}.camera", str(exc)) from None
    d = spec.feature_offset
    if d is None:
        owner = next((s for s in instances.values() if "feature_offset" in s.written), None)
        value = owner.written["feature_offset"] if owner is not None else None
        d = float(value) if isinstance(value, int | float) and not isinstance(value, bool) \
            else RobotParameters().feature_offset
    robot = spec.robot
    if robot is None and _fmu_model(fmu) in DYNAMIC_CONTROLLERS:
        robot = RobotParameters()
    return EstimateRule(camera, d, spec.factors_a, spec.factors_b, spec.factors_d,
                        spec.low_factor, spec.high_factor, spec.margin, robot)


def expand_estimates(path: Path, instances: dict[str, InstanceSpec]) -> dict[str, InstanceSpec]:
    """Every instance's ``parameters``: its rule's values (if it has a rule) under its explicit
    parameters; an explicit literal must still lie inside its (possibly derived) box."""
    out = dict(instances)
    for name, spec in instances.items():
        if spec.estimates is None:
            continue
        rule = resolve_estimates(path, name, spec.estimates, spec.fmu, instances)
        item = f"instances.{name}.estimates"
        try:
            derived = rule.parameters()
        except ValueError as exc:
            raise _fail(path, item, str(exc)) from None
        given = spec.written
        params = dict(given)
        for key, value in derived.items():
            params.setdefault(key, value)
        _check_boxes(path, name, params, {k for k in derived if k in given})
        out[name] = replace(spec, parameters=params, given=dict(given))
    return out


def _check_boxes(path: Path, name: str, params: dict[str, ParameterValue], explicit: set[str]
                 ) -> None:
    """lower ≤ initial ≤ upper for every element whose values an explicit literal changed."""
    for vector, size in (("phi_a", 8), ("phi_b", 5)):
        for i in range(1, size + 1):
            keys = [f"{vector}_{kind}_{i}" for kind in ("initial", "lower", "upper")]
            if not explicit.intersection(keys):
                continue
            x, lo, hi = (params[k] for k in keys)
            if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in (x, lo, hi)):
                continue  # a wrong type is the master's check (it names the FMU's type)
            if not lo <= x <= hi:  # type: ignore[operator]
                which = next(k for k in keys if k in explicit)
                raise _fail(path, f"instances.{name}.parameters.{which}",
                            f"{keys[0]} = {x!r} is outside its box [{lo!r}, {hi!r}] "
                            f"({keys[1]}, {keys[2]}; explicit values override the estimates rule "
                            "element by element)")


def _parse_instance(path: Path, name: str, table: object) -> InstanceSpec:
    item = f"instances.{name}"
    if not _NAME.match(name):
        raise _fail(path, item, "instance names must be identifiers (letters, digits, _)")
    if not isinstance(table, dict):
        raise _fail(path, item, f"expected a table, got {_type_name(table)}")
    _check_keys(path, item, table, _INSTANCE_KEYS)
    fmu = _get(path, table, "fmu", (str,), f"{item}.fmu")
    if not fmu.strip():
        raise _fail(path, f"{item}.fmu", "empty")
    step = _seconds(path, table, "step", f"{item}.step")
    if step <= 0:
        raise _fail(path, f"{item}.step", f"must be > 0, got {table['step']!r}")
    params = _parse_parameters(path, f"{item}.parameters", table.get("parameters", {}))
    desc = _get(path, table, "description", (str,), f"{item}.description", "")
    estimates = None
    if "estimates" in table:
        estimates = parse_estimates(path, f"{item}.estimates", table["estimates"])
    fmi = _fmi_version(path, table, f"{item}.fmi")
    solver_steps = _get(path, table, "solver_steps", (int,), f"{item}.solver_steps", None)
    if solver_steps is not None and solver_steps < 1:
        raise _fail(path, f"{item}.solver_steps", f"must be >= 1, got {solver_steps!r}")
    return InstanceSpec(name=name, fmu=fmu, step=step, parameters=params, description=desc,
                        estimates=estimates, given=params if estimates is not None else None,
                        fmi=fmi, solver_steps=solver_steps)


def _fmi_version(path: Path, table: dict[str, Any], item: str) -> int | None:
    """An ``fmi`` key: 2, 3 or absent (``None``)."""
    fmi = _get(path, table, "fmi", (int,), item, None)
    if fmi is not None and fmi not in FMI_VERSIONS:
        raise _fail(path, item, f"must be 2 or 3 (the FMI version), got {fmi!r}")
    return fmi


def parse_scenario(data: dict[str, Any], path: Path) -> Scenario:
    """Validate a decoded TOML document (see the module docstring for the layout)."""
    _check_keys(path, "", data, _TOP_KEYS)
    name = _get(path, data, "name", (str,), "name", path.stem)
    description = _get(path, data, "description", (str,), "description", "")
    reference = _get(path, data, "reference", (str,), "reference", None)
    start = _seconds(path, data, "start_time", "start_time", Fraction(0))
    stop = _seconds(path, data, "stop_time", "stop_time")
    if stop <= start:
        raise _fail(path, "stop_time", f"must be greater than start_time ({float(start):g} s), "
                    f"got {float(stop):g} s")
    output = _seconds(path, data, "output_interval", "output_interval")
    if output <= 0:
        raise _fail(path, "output_interval", f"must be > 0, got {data['output_interval']!r}")
    coupling = _get(path, data, "coupling", (str,), "coupling", "gauss-seidel")
    if coupling not in COUPLINGS:
        raise _fail(path, "coupling", f"must be one of {', '.join(COUPLINGS)}, got {coupling!r}")

    raw_instances = _get(path, data, "instances", (dict,), "instances")
    if not raw_instances:
        raise _fail(path, "instances", "no instances")
    instances = expand_estimates(
        path, {n: _parse_instance(path, n, t) for n, t in raw_instances.items()})

    raw_order = _get(path, data, "order", (list,), "order", None)
    order: tuple[str, ...] | None = None
    if raw_order is not None:
        for i, n in enumerate(raw_order):
            if not isinstance(n, str):
                raise _fail(path, f"order[{i}]", f"expected a string, got {_type_name(n)}")
            if n not in instances:
                raise _fail(path, f"order[{i}]", f"unknown instance '{n}'")
        if sorted(raw_order) != sorted(instances):
            missing = sorted(set(instances) - set(raw_order))
            what = f"missing {', '.join(missing)}" if missing else "an instance is listed twice"
            raise _fail(path, "order", f"must list every instance exactly once ({what})")
        if coupling != "gauss-seidel":
            raise _fail(path, "order", "only meaningful with coupling = \"gauss-seidel\"")
        order = tuple(raw_order)

    raw_conns = _get(path, data, "connections", (list,), "connections", [])
    connections: list[Connection] = []
    seen_targets: dict[PortRef, str] = {}
    for i, text in enumerate(raw_conns):
        conn = parse_connection(path, f"connections[{i}]", text)
        for end, ref in (("source", conn.source), ("target", conn.target)):
            if ref.instance not in instances:
                raise _fail(path, conn.item, f"{end} '{ref}': unknown instance '{ref.instance}'")
        if conn.target in seen_targets:
            raise _fail(
                path, conn.item,
                f"input '{conn.target}' is already connected by {seen_targets[conn.target]}",
            )
        seen_targets[conn.target] = conn.item
        connections.append(conn)

    raw_record = _get(path, data, "record", (list,), "record", None)
    record: tuple[PortRef, ...] | None = None
    if raw_record is not None:
        refs = []
        for i, text in enumerate(raw_record):
            ref = parse_port(text) if isinstance(text, str) else None
            if ref is None:
                raise _fail(path, f"record[{i}]", f"expected 'instance.variable', got {text!r}")
            if ref.instance not in instances:
                raise _fail(path, f"record[{i}]", f"unknown instance '{ref.instance}'")
            refs.append(ref)
        record = tuple(dict.fromkeys(refs))

    try:
        time_base = build_time_base(
            start, stop, {n: s.step for n, s in instances.items()}, output
        )
    except TimeBaseError as exc:
        raise _fail(path, "steps", str(exc)) from None

    return Scenario(
        path=path,
        name=name,
        description=description,
        reference=reference,
        start_time=start,
        stop_time=stop,
        output_interval=output,
        coupling=coupling,
        order=order,
        instances=instances,
        connections=tuple(connections),
        record=record,
        time_base=time_base,
        fmi=_fmi_version(path, data, "fmi"),
    )


def read_toml(path: str | Path, what: str = "scenario") -> dict[str, Any]:
    """Read a TOML file (``what`` names it in messages); errors are one-line WmrFmuError."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except FileNotFoundError:
        raise WmrFmuError(f"{p}: {what} file not found") from None
    except OSError as exc:
        raise WmrFmuError(f"{p}: cannot read {what} file ({exc.strerror})") from None
    try:
        return tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise WmrFmuError(f"{p}: not UTF-8 text") from None
    except tomllib.TOMLDecodeError as exc:
        raise WmrFmuError(f"{p}: invalid TOML: {exc}") from None
    except RecursionError:  # tomllib parses nested arrays and inline tables recursively
        raise WmrFmuError(f"{p}: invalid TOML: {_TOO_DEEP}") from None
    except ValueError as exc:  # an integer beyond Python's limit for reading digits
        what = (f"an integer of more than {sys.get_int_max_str_digits()} digits"
                if "integer string conversion" in str(exc) else str(exc))
        raise WmrFmuError(one_line(f"{p}: invalid TOML: {what}")) from None


#: Why a document that makes :mod:`tomllib` recurse too deeply is refused.
_TOO_DEEP = ("arrays or inline tables nested too deeply (more than a few hundred levels; "
             "Python's recursion limit)")


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file; errors are one-line :class:`WmrFmuError`."""
    return parse_scenario(read_toml(path, "scenario"), Path(path))


def parse_override_value(text: str, where: str = "--set") -> Any:
    """A ``--set`` value: a TOML value (``3``, ``1e8``, ``true``, ``"x"``, ``[0.9, 1.1]``,
    ``{ preset = "upcc" }``) or, when it is not TOML, the text as a bare string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except (tomllib.TOMLDecodeError, ValueError):
        return text
    except RecursionError:
        raise WmrFmuError(f"{where}: value: {_TOO_DEEP}") from None


#: What an :class:`Override` changes in its instance.
OverrideKind = Literal["parameter", "estimates", "fmu", "step"]
#: ``Override.value`` that removes a parameter or an estimates key.
REMOVE: Any = None


@dataclass(frozen=True)
class Override:
    """One typed change of a scenario instance, shared by ``--set`` and sweeps.

    ``kind`` ``parameter``: ``name`` is a parameter, ``value`` a number, boolean or string (or an
    array for a camera's ``rotation``/``position``); ``estimates``: ``name`` a key of the
    instance's estimates rule (the rule is created when the instance has none); ``fmu``/``step``:
    the instance's FMU or step (``name`` unused). ``value`` :data:`REMOVE` (``None``) removes a
    parameter or rule key. ``origin`` names it in messages (``--set a.b=1``, ``run 7``).
    """

    instance: str
    name: str
    value: Any
    kind: OverrideKind = "parameter"
    origin: str = ""

    @classmethod
    def from_set(cls, text: str) -> Override:
        """``INSTANCE.PARAMETER=VALUE`` or ``INSTANCE.estimates.KEY=VALUE`` (``--set``)."""
        if "=" not in text:
            raise WmrFmuError(f"--set {one_line(text)}: expected instance.parameter=value")
        lhs, rhs = text.split("=", 1)
        ref = parse_port(lhs)
        if ref is None:
            raise WmrFmuError(f"--set {one_line(text)}: expected instance.parameter=value")
        origin = f"--set {one_line(lhs.strip())}"
        value = parse_override_value(rhs.strip(), origin)
        if ref.variable.startswith("estimates."):
            return cls(ref.instance, ref.variable.removeprefix("estimates."), value, "estimates",
                       origin)
        return cls(ref.instance, ref.variable, value, "parameter", origin)


def _overridden(scenario: Scenario, spec: InstanceSpec, o: Override) -> InstanceSpec:
    path, item = scenario.path, f"instances.{spec.name}"
    if o.kind == "fmu":
        if not isinstance(o.value, str) or not o.value.strip():
            raise _fail(path, f"{item}.fmu", f"expected an FMU name or path, got {o.value!r}")
        return replace(spec, fmu=o.value)
    if o.kind == "step":
        try:
            step = exact_seconds(o.value)
        except (TypeError, ValueError) as exc:
            raise _fail(path, f"{item}.step", str(exc)) from None
        if step <= 0:
            raise _fail(path, f"{item}.step", f"must be > 0, got {o.value!r}")
        return replace(spec, step=step)
    if o.kind == "estimates":
        table = dict(spec.estimates.table) if spec.estimates is not None else {}
        if o.value is REMOVE:
            table.pop(o.name, None)
        else:
            table[o.name] = o.value
        return replace(spec, estimates=parse_estimates(path, f"{item}.estimates", table),
                       given=dict(spec.written))
    if o.kind != "parameter":
        raise WmrFmuError(f"override of {spec.name}: unknown kind {o.kind!r}")
    given = dict(spec.written)
    if o.value is REMOVE:
        given.pop(o.name, None)
        for scalar in _POSE_ARRAYS.get(o.name, ()):
            given.pop(scalar, None)
    else:
        if o.name in _POSE_ARRAYS:  # an array replaces the scalars it stands for
            for scalar in _POSE_ARRAYS[o.name]:
                given.pop(scalar, None)
        given[o.name] = o.value
    params = _parse_parameters(path, f"{item}.parameters", given)
    return replace(spec, parameters=params, given=params if spec.estimates is not None else None)


def apply_overrides(
    scenario: Scenario,
    overrides: Sequence[Override] = (),
    stop_time: float | str | Fraction | None = None,
) -> Scenario:
    """The scenario with typed overrides applied in order (and ``stop_time`` replaced), the
    estimate rules derived again (a rule that follows a camera instance sees its new pose)."""
    instances = dict(scenario.instances)
    for o in overrides:
        if o.instance not in instances:
            where = o.origin or f"override {o.instance}.{o.name}"
            raise WmrFmuError(
                f"{where}: unknown instance '{o.instance}' in {scenario.path} "
                f"(instances: {', '.join(instances)})"
            )
        try:
            instances[o.instance] = _overridden(scenario, instances[o.instance], o)
        except WmrFmuError as exc:
            raise WmrFmuError(f"{o.origin}: {exc}" if o.origin else str(exc)) from None
    if overrides:
        try:
            instances = expand_estimates(scenario.path, instances)
        except WmrFmuError as exc:
            origins = ", ".join(dict.fromkeys(o.origin for o in overrides if o.origin))
            raise WmrFmuError(f"{origins}: {exc}" if origins else str(exc)) from None
    stop = scenario.stop_time
    if stop_time is not None:
        try:
            stop = exact_seconds(stop_time)
        except (TypeError, ValueError) as exc:
            raise WmrFmuError(f"--stop-time: {exc}") from None
        if stop <= scenario.start_time:
            raise WmrFmuError(
                f"--stop-time {stop_time}: must be greater than start_time "
                f"{float(scenario.start_time):g} s of {scenario.path}"
            )
    try:
        time_base = build_time_base(
            scenario.start_time, stop, {n: s.step for n, s in instances.items()},
            scenario.output_interval,
        )
    except TimeBaseError as exc:
        what = "--stop-time" if stop_time is not None else f"{scenario.path}: steps"
        raise WmrFmuError(f"{what}: {exc}") from None
    return replace(scenario, instances=instances, stop_time=stop, time_base=time_base)


def with_enumeration_codes(sc: Scenario) -> Scenario:
    """``sc`` with the choice companions of its FMI 3.0 instances given by Enumeration item
    name (``preset_code = "upcc"``) as the items' values (:func:`.model.choices.enumeration_codes`),
    as ``wmr-fmu run`` sets them; an FMI 2.0 instance's Integer stays (a name there is refused)."""
    if all(sc.fmi_of(name) != 3 for name in sc.instances):
        return sc
    return replace(sc, instances={
        name: replace(spec, parameters=enumeration_codes(spec.parameters))
        if sc.fmi_of(name) == 3 else spec for name, spec in sc.instances.items()})


def with_overrides(
    scenario: Scenario,
    sets: list[str] | tuple[str, ...] = (),
    stop_time: float | str | None = None,
) -> Scenario:
    """Apply ``--set instance.param=value`` (or ``instance.estimates.key=value``) and
    ``--stop-time`` to a parsed scenario (:class:`Override`, :func:`apply_overrides`)."""
    return apply_overrides(scenario, [Override.from_set(t) for t in sets], stop_time)


def with_steps(scenario: Scenario, steps: dict[str, Fraction | float | str]) -> Scenario:
    """The scenario with some instances' communication steps replaced."""
    instances = dict(scenario.instances)
    for name, step in steps.items():
        if name not in instances:
            raise WmrFmuError(f"{scenario.path}: unknown instance '{name}'")
        try:
            value = exact_seconds(step)
        except (TypeError, ValueError) as exc:
            raise WmrFmuError(f"{scenario.path}: step of '{name}': {exc}") from None
        instances[name] = replace(instances[name], step=value)
    try:
        time_base = build_time_base(
            scenario.start_time, scenario.stop_time, {n: s.step for n, s in instances.items()},
            scenario.output_interval,
        )
    except TimeBaseError as exc:
        raise WmrFmuError(f"{scenario.path}: steps: {exc}") from None
    return replace(scenario, instances=instances, time_base=time_base)


def with_steps_divided(scenario: Scenario, divisor: int) -> Scenario:
    """Every instance's communication step divided by ``divisor`` (output interval unchanged).

    Parameters that mirror a step (e.g. an AVSDC's ``frame_period``) are not touched: override
    them with :func:`with_overrides`.
    """
    if isinstance(divisor, bool) or not isinstance(divisor, int) or divisor < 1:
        raise WmrFmuError(f"step divisor must be a positive integer, got {divisor!r}")
    instances = {n: replace(s, step=s.step / divisor) for n, s in scenario.instances.items()}
    try:
        time_base = build_time_base(
            scenario.start_time, scenario.stop_time, {n: s.step for n, s in instances.items()},
            scenario.output_interval,
        )
    except TimeBaseError as exc:
        raise WmrFmuError(f"{scenario.path}: steps / {divisor}: {exc}") from None
    return replace(scenario, instances=instances, time_base=time_base)
