"""The step loop in C: the bound plan of a run as the flat structures of our FMI 2.0 runtime's
``wmrFmi2StepLoop`` (``fmi_runtime/wmr_master_loop.c``).

When every instance of a run is one of our FMI 2.0 FMUs loaded natively (its calls batched
through ``wmrFmi2PyBatch``, no observer wrapping them, none told about every point), the runner
(:meth:`~.runner.Master._step_loop`) "compiles" its plan once into these structures: per bound
action an op — a ``wmrFmi2Batch`` call (its up-to-8 variants, one per set of input types to set,
and where each input type's values come from), a commit of staged outputs, a keep — and per
point its ops. The C loop then runs the points exactly as the Python loop does (the same FMU
calls in the same order with the same values, the same stamps) and returns to Python for what
only Python does: the stop time, a failure (the bookkeeping is :class:`~.signals.BatchParts`'
``after_failure``, shared with the Python loop), a staged read whose get failed, the stop
request, a full rows buffer, a watched value beyond its bound (``Observer.watch_limit``).
Stamps, written counts, steps and pending flags are copied between the Python objects and the C
arrays around every call, so that everything after the loop (``steps_done()``, ``meta.json``)
sees them as the Python loop leaves them. Rows go to the recorder, and to samplers that take
them late (``Observer.late_samples``: a sweep's in-memory recorder), when the loop returns.

``WMR_FMU_STEP_LOOP=python`` forces the Python loop.
"""

from __future__ import annotations

import ctypes
import os
from collections.abc import Sequence
from typing import Any

from .signals import BatchParts, InstanceCalls, SignalTable

#: the binary's entry point
LOOP_FUNCTION = "wmrFmi2StepLoop"
#: the environment switch (``python``: the Python loop)
ENV_SWITCH = "WMR_FMU_STEP_LOOP"

OP_BATCH, OP_COMMIT, OP_COMMIT_DIRECT, OP_KEEP = 0, 1, 2, 3
STOP_TICK, PYTHON, FAILED, STOPPED, ROWS, ERROR, YIELD, ABI, WATCH = 1, 2, 3, 4, 5, 6, 7, 8, 9
#: ``WMR_LOOP_ABI`` of the C file: the layout of :class:`_Loop` and the codes
LOOP_ABI = 2

_i64 = ctypes.c_int64
_ptr = ctypes.c_void_p
#: values (rows × their width) kept in C before the rows go to the recorder: what the recorder
#: hands its writer process at a time (``recorder.WRITER_SEND_VALUES``), so that the rows reach
#: the writer while the run steps, not in one batch it formats after the run
ROWS_VALUES = 2048
#: points between two returns to tell a progress display (``Observer.coarse_steps``)
YIELD_EVERY = 50
_EXACT = 2 ** 53


class _Setter(ctypes.Structure):
    _fields_ = [("n_sources", _i64), ("sources", _ptr), ("written", _i64), ("is_real", _i64),
                ("table", _ptr), ("positions", _ptr), ("count", _i64), ("values", _ptr)]


class _Variant(ctypes.Structure):
    _fields_ = [("calls", _ptr), ("n", _i64)]


class _Copy(ctypes.Structure):
    _fields_ = [("dst", _ptr), ("src", _ptr), ("size", _i64)]


class _Op(ctypes.Structure):
    _fields_ = [("kind", _i64), ("instance", _i64), ("component", _ptr), ("batch", _ptr),
                ("h", ctypes.c_double), ("reads", _i64), ("steps", _i64), ("n_setters", _i64),
                ("setters", _ptr), ("variants", _ptr), ("failed", _ptr), ("n_copies", _i64),
                ("copies", _ptr), ("held_real", _ptr), ("table_real", _ptr), ("n_real", _i64),
                ("held_int", _ptr), ("table_int", _ptr), ("n_int", _i64)]


