"""The signal tables of a run and the prepared FMI calls that move values in and out of them.

:class:`SignalTable` holds, in two flat ctypes arrays shared with the FMUs' value buffers, every
output of every instance: Reals in one, Integers/Enumerations/Booleans in the other, each
instance's outputs contiguous. Reading an instance's outputs (``fmi2GetReal`` & co.) writes
straight into the table; setting an instance's inputs gathers its sources' entries with one
C-level ``itemgetter`` per type. Only the outputs somebody uses are in the table and read: the
sources of connections, the recorded signals and what observers ask for
(:meth:`~.observers.Observer.watched_outputs`). Next to it, ``held`` is what each instance
reported at its last communication point ≤ t that is to be recorded (its
:data:`~.coupling.KEEP` action copies into it), and ``rec_index`` picks the recorded columns out
of ``held`` (``recorded()``: the values of a row, one C-level call). No numpy: ``real`` and
``int`` give numpy views of the table for an observer that wants them.

:class:`InstanceCalls` are one instance's four actions as closures built once per run with every
lookup bound (the hot loop makes no attribute lookups): ``read(t)``, ``write(t)``,
``step(t)``, ``keep(t)``. Each returns the FMI status; on a status above Warning the failing
function's name is left in :attr:`InstanceCalls.failed`. Initialisation and the step loop use
the same calls. An action with nothing to do is ``None`` (no outputs used: no ``read``; no
inputs: no ``write``; nothing recorded: no ``keep``) and the runner leaves it out of its plan.

``write`` sets only what may have changed: FMI 2.0 keeps input values between calls, and the
table entries of an instance's inputs change only when one of its sources is read. Every ``read``
stamps its instance with a new count (:attr:`SignalTable.stamps`); a ``write`` whose sources
carry no newer stamp than its own last ``write`` makes no FMI call. (Exact, not a comparison of
values: a read that returns the same values still counts as a change.)
"""

from __future__ import annotations

import ctypes
from collections.abc import Callable, Collection, Mapping, Sequence
from dataclasses import dataclass
from operator import itemgetter
from typing import Any

from .checks import Port
from .fmu import BATCH_GET, BATCH_SET, BATCH_STEP, BatchCall, FmuInstance, Variable
from .graph import Edge

Call = Callable[[float], int]

_INT_TYPES = ("Integer", "Enumeration")


@dataclass
class _Inputs:
    """Same-type inputs of one instance: value references, values, where their sources are."""

    vrs: Any
    count: int
    values: Any
    gather: Callable[[Any], Any]  # the source entries out of the table (one C-level call)


def _inputs(vrs: list[int], sources: list[int], ctype: type) -> _Inputs:
    values = (ctype * len(vrs))()
    if len(sources) == 1:
        only = sources[0]

        def gather(table: Any) -> tuple[Any]:
            return (table[only],)
    elif sources:
        gather = itemgetter(*sources)
    else:
        def gather(table: Any) -> tuple[()]:
            return ()
    return _Inputs((ctypes.c_uint * len(vrs))(*vrs), len(vrs), values, gather)


class SignalTable:
    """Every output of every instance, the held (recorded) values and the recorded columns."""

    def __init__(self, names: Sequence[str], outputs: Mapping[str, list[Variable]],
                 recorded: Sequence[Port],
                 used: Collection[tuple[str, str]] | None = None) -> None:
        self.names = list(names)
        if used is not None:  # only these outputs (and the recorded ones) are kept and read
            used = set(used) | {(p.instance, p.var.name) for p in recorded}
            outputs = {n: [v for v in outputs[n] if (n, v.name) in used] for n in self.names}
        #: per instance (in :attr:`names` order), the count of its last ``read`` (see the module)
        self.stamps = [0] * (len(self.names) + 1)  # the last entry: the running count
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
        #: recorded values: reals first, then integers/booleans (as float)
        self.held = (ctypes.c_double * max(self.n_real + self.n_int, 1))()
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
        self.rec_index = rec_index
        #: the recorded values out of :attr:`held`, as a tuple
        self.recorded: Callable[[Any], tuple[float, ...]] = (
            itemgetter(*rec_index) if len(rec_index) > 1
            else (lambda held, k=rec_index[0]: (held[k],)) if rec_index else (lambda held: ()))

    @property
    def real(self) -> Any:
        """The Real outputs as a numpy view of the table (imports numpy)."""
        import numpy as np

        return np.frombuffer(self.real_c, dtype=np.float64)

    @property
    def int(self) -> Any:
        """The Integer/Enumeration/Boolean outputs as a numpy view of the table."""
        import numpy as np

        return np.frombuffer(self.int_c, dtype=np.int32)

    def position(self, instance: str, variable: str) -> int | None:
        """Index of a Real output in :attr:`real` (``None`` if there is no such Real output, or
        nobody uses it: ask for it with :meth:`~.observers.Observer.watched_outputs`)."""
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

    def recorded_from(self, name: str) -> bool:
        """Whether any recorded column is an output of instance ``name``."""
        rs, _, held_ints = self.held_slices(name)
        return any(rs.start <= k < rs.stop or held_ints.start <= k < held_ints.stop
                   for k in self.rec_index)


