"""The signal tables of a run and the prepared FMI calls that move values in and out of them.

:class:`SignalTable` holds, in two flat ctypes arrays shared with the FMUs' value buffers, every
output of every instance: Reals in one, Integers/Enumerations/Booleans in the other, each
instance's outputs contiguous. Reading an instance's outputs (``fmi2GetReal`` & co.) writes
straight into the table; setting an instance's inputs gathers its sources' entries with one
``numpy.take`` per type. Next to it, ``held`` is what each instance reported at its last
communication point ≤ t that is to be recorded (its :data:`~.coupling.KEEP` action copies into
it), and ``rec_index`` picks the recorded columns out of ``held``.

:class:`InstanceCalls` are one instance's four actions as closures built once per run with every
lookup bound (the hot loop makes no attribute lookups and allocates nothing): ``read(t)``,
``write(t)``, ``step(t)``, ``keep(t)``. Each returns the FMI status; on a status above Warning
the failing function's name is left in :attr:`InstanceCalls.failed`. Initialisation and the
step loop use the same calls.
"""

from __future__ import annotations

import ctypes
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .checks import Port
from .fmu import FmuInstance, Variable
from .graph import Edge

Call = Callable[[float], int]

_INT_TYPES = ("Integer", "Enumeration")


@dataclass
class _Inputs:
    """Same-type inputs of one instance: value references, values, where their sources are."""

    vrs: Any
    count: int
    values: Any
    np_values: np.ndarray | None
    src_index: np.ndarray


def _inputs(vrs: list[int], sources: list[int], ctype: type) -> _Inputs:
    values = (ctype * len(vrs))()
    dtype = np.float64 if ctype is ctypes.c_double else np.int32
    return _Inputs((ctypes.c_uint * len(vrs))(*vrs), len(vrs), values,
                   np.frombuffer(values, dtype=dtype) if vrs else None,
                   np.array(sources, dtype=np.intp))


class SignalTable:
    """Every output of every instance, the held (recorded) values and the recorded columns."""

    def __init__(self, names: Sequence[str], outputs: Mapping[str, list[Variable]],
                 recorded: Sequence[Port]) -> None:
        self.names = list(names)
        real_pos: dict[tuple[str, str], int] = {}
        int_pos: dict[tuple[str, str], int] = {}
        #: instance → (its Real outputs, Integer/Enumeration outputs, Boolean outputs)
        self.outputs: dict[str, tuple[list[Variable], list[Variable], list[Variable]]] = {}
        for name in self.names:
            r = [v for v in outputs[name] if v.type == "Real"]
            i = [v for v in outputs[name] if v.type in _INT_TYPES]
            b = [v for v in outputs[name] if v.type == "Boolean"]
            self.outputs[name] = (r, i, b)
            for v in r:
                real_pos[(name, v.name)] = len(real_pos)
            for v in i + b:
                int_pos[(name, v.name)] = len(int_pos)
        self.real_pos, self.int_pos = real_pos, int_pos
        self.n_real, self.n_int = len(real_pos), len(int_pos)
        self.real_c = (ctypes.c_double * max(self.n_real, 1))()
        self.int_c = (ctypes.c_int * max(self.n_int, 1))()
        self.real = np.frombuffer(self.real_c, dtype=np.float64)
        self.int = np.frombuffer(self.int_c, dtype=np.int32)
        #: recorded values: reals first, then integers/booleans (as float)
        self.held = np.zeros(self.n_real + self.n_int, dtype=np.float64)
        self.columns = [f"{p.instance}.{p.var.name}" for p in recorded]
        rec_index: list[int] = []
        self.integer_columns: list[int] = []
        for k, p in enumerate(recorded):
            key = (p.instance, p.var.name)
            if p.var.type == "Real":
                rec_index.append(real_pos[key])
            else:
                rec_index.append(self.n_real + int_pos[key])
                self.integer_columns.append(k)
        self.rec_index = np.array(rec_index, dtype=np.intp)

    def position(self, instance: str, variable: str) -> int | None:
        """Index of a Real output in :attr:`real` (``None`` if there is no such Real output)."""
        return self.real_pos.get((instance, variable))

    def output_views(self, name: str) -> list[tuple[str, list[Variable], Any]]:
        """``(type, variables, ctypes view into the table)`` of an instance's outputs."""
        r, i, b = self.outputs[name]
        r0 = self.real_pos[(name, r[0].name)] if r else 0
        i0 = self.int_pos[(name, (i + b)[0].name)] if i + b else 0

        def view(arr: Any, ctype: type, start: int, n: int) -> Any:
            return (ctype * n).from_buffer(arr, start * ctypes.sizeof(ctype)) if n else None

        return [("Real", r, view(self.real_c, ctypes.c_double, r0, len(r))),
                ("Integer", i, view(self.int_c, ctypes.c_int, i0, len(i))),
                ("Boolean", b, view(self.int_c, ctypes.c_int, i0 + len(i), len(b)))]

    def held_slices(self, name: str) -> tuple[slice, slice, slice]:
        """``(reals in table and held, integers in the table, integers in held)``."""
        r, i, b = self.outputs[name]
        r0 = self.real_pos[(name, r[0].name)] if r else 0
        ints = i + b
        i0 = self.int_pos[(name, ints[0].name)] if ints else 0
        return (slice(r0, r0 + len(r)), slice(i0, i0 + len(ints)),
                slice(self.n_real + i0, self.n_real + i0 + len(ints)))