class _Point(ctypes.Structure):
    _fields_ = [("offset", _i64), ("record", _i64), ("gather", _ptr), ("n_gather", _i64),
                ("advance", _ptr), ("n_advance", _i64)]


class _Loop(ctypes.Structure):
    _fields_ = [("abi", _i64), ("size", _i64), ("start", _i64), ("stop", _i64),
                ("length", _i64), ("num", _i64), ("den", _i64),
                ("n_points", _i64), ("points", _ptr), ("first_gather", _ptr), ("n_first", _i64),
                ("ops", _ptr), ("n_instances", _i64), ("stamps", _ptr), ("written", _ptr),
                ("steps", _ptr), ("pending", _ptr), ("held", _ptr), ("n_recorded", _i64),
                ("recorded", _ptr), ("rows", _ptr), ("rows_capacity", _i64), ("rows_n", _i64),
                ("stop_request", ctypes.py_object), ("yield_every", _i64),
                ("since_yield", _i64), ("base", _i64), ("p", _i64), ("phase", _i64),
                ("a", _i64), ("ticks", _i64), ("last_good", _i64), ("status", _i64),
                ("mask", _i64), ("failed", _i64), ("t", ctypes.c_double),
                ("watch_table", _ptr), ("watch_pos", _ptr), ("watch_bound", _ptr),
                ("n_watch", _i64)]


def _addr(obj: Any) -> int:
    return ctypes.addressof(obj)


def _int64s(values: Sequence[int]) -> Any:
    return (_i64 * max(len(values), 1))(*values)


def loop_function(calls: Sequence[Any]) -> Any:
    """The C loop of the first instance's binary as a ctypes function that keeps the GIL, or
    ``None``: the Python loop is forced (:data:`ENV_SWITCH`) or some instance is not one of
    ours, FMI 2.0, loaded natively with ``wmrFmi2PyBatch`` and unwrapped."""
    if os.environ.get(ENV_SWITCH, "").strip().lower() == "python" or not calls:
        return None
    for c in calls:
        if (not isinstance(c, InstanceCalls) or c.batch_parts is None
                or c.inst.bind_batch is None):
            return None
    entry = getattr(calls[0].inst.slave.dll, LOOP_FUNCTION, None)
    if entry is None:  # an older runtime binary
        return None
    return ctypes.PYFUNCTYPE(ctypes.c_int, ctypes.c_void_p)(ctypes.cast(entry, _ptr).value)


def exact_times(start: int, stop: int, num: int, den: int) -> bool:
    """Whether ``(ticks * num) / den`` of every tick in ``[start, stop]`` is the same in C
    (int64 product, double division) as with Python's ints: both exact in a double."""
    return 0 < den < _EXACT and num > 0 and max(abs(start), abs(stop)) * num < _EXACT