class InstanceCalls:
    """One instance's prepared ``read``, ``write``, ``step`` and ``keep`` (see the module)."""

    def __init__(self, inst: FmuInstance, table: SignalTable, incoming: Sequence[Edge],
                 step_seconds: float, every_write: bool = False) -> None:
        """``every_write``: set the inputs at every ``write``, changed or not (the old way;
        benchmarks compare the two)."""
        self.inst = inst
        self.failed = ""  # the FMI function that last returned a status above Warning
        comp = inst.component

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
                ("Real", inst.raw_set_real, table.real_c, ctypes.c_double),
                ("Integer", inst.raw_set_integer, table.int_c, ctypes.c_int),
                ("Boolean", inst.raw_set_boolean, table.int_c, ctypes.c_int)):
            g = _inputs(*groups[kind], ctype)
            if g.count:
                setters.append((g.gather, source, raw_set, g.vrs, g.count, g.values,
                                f"fmi2Set{kind}"))
        getters_t, setters_t = tuple(getters), tuple(setters)
        do_step = inst.raw_do_step
        h = step_seconds
        held = table.held
        real_c, int_c = table.real_c, table.int_c
        rs, ints, held_ints = table.held_slices(inst.name)
        has_ints = ints.stop > ints.start
        stamps = table.stamps
        me, count = table.names.index(inst.name), len(table.names)
        source_index = sorted({table.names.index(e.source_instance) for e in incoming})
        newest: Callable[[list[int]], Any] = (
            itemgetter(*source_index) if len(source_index) > 1
            else (lambda st, k=source_index[0] if source_index else count: (st[k],)))
        written = -1  # the count at this instance's last write (-1: never written)

        def read(t: float = 0.0) -> int:
            for fn, vrs, n, vals, name in getters_t:
                st = fn(comp, vrs, n, vals)
                if st > 1:
                    self.failed = name
                    return st
            stamps[count] += 1
            stamps[me] = stamps[count]
            return 0

        def write(t: float = 0.0) -> int:
            nonlocal written
            if max(newest(stamps)) <= written and not every_write:
                return 0  # no source read since the last write: the FMU holds these values
            written = stamps[count]
            for gather, src, fn, vrs, n, vals, name in setters_t:
                vals[:] = gather(src)
                st = fn(comp, vrs, n, vals)
                if st > 1:
                    self.failed = name
                    written = -1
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
            held[rs] = real_c[rs]
            if has_ints:
                held[held_ints] = int_c[ints]
            return 0

        def batch(verbs: Sequence[str]) -> Call:
            """The actions ``verbs`` (``read``, ``write``, ``step``, in that order) as one
            ``wmrFmi2Batch`` call (``inst.raw_batch``), with their effects exactly as one after
            the other: the inputs set only if a source was read since the last write, the
            table stamped after the read, the step counted."""
            assert inst.raw_batch is not None
            raw = inst.raw_batch
            entries: list[tuple[int, Any, int, Any, str]] = []  # (op, vrs, n, values, name)
            for verb in verbs:
                if verb == "write":
                    entries += [(BATCH_SET[name[7:]], vrs, n, vals, name)
                                for gather, src, fn, vrs, n, vals, name in setters_t]
                elif verb == "read":
                    entries += [(BATCH_GET[name[7:]], vrs, n, vals, name)
                                for fn, vrs, n, vals, name in getters_t]
                elif verb == "stage":
                    entries += [(BATCH_GET[g[4][7:]], g[1], g[2], buf, "stage " + g[4])
                                for g, buf in zip(getters_t, staging, strict=True)]
                else:
                    entries.append((BATCH_STEP, None, 0, None, "fmi2DoStep"))
            with_sets = entries
            plain = [e for e in entries if e[0] not in BATCH_SET.values()]  # inputs unchanged

            def ops(calls: list[tuple[int, Any, int, Any, str]]) -> tuple[Any, int, tuple[str, ...]]:
                arr = (BatchCall * max(len(calls), 1))()
                for k, (op, vrs, n, vals, _) in enumerate(calls):
                    arr[k].op, arr[k].nvr = op, n
                    if vrs is not None:
                        arr[k].vr = ctypes.cast(vrs, ctypes.POINTER(ctypes.c_uint))
                        arr[k].values = ctypes.cast(vals, ctypes.c_void_p)
                return arr, len(calls), tuple(c[4] for c in calls)

            full, n_full, full_names = ops(with_sets)
            short, n_short, short_names = ops(plain)
            reads, writes, steps_in = "read" in verbs, "write" in verbs, "step" in verbs
            failed_at = ctypes.c_size_t(0)
            gathers = tuple((setter[0], setter[1], setter[5]) for setter in setters_t)
            failed_ref = ctypes.byref(failed_at)

            stages = "stage" in verbs

            def batched(t: float = 0.0) -> int:
                nonlocal written, steps, pending
                arr, n, names = short, n_short, short_names
                if writes and (every_write or max(newest(stamps)) > written):
                    written = stamps[count]
                    for gather, src, vals in gathers:
                        vals[:] = gather(src)
                    arr, n, names = full, n_full, full_names
                st = raw(comp, arr, n, t, h, failed_ref)
                if st > 1 and stages and failed_at.value < n and names[failed_at.value][:6] == "stage ":
                    # the get after the step failed: reported where the read would have been
                    pending = (st, names[failed_at.value][6:])
                    steps += 1
                    return 0
                if st > 1:
                    k = failed_at.value
                    self.failed = names[k] if k < n else "wmrFmi2Batch"
                    if any(x.startswith("fmi2Set") for x in names[:k + 1]):
                        written = -1  # (as a failed write: set them again, should it go on)
                    # the calls before the failing one took place
                    done = names[:k]
                    if reads and any(x.startswith("fmi2Get") for x in done):
                        stamps[count] += 1
                        stamps[me] = stamps[count]
                    if steps_in and "fmi2DoStep" in done:
                        steps += 1
                    return st
                if reads:
                    stamps[count] += 1
                    stamps[me] = stamps[count]
                if steps_in:
                    steps += 1
                return st

            return batched

        # the staged outputs of a step (batch verb "stage"), copied into the table by commit()
        staging = [(type(g[3]))() for g in getters_t]
        copies = tuple((g[3], buf, ctypes.sizeof(buf)) for g, buf in zip(getters_t, staging,
                                                                         strict=True))
        pending: tuple[int, str] | None = None  # a staged get that failed: (status, function)
        memmove = ctypes.memmove

        def commit(t: float = 0.0) -> int:
            """The read of a staged instance: its outputs got with its last step, into the
            table (or the failure of that get, reported here)."""
            nonlocal pending
            if pending is not None:
                st, self.failed = pending
                pending = None
                return st
            for view, buf, size in copies:
                memmove(view, buf, size)
            stamps[count] += 1
            stamps[me] = stamps[count]
            return 0

        self.commit: Call = commit
        #: ``batch(verbs)``: several actions as one foreign call (``None`` without the runtime's
        #: ``wmrFmi2Batch``)
        self.batch: Callable[[Sequence[str]], Call] | None = (
            batch if inst.raw_batch is not None else None)
        #: ``None``: nothing to do (see the module); initialisation calls :meth:`run` instead
        self.read: Call | None = read if getters_t else None
        self.write: Call | None = write if setters_t else None
        self.step: Call = step
        self.keep: Call | None = keep if table.recorded_from(inst.name) else None
        #: completed ``fmi2DoStep`` calls
        self.steps_done: Callable[[], int] = steps_done

    def run(self, action: str, t: float = 0.0) -> int:
        """Call ``read``, ``write`` or ``keep`` if there is anything to do (status 0 if not)."""
        call = getattr(self, action)
        return call(t) if call is not None else 0
