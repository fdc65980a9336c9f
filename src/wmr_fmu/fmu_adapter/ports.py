"""Ports of a wmr-fmu slave: their declaration, value coercion and the hot path's lookup helpers.

A :class:`Port` is one FMU variable with the metadata the build writes into
``modelDescription.xml`` (unit, description, min/max). :class:`PortTable` owns the ports and
values of one slave instance and registers each port with the FMI framework (the flavour's
``_register_port``: pythonfmu for FMI 2.0, pythonfmu3 for FMI 3.0); it builds, once the ports
are declared, the tables the hot path uses (names by value reference, the input references a
setter may write unchecked, C-level getters of the Real inputs and the outputs).

Imports only the standard library: framework-neutral, shared by the FMI 2.0 and 3.0 flavours.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from functools import lru_cache
from operator import itemgetter
from typing import Any

#: The port types (FMI 2.0 names; the FMI 3.0 variants map them to Float64, Int32, Boolean, String).
PORT_TYPES: tuple[str, ...] = ("Real", "Integer", "Boolean", "String")


@dataclass(frozen=True)
class Port:
    """One FMU variable with the metadata the build writes into modelDescription.xml."""

    name: str
    type: str  # Real | Integer | Boolean | String
    causality: str  # parameter | input | output
    start: Any
    description: str
    unit: str | None = None
    minimum: float | None = None
    maximum: float | None = None

    @property
    def variability(self) -> str:
        if self.causality == "parameter":
            return "fixed"
        if self.type == "Real":
            return "continuous"
        return "discrete"


def coerce(kind: str, value: Any) -> Any:
    """``value`` as the Python type of FMI type ``kind``."""
    if kind == "Real":
        return float(value)
    if kind == "Integer":
        return int(value)
    if kind == "Boolean":
        return bool(value)
    return str(value)


def kind_of(start: Any) -> str:
    """The FMI type of a start value."""
    if isinstance(start, bool):
        return "Boolean"
    if isinstance(start, int):
        return "Integer"
    if isinstance(start, float):
        return "Real"
    return "String"


def getter(names: tuple[str, ...]) -> Callable[[dict[str, Any]], tuple[Any, ...]]:
    """A function returning the values of ``names`` from a dict as one tuple (C-level
    :func:`operator.itemgetter`, which returns a bare value for one name and needs one)."""
    if not names:
        return lambda values: ()
    if len(names) == 1:
        name = names[0]
        return lambda values: (values[name],)
    return itemgetter(*names)


@lru_cache(maxsize=64)
def vector_names(prefix: str, count: int) -> tuple[str, ...]:
    return tuple(f"{prefix}{i}" for i in range(1, count + 1))


class PortTable:
    """Port declaration and the port tables of a slave (a mixin of
    :class:`~wmr_fmu.fmu_adapter.slave.WmrSlaveCore`; needs the flavour's ``_register_port``)."""

    ports: dict[str, Port]
    values: dict[str, Any]

    def _init_ports(self) -> None:
        self.ports = {}
        self.values = {}
        self._names_cache: dict[tuple, tuple[str, ...]] = {}
        self._ports_by_vr: dict[str, dict[int, Port]] = {kind: {} for kind in PORT_TYPES}

    def _build_tables(self, direct_feedthrough: bool) -> None:
        """Lookup tables of the hot path, built once after ``declare`` (the ports are fixed
        from then on): names by value reference, the value references an input setter may write
        without further checks, and C-level getters of the Real inputs and of all outputs."""
        self._name_by_vr = {kind: {vr: p.name for vr, p in ports.items()}
                            for kind, ports in self._ports_by_vr.items()}
        self._input_vrs = {kind: frozenset(vr for vr, p in ports.items()
                                           if p.causality == "input")
                           for kind, ports in self._ports_by_vr.items()}
        self._feedthrough_inputs = direct_feedthrough
        self._real_inputs = self.names("input", "Real")
        self._real_outputs = self.names("output", "Real")
        self._outputs = self.names("output")
        self._real_input_values = getter(self._real_inputs)
        self._real_output_values = getter(self._real_outputs)
        self._output_values = getter(self._outputs)

    # ----------------------------------------------------------------- declaration
    def _port(self, port: Port) -> None:
        if port.name in self.ports:
            raise ValueError(f"port {port.name!r} declared twice")
        self.ports[port.name] = port
        self.values[port.name] = coerce(port.type, port.start)
        name = port.name
        values = self.values
        kind = port.type

        def get() -> Any:
            return values[name]

        def set_(value: Any) -> None:
            values[name] = coerce(kind, value)

        value_reference = self._register_port(port, get, set_)
        self._ports_by_vr[port.type][value_reference] = port

    def _register_port(self, port: Port, get: Callable[[], Any],
                       set_: Callable[[Any], None]) -> int:  # pragma: no cover - per flavour
        """Register ``port`` with the FMI framework; its value reference."""
        raise NotImplementedError

    def parameter(self, name: str, start: Any, description: str, unit: str | None = None, *,
                  kind: str | None = None, minimum: float | None = None,
                  maximum: float | None = None) -> None:
        self._port(Port(name, kind or kind_of(start), "parameter", start, description, unit,
                        minimum, maximum))

    def input(self, name: str, start: Any, description: str, unit: str | None = None, *,
              kind: str | None = None, minimum: float | None = None,
              maximum: float | None = None) -> None:
        self._port(Port(name, kind or kind_of(start), "input", start, description, unit,
                        minimum, maximum))

    def output(self, name: str, start: Any, description: str, unit: str | None = None, *,
               kind: str | None = None, minimum: float | None = None,
               maximum: float | None = None) -> None:
        self._port(Port(name, kind or kind_of(start), "output", start, description, unit,
                        minimum, maximum))

    # ----------------------------------------------------------------- access
    def names(self, causality: str, kind: str | None = None) -> tuple[str, ...]:
        """Port names of one causality (and type), in declaration order (cached)."""
        key = (causality, kind, len(self.ports))
        cached = self._names_cache.get(key)
        if cached is None:
            cached = tuple(
                p.name
                for p in self.ports.values()
                if p.causality == causality and (kind is None or p.type == kind)
            )
            self._names_cache[key] = cached
        return cached

    def changed_parameters(self, names: Iterable[str]) -> list[str]:
        """The parameters among ``names`` whose value differs from their declared start."""
        ports, values = self.ports, self.values
        return [n for n in names if values[n] != coerce(ports[n].type, ports[n].start)]

    def vector(self, prefix: str, count: int) -> list[float]:
        """Values of the ports ``prefix1`` … ``prefix<count>`` (e.g. ``phi_a_initial_``)."""
        return [float(self.values[f"{prefix}{i}"]) for i in range(1, count + 1)]

    def set_vector(self, prefix: str, values: Iterable[float]) -> None:
        """Set the ports ``prefix1`` … ``prefix<n>`` to ``values`` (names built once)."""
        values = tuple(values)
        self.values.update(zip(vector_names(prefix, len(values)), map(float, values), strict=True))

    def _output_snapshot(self) -> tuple[Any, ...]:
        """The output values, in output declaration order (one tuple, built at C level)."""
        return self._output_values(self.values)

    def _restore_outputs(self, previous: tuple[Any, ...]) -> None:
        values = self.values
        for name, value in zip(self._outputs, previous, strict=True):
            values[name] = value