class InstanceCalls:
    """One instance's prepared ``read``, ``write``, ``step`` and ``keep`` (see the module)."""

    def __init__(self, inst: FmuInstance, table: SignalTable, incoming: Sequence[Edge],
                 step_seconds: float) -> None:
        self.inst = inst
        self.failed = ""  # the FMI function that last returned a status above Warning
        comp = inst.component
        take = np.take

        getters = []
        raw_get = {"Real": inst.raw_get_real, "Integer": inst.raw_get_integer,
                   "Boolean": inst.raw_get_boolean}
        for kind, variables, view in table.output_views(inst.name):
            if variables:
                vrs = (ctypes.c_uint * len(variables))(*[v.value_reference for v in variables])
                getters.append((raw_get[kind], vrs, len(variables), view, f"fmi2Get{kind}"))

        groups: dict[str, tuple[list[int], list[int]]] = {k: ([], []) for k in
                                                          ("Real", "Integer", "Boolean")}
        for e in incoming:
            var = inst.fmu.variables[e.target_var]
            src = (e.source_instance, e.source_var)
            kind = "Integer" if var.type in _INT_TYPES else var.type
            groups[kind][0].append(var.value_reference)
            groups[kind][1].append(table.real_pos[src] if kind == "Real" else table.int_pos[src])
        setters = []
        for kind, raw_set, source, ctype in (
                ("Real", inst.raw_set_real, table.real, ctypes.c_double),
                ("Integer", inst.raw_set_integer, table.int, ctypes.c_int),
                ("Boolean", inst.raw_set_boolean, table.int, ctypes.c_int)):
            g = _inputs(*groups[kind], ctype)
            if g.count:
                setters.append((source, g.src_index, g.np_values, raw_set, g.vrs, g.count,
                                g.values, f"fmi2Set{kind}"))
        getters_t, setters_t = tuple(getters), tuple(setters)
        do_step = inst.raw_do_step
        h = step_seconds
        held = table.held
        real_np, int_np = table.real, table.int
        rs, ints, held_ints = table.held_slices(inst.name)
        has_ints = ints.stop > ints.start

        def read(t: float = 0.0) -> int:
            for fn, vrs, n, vals, name in getters_t:
                st = fn(comp, vrs, n, vals)
                if st > 1:
                    self.failed = name
                    return st
            return 0

        def write(t: float = 0.0) -> int:
            for src, idx, out, fn, vrs, n, vals, name in setters_t:
                take(src, idx, out=out, mode="clip")  # indices valid; skips checks
                st = fn(comp, vrs, n, vals)
                if st > 1:
                    self.failed = name
                    return st
            return 0

        steps = 0

        def step(t: float) -> int:
            nonlocal steps
            st = do_step(comp, t, h, 1)
            if st > 1:
                self.failed = "fmi2DoStep"
                return st
            steps += 1
            return st

        def steps_done() -> int:
            return steps

        def keep(t: float = 0.0) -> int:
            held[rs] = real_np[rs]
            if has_ints:
                held[held_ints] = int_np[ints]
            return 0

        self.read: Call = read
        self.write: Call = write
        self.step: Call = step
        self.keep: Call = keep
        #: completed ``fmi2DoStep`` calls
        self.steps_done: Callable[[], int] = steps_done
