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

Parsing is strict: an unknown key, a value of the wrong type, a step ≤ 0 or stop ≤ start, a
malformed or duplicate connection is a :class:`~wmr_fmu.errors.WmrFmuError` whose one-line
message names the file, the item and what is wrong. Checks that need the FMUs (variables exist,
causality, types, units; parameters one of our FMUs would ignore, :mod:`wmr_fmu.parameter_use`) are
done by :mod:`wmr_fmu.master` before any FMU runs.
"""

from __future__ import annotations

import re
import sys
import tomllib
from dataclasses import dataclass, field, replace
from fractions import Fraction
from pathlib import Path
from typing import Any, Literal

from .errors import WmrFmuError, one_line
from .master.timebase import TimeBase, TimeBaseError, build_time_base, exact_seconds

ParameterValue = bool | int | float | str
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
    }
)
_INSTANCE_KEYS = frozenset({"fmu", "step", "parameters", "description"})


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
class InstanceSpec:
    """One FMU instance of a scenario."""

    name: str
    fmu: str
    step: Fraction
    parameters: dict[str, ParameterValue] = field(default_factory=dict)
    description: str = ""

    @property
    def fmu_is_path(self) -> bool:
        return is_fmu_path(self.fmu)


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


def _parse_parameters(path: Path, item: str, table: object) -> dict[str, ParameterValue]:
    if not isinstance(table, dict):
        raise _fail(path, item, f"expected a table, got {_type_name(table)}")
    params: dict[str, ParameterValue] = {}
    for key, value in table.items():
        if not isinstance(value, bool | int | float | str):
            raise _fail(
                path, f"{item}.{key}",
                f"expected a number, boolean or string, got {_type_name(value)} {value!r}",
            )
        params[key] = value
    return params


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
    return InstanceSpec(name=name, fmu=fmu, step=step, parameters=params, description=desc)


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
    instances = {n: _parse_instance(path, n, t) for n, t in raw_instances.items()}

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


def parse_override_value(text: str, where: str = "--set") -> ParameterValue:
    """A ``--set`` value: a TOML scalar (``3``, ``1e8``, ``true``, ``"x"``) or a bare string."""
    try:
        value = tomllib.loads(f"v = {text}")["v"]
    except (tomllib.TOMLDecodeError, ValueError):
        return text
    except RecursionError:
        raise WmrFmuError(f"{where}: value: {_TOO_DEEP}") from None
    if not isinstance(value, bool | int | float | str):
        raise WmrFmuError(f"--set: value {text!r} must be a number, boolean or string")
    return value


def with_overrides(
    scenario: Scenario,
    sets: list[str] | tuple[str, ...] = (),
    stop_time: float | str | None = None,
) -> Scenario:
    """Apply ``--set instance.param=value`` and ``--stop-time`` to a parsed scenario."""
    instances = dict(scenario.instances)
    for text in sets:
        if "=" not in text:
            raise WmrFmuError(f"--set {text}: expected instance.parameter=value")
        lhs, rhs = text.split("=", 1)
        ref = parse_port(lhs)
        if ref is None:
            raise WmrFmuError(f"--set {text}: expected instance.parameter=value")
        if ref.instance not in instances:
            raise WmrFmuError(
                f"--set {lhs}: unknown instance '{ref.instance}' in {scenario.path} "
                f"(instances: {', '.join(instances)})"
            )
        spec = instances[ref.instance]
        params = dict(spec.parameters)
        params[ref.variable] = parse_override_value(rhs.strip(), f"--set {one_line(lhs)}")
        instances[ref.instance] = replace(spec, parameters=params)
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
