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
stamps its instance with a new count (:attr:`SignalTable.stamps`); a ``write`` sets an input
type (Real, Integer, Boolean) only when one of *that type's* sources carries a newer stamp than
its last set. (Exact, not a comparison of values: a read that returns the same values still
counts as a change.) ``read_part`` reads the connected and watched outputs alone (the first
:attr:`SignalTable.prefix` of each block): the runner uses it where no keep needs the
recorded-only ones before the instance's next read.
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


@dataclass
class BatchParts:
    """One :meth:`InstanceCalls.batch` call and what the step loop in C (:mod:`.cloop`) needs
    of it."""

    run: Call  # the Python call (``batch(verbs)``)
    variant: Callable[[int], Any]  # mask -> (call, count, names), built on first use
    arrays: dict[int, Any]  # mask -> its ``WmrFmi2Call`` array (once built)
    #: ``(mask, status, k) -> status``: the bookkeeping after a failed call (both loops)
    after_failure: Callable[[int, int, int], int]
    failed_at: Any  # the ``c_size_t`` the runtime stores the failing call's index in
    setters: int  # how many input types it may set (0: no write among its verbs)
    reads: bool
    steps: bool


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
        always = set(used) if used is not None else None
        if used is not None:  # only these outputs (and the recorded ones) are kept and read
            used = set(used) | {(p.instance, p.var.name) for p in recorded}
            # each instance's used outputs first: a read of those alone gets a prefix of its
            # table block (:attr:`prefix`); the recorded-only ones after them
            outputs = {n: ([v for v in outputs[n] if (n, v.name) in always]
                           + [v for v in outputs[n] if (n, v.name) in used - always])
                       for n in self.names}
        #: per instance (in :attr:`names` order), the count of its last ``read`` (see the module)
        self.stamps = [0] * (len(self.names) + 1)  # the last entry: the running count
        real_pos: dict[tuple[str, str], int] = {}
        int_pos: dict[tuple[str, str], int] = {}
        #: instance → (its Real outputs, Integer/Enumeration outputs, Boolean outputs)
        self.outputs: dict[str, tuple[list[Variable], list[Variable], list[Variable]]] = {}
        #: instance → how many of its Real, Integer, Boolean outputs (first in their block) are
        #: connected or watched: all of them without ``used``
        self.prefix: dict[str, tuple[int, int, int]] = {}
        for name in self.names:
            r = [v for v in outputs[name] if v.type == "Real"]
            i = [v for v in outputs[name] if v.type in _INT_TYPES]
            b = [v for v in outputs[name] if v.type == "Boolean"]
            self.outputs[name] = (r, i, b)
            self.prefix[name] = tuple(len(vs) if always is None else
                                      sum((name, v.name) in always for v in vs) for vs in (r, i, b))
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
        for (kind, variables, view), used in zip(table.output_views(inst.name),
                                                 table.prefix[inst.name], strict=True):
            if variables:
                vrs = (ctypes.c_uint * len(variables))(*[v.value_reference for v in variables])
                getters.append((raw_get[kind], vrs, len(variables), view, f"fmi2Get{kind}", used))

        groups: dict[str, tuple[list[int], list[int], set[int]]] = {
            k: ([], [], set()) for k in ("Real", "Integer", "Boolean")}
        for e in incoming:
            var = inst.fmu.variables[e.target_var]
            src = (e.source_instance, e.source_var)
            kind = "Integer" if var.type in _INT_TYPES else var.type
            groups[kind][0].append(var.value_reference)
            groups[kind][1].append(table.real_pos[src] if kind == "Real" else table.int_pos[src])
            groups[kind][2].add(table.names.index(e.source_instance))
        stamps = table.stamps
        me, count = table.names.index(inst.name), len(table.names)
        setters = []
        for kind, raw_set, source, ctype in (
                ("Real", inst.raw_set_real, table.real_c, ctypes.c_double),
                ("Integer", inst.raw_set_integer, table.int_c, ctypes.c_int),
                ("Boolean", inst.raw_set_boolean, table.int_c, ctypes.c_int)):
            g = _inputs(*groups[kind][:2], ctype)
            if g.count:
                index = sorted(groups[kind][2])
                # the newest stamp of its sources (one C-level call; a tuple's max for several)
                newest: Callable[[list[int]], Any] = itemgetter(*index)
                setters.append((g.gather, source, raw_set, g.vrs, g.count, g.values,
                                f"fmi2Set{kind}", newest))
        getters_t, setters_t = tuple(g[:5] for g in getters), tuple(setters)
        #: the reads of the connected and watched outputs alone (the first ``used`` of a block)
        part_t = tuple((fn, vrs, used, view, name) for fn, vrs, n, view, name, used in getters
                       if used)
        do_step = inst.raw_do_step
        h = step_seconds
        held = table.held
        real_c, int_c = table.real_c, table.int_c
        rs, ints, held_ints = table.held_slices(inst.name)
        has_ints = ints.stop > ints.start
        #: per setter (one per input type), the count at its last write (-1: never written).
        #: FMI 2.0 keeps input values: a type's inputs are set only when one of *their* sources
        #: was read since (``camera.visible`` waits for the 100 Hz camera; the Reals do not)
        written = [-1] * len(setters_t)
        bits = tuple(1 << g for g in range(len(setters_t)))
        #: per setter: (its bit, index, newest-stamp getter, one source?, gather, table, values)
        gathers = tuple((bits[g], g, s[7], len(groups[s[6][7:]][2]) == 1, s[0], s[1], s[5])
                        for g, s in enumerate(setters_t))

        def due() -> int:
            """The setters to call now, as a bit mask (see :data:`written`), their values
            gathered and their stamps taken."""
            mask = 0
            now = stamps[count]
            for bit, g, newest, single, gather, src, vals in gathers:
                last = newest(stamps)
                if (last if single else max(last)) > written[g] or every_write:
                    written[g] = now
                    vals[:] = gather(src)
                    mask |= bit
            return mask

        def reader(calls: tuple[Any, ...]) -> Call:
            def read(t: float = 0.0) -> int:
                for fn, vrs, n, vals, name in calls:
                    st = fn(comp, vrs, n, vals)
                    if st > 1:
                        self.failed = name
                        return st
                stamps[count] += 1
                stamps[me] = stamps[count]
                return 0

            return read

        def write(t: float = 0.0) -> int:
            mask = due()
            if not mask:
                return 0  # no source read since the last write: the FMU holds these values
            for g, (_, _, fn, vrs, n, vals, name, _) in enumerate(setters_t):
                if mask & bits[g]:
                    st = fn(comp, vrs, n, vals)
                    if st > 1:
                        self.failed = name
                        for x in range(len(written)):  # set them again, should it go on
                            if mask & bits[x]:
                                written[x] = -1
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

        def batch(verbs: Sequence[str], direct: bool = False) -> Call:
            """The actions ``verbs`` (``read``/``read_part``, ``write``, ``step`` and its
            ``stage``/``stage_part``, in that order) as one ``wmrFmi2Batch`` call, with their
            effects exactly as one after the other: each input type set only if one of its
            sources was read since its last write, the table stamped after the read, the step
            counted. ``direct``: a stage gets the outputs straight into the table (the runner
            checked that nobody looks at them before the read, :meth:`commit_direct`)."""
            return batch_parts(verbs, direct).run

        made: dict[tuple[tuple[str, ...], bool], BatchParts] = {}

        def batch_parts(verbs: Sequence[str], direct: bool = False) -> BatchParts:
            """:meth:`batch` and its parts (for the step loop in C, :mod:`.cloop`), made once
            per ``(verbs, direct)``: every point binding the same group shares them (their state
            is the instance's: stamps, written counts, steps, a pending failure)."""
            key = (tuple(verbs), direct)
            found = made.get(key)
            if found is None:
                found = made[key] = make_parts(*key)
            return found

        def make_parts(verbs: tuple[str, ...], direct: bool) -> BatchParts:
            assert inst.raw_batch is not None
            raw, bind = inst.raw_batch, inst.bind_batch
            entries: list[tuple[int, Any, int, Any, str, int]] = []  # (op, vrs, n, values, name, group)
            for verb in verbs:
                if verb == "write":
                    entries += [(BATCH_SET[s[6][7:]], s[3], s[4], s[5], s[6], bits[g])
                                for g, s in enumerate(setters_t)]
                elif verb in ("read", "read_part"):
                    entries += [(BATCH_GET[name[7:]], vrs, n, vals, name, 0)
                                for fn, vrs, n, vals, name in (getters_t if verb == "read"
                                                                else part_t)]
                elif verb in ("stage", "stage_part"):
                    entries += [(BATCH_GET[g[4][7:]], g[1], g[2] if verb == "stage" else g[5],
                                 g[3] if direct else buf, "stage " + g[4], 0)
                                for g, buf in zip(getters, staging, strict=True)
                                if verb == "stage" or g[5]]
                else:
                    entries.append((BATCH_STEP, None, 0, None, "fmi2DoStep", 0))
            failed_at = ctypes.c_size_t(0)
            failed_ref = ctypes.byref(failed_at)
            arrays: dict[int, Any] = {}  # mask -> its WmrFmi2Call array (kept alive here)
            variants: dict[int, tuple[Callable[[float, float], int], int, tuple[str, ...]]] = {}

            def variant(mask: int) -> tuple[Callable[[float, float], int], int, tuple[str, ...]]:
                """The call with the setters of ``mask`` (built once, on first use)."""
                calls = [e for e in entries if not e[5] or e[5] & mask]
                arr = (BatchCall * max(len(calls), 1))()
                for k, (op, vrs, n, vals, _, _) in enumerate(calls):
                    arr[k].op, arr[k].nvr = op, n
                    if vrs is not None:
                        arr[k].vr = ctypes.cast(vrs, ctypes.POINTER(ctypes.c_uint))
                        arr[k].values = ctypes.cast(vals, ctypes.c_void_p)
                arrays[mask] = arr
                n_calls = len(calls)
                if bind is not None:
                    call = bind(arr, n_calls, failed_at)
                else:
                    def call(t: float, h: float, arr: Any = arr, n: int = n_calls) -> int:
                        return raw(comp, arr, n, t, h, failed_ref)
                variants[mask] = found = (call, n_calls, tuple(c[4] for c in calls))
                return found

            reads = "read" in verbs or "read_part" in verbs
            writes, steps_in = "write" in verbs, "step" in verbs
            stages = "stage" in verbs or "stage_part" in verbs
            get_variant = variants.get

            def after_failure(mask: int, st: int, k: int) -> int:
                """The bookkeeping after variant ``mask`` returned ``st`` > Warning at its call
                ``k`` (both step loops); the status to report now (0: a failed stage, reported
                by the commit)."""
                nonlocal steps, pending
                names = variants[mask][2]
                n = len(names)
                if stages and k < n and names[k][:6] == "stage ":
                    # the get after the step failed: reported where the read would have been
                    pending = (st, names[k][6:])
                    steps += 1
                    return 0
                self.failed = names[k] if k < n else "wmrFmi2Batch"
                for g in range(len(written)):
                    if mask & bits[g]:
                        written[g] = -1  # (as a failed write: set them again, should it go on)
                # the calls before the failing one took place
                done = names[:k]
                if reads and any(x.startswith("fmi2Get") for x in done):
                    stamps[count] += 1
                    stamps[me] = stamps[count]
                if steps_in and "fmi2DoStep" in done:
                    steps += 1
                return st

            def batched(t: float = 0.0) -> int:
                nonlocal steps
                mask = due() if writes else 0
                call = (get_variant(mask) or variant(mask))[0]
                st = call(t, h)
                if st < 2:
                    if reads:
                        stamps[count] += 1
                        stamps[me] = stamps[count]
                    if steps_in:
                        steps += 1
                    return st
                return after_failure(mask, st, failed_at.value)

            return BatchParts(batched, variant, arrays, after_failure, failed_at,
                              len(setters_t) if writes else 0, reads, steps_in)

        # the staged outputs of a step (batch verb "stage"), copied into the table by commit()
        staging = [(type(g[3]))() for g in getters]
        copies = tuple((g[3], buf, ctypes.sizeof(buf)) for g, buf in zip(getters, staging,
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

        def commit_direct(t: float = 0.0) -> int:
            """:meth:`commit` of outputs staged straight into the table (``batch(direct=True)``)."""
            nonlocal pending
            if pending is not None:
                st, self.failed = pending
                pending = None
                return st
            stamps[count] += 1
            stamps[me] = stamps[count]
            return 0

        self.commit: Call = commit
        self.commit_direct: Call = commit_direct
        #: ``batch(verbs, direct)``: several actions as one foreign call (``None`` without the
        #: runtime's ``wmrFmi2Batch``)
        self.batch: Callable[..., Call] | None = batch if inst.raw_batch is not None else None
        #: ``None``: nothing to do (see the module); initialisation calls :meth:`run` instead
        self.read: Call | None = reader(getters_t) if getters_t else None
        #: the read of the connected and watched outputs alone (:attr:`read` if that is all)
        self.read_part: Call | None = (reader(part_t) if part_t != getters_t
                                       else self.read) if getters_t else None
        self.write: Call | None = write if setters_t else None
        self.step: Call = step
        self.keep: Call | None = keep if table.recorded_from(inst.name) else None
        #: completed ``fmi2DoStep`` calls
        self.steps_done: Callable[[], int] = steps_done

        # -- for the step loop in C (:mod:`.cloop`): the same state, shared between calls
        def set_steps(n: int) -> None:
            nonlocal steps
            steps = n

        def has_pending() -> bool:
            return pending is not None

        #: :meth:`batch` and its parts
        self.batch_parts: Callable[..., BatchParts] | None = (
            batch_parts if inst.raw_batch is not None else None)
        self.set_steps: Callable[[int], None] = set_steps
        self.has_pending: Callable[[], bool] = has_pending
        #: this instance's index in the table's stamps
        self.index = me
        #: per input type, the count at its last write (see ``written`` above)
        self.written = written
        #: per input type: (its sources' instance indices, their table positions, the table,
        #: is it the Real table, the values array, count)
        self.setter_sources = [(sorted(groups[s[6][7:]][2]), groups[s[6][7:]][1], s[1],
                                s[1] is real_c, s[5], s[4]) for s in setters_t]
        #: the copies of :meth:`commit` (destination, source, bytes)
        self.commit_copies = copies
        #: what :meth:`keep` copies: (Real table slice = held slice, Integer table slice,
        #: held slice of the integers)
        self.keep_slices = (rs, ints, held_ints)

    def run(self, action: str, t: float = 0.0) -> int:
        """Call ``read``, ``write`` or ``keep`` if there is anything to do (status 0 if not)."""
        call = getattr(self, action)
        return call(t) if call is not None else 0