class CompiledLoop:
    """A run's plan as ``wmrFmi2StepLoop`` structures (see the module).

    ``points``: per point of the period ``(offset, record, gather, advance)`` with the bound
    groups of :meth:`~.runner.Master._groups` (``(kind, instance, verbs)``); ``first``: the
    gather of the start point; ``yield_every``: return every so many points (0: never);
    ``watches``: ``(table position, bound)`` of Reals checked after every point (beyond the
    bound or NaN: it returns there, :data:`WATCH`)."""

    def __init__(self, function: Any, calls: Sequence[InstanceCalls], table: SignalTable,
                 points: Sequence[tuple[int, bool, list[Any], list[Any]]], first: list[Any],
                 direct: set[int], steps: Sequence[float], length: int, start: int, stop: int,
                 num: int, den: int, stop_request: Any, yield_every: int = 0,
                 watches: Sequence[tuple[int, float]] = ()) -> None:
        self.function = function
        self.calls = calls
        self.table = table
        self._keep: list[Any] = []  # everything the structures point into
        self._ops: list[_Op] = []
        #: per op: (instance, the Python call of its action, its BatchParts or None)
        self.actions: list[tuple[int, Any, BatchParts | None]] = []
        self._cache: dict[tuple[str, int, tuple[str, ...]], int] = {}
        self._written_at: list[int] = []  # per instance, where its written counts start
        offset = 0
        for c in calls:
            self._written_at.append(offset)
            offset += len(c.written)
        self._steps = steps
        self._direct = direct
        lists: list[tuple[int, int, Any, Any]] = []
        self.point_ops: list[tuple[list[int], list[int]]] = []
        for off, record, gather, advance in points:
            g = [self._op(*grp) for grp in gather]
            a = [self._op(*grp) for grp in advance]
            self.point_ops.append((g, a))
            lists.append((off, int(record), _int64s(g), _int64s(a)))
        self.first_ops = [self._op(*grp) for grp in first]
        ops = (_Op * len(self._ops))(*self._ops)
        pts = (_Point * len(lists))()
        for k, (off, record, g, a) in enumerate(lists):
            pts[k] = _Point(off, record, _addr(g), len(self.point_ops[k][0]), _addr(a),
                            len(self.point_ops[k][1]))
            self._keep += [g, a]
        first_arr = _int64s(self.first_ops)
        n = len(calls)
        self.stamps = (_i64 * (n + 1))()
        self.written = (_i64 * max(offset, 1))()
        self.steps_c = (_i64 * n)()
        self.pending = (_i64 * n)()
        self.width = len(table.rec_index) + 1
        capacity = max(16, ROWS_VALUES // self.width)
        self.rows = (ctypes.c_double * (capacity * self.width))()
        rec = _int64s(table.rec_index)
        self._keep += [ops, pts, first_arr, rec]
        self.state = _Loop(abi=LOOP_ABI, size=ctypes.sizeof(_Loop), start=start, stop=stop,
                           length=length, num=num, den=den,
                           n_points=len(lists), points=_addr(pts), first_gather=_addr(first_arr),
                           n_first=len(self.first_ops), ops=_addr(ops), n_instances=n,
                           stamps=_addr(self.stamps), written=_addr(self.written),
                           steps=_addr(self.steps_c), pending=_addr(self.pending),
                           held=_addr(table.held), n_recorded=len(table.rec_index),
                           recorded=_addr(rec), rows=_addr(self.rows),
                           rows_capacity=capacity, rows_n=0, stop_request=stop_request,
                           yield_every=yield_every, since_yield=0,
                           base=start, p=0, phase=0, a=0, last_good=start)
        # watched Reals of the table, (position, bound): checked after every point
        watch_pos = _int64s([pos for pos, _ in watches])
        watch_bound = (ctypes.c_double * max(len(watches), 1))(*[b for _, b in watches])
        self._keep += [watch_pos, watch_bound]
        self.state.watch_table = _addr(table.real_c)
        self.state.watch_pos, self.state.watch_bound = _addr(watch_pos), _addr(watch_bound)
        self.state.n_watch = len(watches)
        self._state_ref = ctypes.addressof(self.state)

    # -- the ops ----------------------------------------------------------------------------

    def _op(self, kind: str, i: int, verbs: Sequence[str]) -> int:
        key = (kind, i, tuple(verbs))
        found = self._cache.get(key)
        if found is None:
            found = self._cache[key] = len(self._ops)
            self._ops.append(self._make(kind, i, list(verbs)))
        return found

    def _make(self, kind: str, i: int, verbs: list[str]) -> _Op:
        c = self.calls[i]
        op = _Op(instance=c.index)  # (the table's order: stamps, steps, pending)
        if kind in ("commit", "commit_direct"):
            op.kind = OP_COMMIT if kind == "commit" else OP_COMMIT_DIRECT
            copies = (_Copy * max(len(c.commit_copies), 1))()
            if kind == "commit":
                for k, (view, buf, size) in enumerate(c.commit_copies):
                    copies[k] = _Copy(_addr(view), _addr(buf), size)
                op.n_copies = len(c.commit_copies)
            op.copies = _addr(copies)
            self._keep.append(copies)
            self.actions.append((i, getattr(c, kind), None))
            return op
        if verbs == ["keep"]:
            rs, ints, held_ints = c.keep_slices
            d, n = ctypes.sizeof(ctypes.c_double), ctypes.sizeof(ctypes.c_int)
            table = self.table
            op.kind = OP_KEEP
            op.held_real = _addr(table.held) + rs.start * d
            op.table_real = _addr(table.real_c) + rs.start * d
            op.n_real = rs.stop - rs.start
            op.held_int = _addr(table.held) + held_ints.start * d
            op.table_int = _addr(table.int_c) + ints.start * n
            op.n_int = ints.stop - ints.start
            self.actions.append((i, c.keep, None))
            return op
        # a batch, or a single read/read_part/write/step as a batch of its calls alone
        assert c.batch_parts is not None
        parts = c.batch_parts(verbs, i in self._direct)  # (made once per group)
        op.kind = OP_BATCH
        op.component = c.inst.component
        dll = c.inst.slave.dll
        op.batch = ctypes.cast(dll.wmrFmi2Batch, _ptr).value
        op.h = self._steps[i]
        op.reads, op.steps = int(parts.reads), int(parts.steps)
        op.n_setters = parts.setters
        setters = (_Setter * max(parts.setters, 1))()
        for g in range(parts.setters):
            sources, positions, src_table, is_real, values, count = c.setter_sources[g]
            s_arr, p_arr = _int64s(sources), _int64s(positions)
            self._keep += [s_arr, p_arr]
            setters[g] = _Setter(len(sources), _addr(s_arr), self._written_at[i] + g,
                                 int(is_real), _addr(src_table), _addr(p_arr), count,
                                 _addr(values))
        variants = (_Variant * (1 << parts.setters))()
        for mask in range(1 << parts.setters):
            n = parts.variant(mask)[1]
            variants[mask] = _Variant(_addr(parts.arrays[mask]), n)
        op.setters, op.variants = _addr(setters), _addr(variants)
        op.failed = _addr(parts.failed_at)
        self._keep += [setters, variants]
        self.actions.append((i, parts.run, parts))
        return op

    # -- running ----------------------------------------------------------------------------

    def _sync_in(self) -> None:
        stamps = self.table.stamps
        self.stamps[:len(stamps)] = stamps
        for c, at in zip(self.calls, self._written_at, strict=True):
            w = c.written
            if w:
                self.written[at:at + len(w)] = w
        for c in self.calls:
            self.steps_c[c.index] = c.steps_done()
            self.pending[c.index] = int(c.has_pending())

    def _sync_out(self) -> None:
        self.table.stamps[:] = self.stamps[:len(self.table.stamps)]
        for c, at in zip(self.calls, self._written_at, strict=True):
            w = c.written
            if w:
                w[:] = self.written[at:at + len(w)]
        for c in self.calls:
            c.set_steps(self.steps_c[c.index])

    def run(self, append: Any) -> int:
        """Run from where the loop is until it returns (see the module); the rows recorded
        on the way handed to ``append`` (if any). Returns the ``LOOP_`` code."""
        self._sync_in()
        try:
            code = self.function(self._state_ref)
        finally:
            self._sync_out()
            state = self.state
            n = state.rows_n
            if n:
                state.rows_n = 0
                if append is not None:
                    w = self.width
                    values = self.rows[:n * w]
                    for k in range(0, n * w, w):
                        append(tuple(values[k:k + w]))
        return int(code)

    def current(self) -> tuple[int, Any, BatchParts | None]:
        """The action the loop returned at: (instance, its Python call, its batch parts)."""
        s = self.state
        if s.phase == 0:
            ops = self.first_ops if s.ticks == s.start else self.point_ops[s.p][0]
        else:
            ops = self.point_ops[s.p][1]
        return self.actions[ops[s.a]]
