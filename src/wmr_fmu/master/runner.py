"""The runner: the life of a run, from instantiation to ``meta.json``.

1. **instantiate** every instance (logging on; :meth:`~.observers.Observer.wrap_call` wraps its
   hot-path functions), build the :class:`~.signals.SignalTable` and each instance's prepared
   calls (:class:`~.signals.InstanceCalls`);
2. **initialise** — set up the experiment, set parameters, enter initialisation mode, propagate
   initial outputs through the connection graph in dependency order (only direct feed-through
   matters), exit initialisation mode in the same order and read the outputs again;
3. **step** — the coupling scheme (:mod:`.coupling`) gives the actions of every communication
   point of one period of the time base's pattern (:mod:`.timebase`); the runner binds them to
   the prepared calls once, and its hot loop (:meth:`Master._step_loop`) only dispatches them,
   records a row at output points and tells the observers — in C (:mod:`.cloop`, the FMI 2.0
   runtime's ``wmrFmi2StepLoop``) when every instance is one of our FMUs loaded natively and no
   observer needs every point, with the same calls, values and rows;
4. **end** — every healthy instance terminated and freed, ``result.csv`` moved into place,
   ``meta.json`` written (:mod:`.record`).

On any status other than OK/Warning the run stops at once: the instance is never called again
(if Error/Fatal; after Error it is freed, after Fatal not even that), the rows recorded up to the
last good communication point are written, every healthy instance is terminated and freed,
``meta.json`` says what happened, and :class:`SimulationFailedError` is raised.

A :class:`~wmr_fmu.stop.StopRequest` (``stop=``; Ctrl-C and SIGTERM in ``wmr-fmu run``; an
observer) is polled after every communication point: once set, the run stops there the same way
(rows up to that point, every instance terminated and freed, ``meta.json`` with status
``interrupted``, or ``stopped`` with the observer's reason) and
:class:`~wmr_fmu.stop.Interrupted` (or :class:`~wmr_fmu.stop.RunStoppedError`) is raised.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterable
from contextlib import ExitStack
from dataclasses import replace
from pathlib import Path
from typing import Any

from ..errors import WmrFmuError, one_line
from ..outdir import OutputError, run_folder
from ..stop import Interrupted, RunStoppedError, StopRequest
from .checks import FmuResolver, LoadedSystem, load_system
from .cloop import (
    ABI,
    FAILED,
    PYTHON,
    ROWS,
    STOP_TICK,
    STOPPED,
    WATCH,
    YIELD,
    YIELD_EVERY,
    CompiledLoop,
    exact_times,
    loop_function,
)
from .coupling import KEEP, READ, STEP, WRITE, PointActions
from .fmu import WARNING, FmuInstance, status_name
from .graph import Edge
from .observers import Observer, ProgressBar, overrides, wrapper_for
from .pool import InstancePool
from .record import RunResult, kept_text, message_line, run_meta
from .recorder import CsvRecorder, write_json_atomic
from .signals import Call, InstanceCalls, SignalTable


class SimulationFailedError(WmrFmuError):
    """An FMU reported Discard/Error/Fatal; results up to the last good point were written."""

    def __init__(self, message: str, meta: dict[str, Any]) -> None:
        super().__init__(message)
        self.meta = meta


def recorded_columns(system: LoadedSystem) -> tuple[list[str], list[int]]:
    """Column names and the indices of the integer-valued ones."""
    columns = [f"{p.instance}.{p.var.name}" for p in system.recorded]
    return columns, [k for k, p in enumerate(system.recorded) if p.var.type != "Real"]


BoundActions = tuple[tuple[Call, int], ...]

#: a read of the connected and watched outputs alone (the recorded-only ones are not used before
#: the instance's next read), and a step whose instance's next read is one (see
#: :meth:`Master._partial_reads`); to every analysis of the plan they are a READ and a STEP
READ_PART, STEP_PART = "read_part", "step_part"
_BASE = {READ_PART: READ, STEP_PART: STEP}
_VERBS = {READ: "read", READ_PART: "read_part", WRITE: "write", STEP: "step", STEP_PART: "step",
          KEEP: "keep"}


def _base(actions: Iterable[tuple[str, int]]) -> list[tuple[str, int]]:
    return [(_BASE.get(v, v), i) for v, i in actions]


class Master:
    """Runs a :class:`~.checks.LoadedSystem`. Use :func:`run_scenario` unless you need the parts.

    ``out_dir`` ``None``: no files (no ``result.csv``, no ``meta.json``, no folder lock); an
    observer such as :class:`~.recorder.MemoryRecorder` keeps what is needed.
    """

    def __init__(self, system: LoadedSystem, out_dir: Path | None, progress: bool = True,
                 observers: Iterable[Observer] = (), chunk_rows: int | None = None,
                 stop: StopRequest | None = None, lean: bool = True,
                 instance_pool: InstancePool | None = None) -> None:
        """``lean=False`` reads every output, sets every input at every point and makes one
        foreign call per FMI function, as before issue 14 (the benchmarks' "before"; the
        results are the same). ``instance_pool``: instances taken from it and given back at
        the end, reset for the next run (:mod:`.pool`; a sweep worker's)."""
        assert system.scheme is not None
        self.instance_pool = instance_pool
        self.lean = lean
        self.system = system
        self.scenario = system.scenario
        self.scheme = system.scheme
        self.out_dir = out_dir
        #: polled after every communication point (see :mod:`wmr_fmu.stop`)
        self.stop = stop if stop is not None else StopRequest()
        self.observers: list[Observer] = [*observers, *([ProgressBar()] if progress else [])]
        #: one ``wmrFmi2Batch`` call for an instance's calls in a row, where the FMU's runtime
        #: has it (ours) and no observer wraps the separate functions
        #: instances whose outputs are got with their step (:meth:`_stageable`)
        self._staged: set[int] = set()
        #: staged instances whose stage gets their outputs straight into the table
        #: (:meth:`_direct_stages`)
        self._direct: set[int] = set()
        self._batch_cache: dict[Any, list[list[tuple[str, int]]]] = {}
        self.batching = lean and all(o.wraps_batches for o in self.observers
                                     if overrides(o, "wrap_call"))
        self.chunk_rows = chunk_rows
        self.tb = self.scenario.time_base
        self.columns, self.integer_columns = recorded_columns(system)
        self.instances: dict[str, FmuInstance] = {}
        self.calls: dict[str, InstanceCalls] = {}
        self.table: SignalTable | None = None
        self.failure: dict[str, Any] | None = None
        self.last_good_ticks = self.tb.start_ticks
        self.phase = "load"
        self.step_wall: float | None = None
        #: the run's ``result.csv`` recorder while it runs (a watchdog thread writes it out)
        self.recorder: CsvRecorder | None = None
        #: which step loop ran: ``"c"`` (:mod:`.cloop`) or ``"python"`` (``None``: none yet)
        self.step_loop: str | None = None

    # -- failures -------------------------------------------------------------------------------

    def _fail(self, inst: FmuInstance, function: str, status: int, ticks: int) -> None:
        inst.mark_failed(status)
        self.failure = {"instance": inst.name, "function": function,
                        "status": status_name(status), "time": self.tb.seconds(ticks),
                        "message": inst.last_error_message or "", "phase": self.phase}

    def _ok(self, inst: FmuInstance, function: str, status: int) -> bool:
        """During set-up: ``True`` if ``status`` is OK/Warning, else the failure is noted."""
        if status > WARNING:
            self._fail(inst, function, status, self.tb.start_ticks)
            return False
        return True

    # -- instantiate and initialise -------------------------------------------------------------

    def _instantiate(self) -> None:
        self.phase = "instantiate"
        wrap = wrapper_for(self.observers)
        fmi3 = any(f.fmi_version == 3 for f in self.system.instance_fmu.values())
        if fmi3:  # FMI 3.0 instances (imported only when needed: fmpy.fmi3)
            from .fmu3 import calls_for, instance_for
        pool = self.instance_pool if not fmi3 else None  # (warm instances: FMI 2.0, ours)
        for name, spec in self.scenario.instances.items():
            if pool is not None:
                inst = pool.acquire(name, self.system.instance_fmu[name], wrap, self.batching)
                self.instances[name] = inst
                continue
            inst = (instance_for(name, self.system.instance_fmu[name], wrap=wrap,
                                 solver_steps=spec.solver_steps or 1) if fmi3
                    else FmuInstance(name, self.system.instance_fmu[name], wrap=wrap))
            self.instances[name] = inst
            inst.instantiate(batching=self.batching)
        names = list(self.scenario.instances)
        # only the outputs somebody uses are read: connected, recorded, watched by an observer
        used = ({(e.source_instance, e.source_var) for e in self.system.edges}
                | {w for o in self.observers for w in o.watched_outputs()}) if self.lean else None
        self.table = SignalTable(names, {n: self.system.instance_fmu[n].outputs() for n in names},
                                 self.system.recorded, used)
        incoming: dict[str, list[Edge]] = {n: [] for n in names}
        for e in self.system.edges:
            incoming[e.target_instance].append(e)
        for name, inst in self.instances.items():
            self.calls[name] = (calls_for if fmi3 else InstanceCalls)(
                inst, self.table, incoming[name], float(self.scenario.instances[name].step),
                every_write=not self.lean)

    def _initialize(self) -> bool:
        start, stop = self.tb.seconds(self.tb.start_ticks), self.tb.seconds(self.tb.stop_ticks)
        self._instantiate()
        self.phase = "initialize"
        for name, inst in self.instances.items():
            if not self._ok(inst, f"{inst.prefix}SetupExperiment",
                            inst.raw_setup(inst.component, 0, 0.0, start, 1, stop)):
                return False
            status, pname = inst.set_values(self.system.parameters[name])
            if not self._ok(inst, f"setting parameter '{pname}'", status):
                return False
            if not self._ok(inst, f"{inst.prefix}EnterInitializationMode",
                            inst.raw_enter_init(inst.component)):
                return False
            inst.initialized = True

        def moved(c: InstanceCalls, *actions: str) -> bool:
            return all(self._ok(c.inst, c.failed, c.run(a)) for a in actions)

        # read every output once, then propagate in dependency order (in initialisation mode)
        if not all(moved(c, "read") for c in self.calls.values()):
            return False
        for group in self.system.init_groups:
            for _ in range(len(group)):
                if not all(moved(self.calls[n], "write", "read") for n in group):
                    return False
        # leave initialisation mode in the same order, reading the outputs again
        for group in self.system.init_groups:
            for name in group:
                c = self.calls[name]
                if not (moved(c, "write")
                        and self._ok(c.inst, f"{c.inst.prefix}ExitInitializationMode",
                                     c.inst.raw_exit_init(c.inst.component))
                        and moved(c, "read")):
                    return False
        for c in self.calls.values():
            c.run("keep")
        return True

    # -- the step loop --------------------------------------------------------------------------

    def _bind(self, actions: Iterable[tuple[str, int]]) -> BoundActions:
        """The prepared calls of ``actions``, leaving out those with nothing to do, with an
        instance's calls batched where the runtime allows it (:meth:`_batched`)."""
        calls = [self.calls[n] for n in self.scheme.names]
        bound: list[tuple[Call, int]] = []
        for kind, i, names in self._groups(actions):
            if kind != "batch":
                bound.append((getattr(calls[i], kind if kind != "single" else names[0]), i))
            else:
                batch = calls[i].batch
                assert batch is not None
                bound.append((batch(names, i in self._direct), i))
        return tuple(bound)

    def _groups(self, actions: Iterable[tuple[str, int]]) -> list[tuple[str, int, list[str]]]:
        """What :meth:`_bind` binds, as ``(kind, instance, verbs)``: kind ``commit`` or
        ``commit_direct`` (a staged read), ``single`` (one action: ``verbs[0]``) or ``batch``
        (``batch(verbs, direct)``)."""
        verbs = _VERBS
        out: list[tuple[str, int, list[str]]] = []
        staged, direct = self._staged, self._direct
        for group in self._batched(self._kept(actions)):
            verb, i = group[0]
            names = [verbs[v] for v, _ in group]
            for v, _ in group:
                if i in staged and v in (STEP, STEP_PART):  # its outputs right after the step
                    names.append("stage" if v == STEP else "stage_part")  # (see _stageable)
            if i in staged and _BASE.get(verb, verb) == READ:
                out.append(("commit_direct" if i in direct else "commit", i, names))
            elif len(names) == 1:
                out.append(("single", i, names))
            else:
                out.append(("batch", i, names))
        return out

    def _kept(self, actions: Iterable[tuple[str, int]]) -> list[tuple[str, int]]:
        """``actions`` without those that have nothing to do."""
        calls = [self.calls[n] for n in self.scheme.names]
        return [(verb, i) for verb, i in actions
                if getattr(calls[i], _VERBS[verb], None) is not None]

    def _executed(self, actions: Iterable[tuple[str, int]]) -> list[tuple[str, int]]:
        """``actions`` in the order they run once bound (batched groups moved, :meth:`_bind`),
        as READ, WRITE, STEP, KEEP."""
        return _base(a for group in self._batched(self._kept(actions)) for a in group)

    def _partial_reads(self, plan: list[Any]) -> list[Any]:
        """``plan`` with every read whose recorded-only outputs nobody uses made a
        :data:`READ_PART` (and the step before it, if any, a :data:`STEP_PART`): only a keep
        (a copy into the recorded values) uses them, so a read needs them when a keep of its
        instance comes before the instance's next read, over the period taken cyclically and
        at the stop time. Not while an observer reads the table (``Observer.reads_table``)."""
        if not self.lean or any(o.reads_table for o in self.observers
                                if overrides(o, "step_finished") or overrides(o, "run_finished")):
            return plan
        flat = [(k, part, pos, v, i) for k, p in enumerate(plan)
                for part, acts in (("g", p.actions.gather), ("a", p.actions.advance))
                for pos, (v, i) in enumerate(acts)]
        n = len(flat)
        full: set[int] = set()  # indices into flat of the reads that must stay full
        for x, (_, _, _, v, i) in enumerate(flat):
            if v != READ:
                continue
            for y in range(x + 1, x + n + 1):
                w, j = flat[y % n][3], flat[y % n][4]
                if j == i and w == KEEP:
                    full.add(x)
                    break
                if j == i and w == READ:
                    break
        for k, p in enumerate(plan):  # the stop time: a keep there before a read of its own
            seen: set[int] = set()
            for v, i in (*p.at_stop.gather, *p.at_stop.advance):
                if v == READ:
                    seen.add(i)
                elif v == KEEP and i not in seen:
                    before = [x for x, f in enumerate(flat) if f[4] == i and f[3] == READ]
                    earlier = [x for x in before if flat[x][0] < k] or before
                    if earlier:
                        full.add(earlier[-1])
        calls = [self.calls[name] for name in self.scheme.names]
        verbs = {x: READ_PART for x, f in enumerate(flat) if f[3] == READ and x not in full
                 and getattr(calls[f[4]], "read_part", None) not in (None, calls[f[4]].read)}
        for x, f in enumerate(flat):  # a step: as the next read of its instance
            if f[3] != STEP:
                continue
            for y in range(x + 1, x + n + 1):
                if flat[y % n][4] == f[4] and flat[y % n][3] == READ:
                    if y % n in verbs:
                        verbs[x] = STEP_PART
                    break
        out = []
        for k, p in enumerate(plan):
            acts = {"g": list(p.actions.gather), "a": list(p.actions.advance)}
            for x, f in enumerate(flat):
                if f[0] == k and x in verbs:
                    acts[f[1]][f[2]] = (verbs[x], f[4])
            out.append(replace(p, actions=PointActions(tuple(acts["g"]), tuple(acts["a"]))))
        return out

    def _direct_stages(self, plan: list[Any]) -> set[int]:
        """The staged instances whose stage may write straight into the table: between each
        of their steps and the read after it, in the order the bound actions run (cyclically,
        and at the stop time), no keep of theirs and no write of an instance they feed, and no
        observer that reads the table (the values would be there before their time)."""
        if any(o.reads_table for o in self.observers
               if overrides(o, "step_finished") or overrides(o, "run_finished")):
            return set()
        index = {name: k for k, name in enumerate(self.scheme.names)}
        feeds: dict[int, set[int]] = {k: set() for k in range(len(self.scheme.names))}
        for e in self.system.edges:
            feeds[index[e.source_instance]].add(index[e.target_instance])

        def conflict(w: str, m: int, i: int) -> bool:
            return (m == i and w == KEEP) or (w == WRITE and m in feeds[i])

        # an instance whose output an observer watches point by point (Observer.watch_limit)
        # keeps its outputs out of the table until their read, whatever reads_table says
        watched = {limit[0] for o in self.observers if (limit := o.watch_limit()) is not None}
        run = self._executed  # the order in which the actions run (batches moved)
        flat = [(k, v, i) for k, p in enumerate(plan)
                for v, i in (*run(p.actions.gather), *run(p.actions.advance))]
        at_stop = [(*run(p.at_stop.gather), *run(p.at_stop.advance)) for p in plan]
        n = len(flat)
        firsts = {next(x for x, f in enumerate(flat) if f[0] == k)
                  for k in {f[0] for f in flat}}  # where a point's actions begin
        direct = set()
        for i in self._staged:
            ok = self.scheme.names[i] not in watched
            for x, (_, v, j) in enumerate(flat):
                if j != i or v != STEP:
                    continue
                for y in range(x + 1, x + n + 1):
                    k, w, m = flat[y % n]
                    if y % n in firsts:
                        # the first action of point k: the stop time may fall there
                        for w2, m2 in at_stop[k]:
                            if m2 == i and w2 == READ:
                                break
                            ok = ok and not conflict(w2, m2, i)
                    if m == i and w == READ:
                        break
                    ok = ok and not conflict(w, m, i)
                    if not ok:
                        break
                if not ok:
                    break
            if ok:
                direct.add(i)
        return direct

    def _stageable(self, plan: list[Any]) -> set[int]:
        """Instances whose every step is followed by a read of them and nothing else on them
        (over the whole period, cyclically, and at the stop time): their outputs are got in
        the step's own ``wmrFmi2Batch`` into a staging buffer, and the read becomes a copy into
        the table at its usual place (:meth:`~.signals.InstanceCalls.commit`). The FMU sees
        the same calls (nothing happens to it in between); the table changes where it did."""
        if not self.batching or any(self.calls[n].batch is None for n in self.scheme.names):
            return set()
        verbs = _VERBS
        calls = [self.calls[n] for n in self.scheme.names]
        staged = set()
        for i, c in enumerate(calls):
            if c.read is None:
                continue
            seq = [_BASE.get(v, v) for p in plan for v, j in (*p.actions.gather, *p.actions.advance)
                   if j == i and v != KEEP and getattr(c, verbs[v]) is not None]
            n = len(seq)
            if STEP not in seq or any(
                    (v == STEP and seq[(k + 1) % n] != READ) or (v == READ and seq[k - 1] != STEP)
                    for k, v in enumerate(seq)):
                continue
            at_stop = [(v, part) for p in plan for part, acts in (("g", p.at_stop.gather),
                                                                 ("a", p.at_stop.advance))
                       for v, j in acts if j == i]
            if any(v == STEP or (v == READ and part != "g") for v, part in at_stop):
                continue
            staged.add(i)
        return staged

    def _batched(self, actions: list[tuple[str, int]]) -> list[list[tuple[str, int]]]:
        """``actions`` in groups executed in this order: one instance's reads, writes and steps
        come together as one ``wmrFmi2Batch`` call when moving them next to each other changes
        nothing — no action passed over depends on them. A read changes the instance's
        outputs in the signal table: it cannot pass a write of an instance it feeds or its own
        keep; a write takes its sources' entries: it cannot pass a read of one of them; a step
        touches only its FMU. A group keeps its members' order and runs at its last member's
        place or, failing that, at its first; the result is checked: any two actions whose
        order changed commute, or this list is not batched at all."""
        key = (tuple(actions), frozenset(self._staged))
        found = self._batch_cache.get(key)
        if found is None:  # (a period's points repeat a few patterns)
            found = self._batch_cache[key] = self._batch_groups(actions)
        return [list(group) for group in found]

    def _batch_groups(self, actions: list[tuple[str, int]]) -> list[list[tuple[str, int]]]:
        """:meth:`_batched`, not cached."""
        given, actions = actions, _base(actions)  # (READ_PART is a READ here, STEP_PART a STEP)
        sources: dict[int, set[int]] = {k: set() for k in range(len(self.scheme.names))}
        index = {n: k for k, n in enumerate(self.scheme.names)}
        for e in self.system.edges:
            sources[index[e.target_instance]].add(index[e.source_instance])
        if not self.batching or any(self.calls[n].batch is None for n in self.scheme.names):
            return [[a] for a in given]

        def conflicts(member: tuple[str, int], other: tuple[str, int]) -> bool:
            """Whether the two actions' order matters."""
            (verb, i), (o_verb, j) = member, other
            if i == j:  # one instance: its keep (a copy out of the table) passes its step/write
                return not ({verb, o_verb} <= {STEP, KEEP} or {verb, o_verb} <= {WRITE, KEEP})
            if verb == READ:
                return o_verb == WRITE and i in sources[j]
            if verb == WRITE:
                return o_verb == READ and j in sources[i]
            return False  # a step touches its own FMU only; a keep copies its own outputs

        def movable(members: list[int], anchor: int) -> bool:
            for m in members:
                lo, hi = (m + 1, anchor) if m < anchor else (anchor + 1, m)
                if any(conflicts(actions[m], actions[x]) for x in range(lo, hi)
                       if x not in members):
                    return False
            return True

        staged = self._staged
        batchable = (READ, WRITE, STEP)
        groups: dict[int, tuple[list[int], int]] = {}  # first member -> (members, anchor)
        open_group: dict[int, int] = {}  # instance -> first member of its open group
        for pos, (verb, i) in enumerate(actions):
            if verb not in batchable or (verb == READ and i in staged):  # a staged read: a copy
                continue
            first = open_group.get(i)
            if first is not None:
                members = [*groups[first][0], pos]
                anchor = next((a for a in (members[-1], members[0]) if movable(members, a)), None)
                if anchor is not None:
                    groups[first] = (members, anchor)
                    continue
            groups[pos] = ([pos], pos)
            open_group[i] = pos
        placed = {anchor for _, anchor in groups.values()}
        order: list[list[int]] = []
        for pos, action in enumerate(actions):
            if action[0] not in batchable or (action[0] == READ and action[1] in staged):
                order.append([pos])
            elif pos in placed:
                order.append(next(m for m, a in groups.values() if a == pos))
        # the guarantee: every two actions that changed order commute (else: no batching here)
        flat = [pos for group in order for pos in group]
        rank = {pos: k for k, pos in enumerate(flat)}
        for p in range(len(actions)):
            for q in range(p + 1, len(actions)):
                if rank[p] > rank[q] and (conflicts(actions[p], actions[q])
                                          or conflicts(actions[q], actions[p])):
                    return [[a] for a in given]
        return [[given[pos] for pos in group] for group in order]

    def _watches(self) -> list[tuple[int, float]] | None:
        """The observers' :meth:`~.observers.Observer.watch_limit` as ``(table position,
        bound)``, or ``None`` if one is not a Real of the table (the Python loop then)."""
        table = self.table
        assert table is not None
        watches = []
        for o in self.observers:
            limit = o.watch_limit()
            if limit is None:
                continue
            instance, output, bound = limit
            pos = table.position(instance, output)
            if pos is None:
                return None
            watches.append((pos, float(bound)))
        return watches

    def _compiled(self, plan: list[Any], length: int, yield_every: int,
                  watches: list[tuple[int, float]]) -> CompiledLoop | None:
        """The plan for the step loop in C (:mod:`.cloop`), or ``None`` where it does not
        apply: the Python loop then (``lean=False``, an observer wrapping calls, an FMI 3.0 or
        foreign instance, an older runtime binary, ``WMR_FMU_STEP_LOOP=python``, times not
        exact in int64/double)."""
        tb, table = self.tb, self.table
        assert table is not None
        if not (self.lean and self.batching):
            return None
        calls = [self.calls[n] for n in self.scheme.names]
        function = loop_function(calls)
        if function is None or not exact_times(tb.start_ticks, tb.stop_ticks, tb.tick_num,
                                               tb.tick_den):
            return None
        groups = [(p.offset, p.record, self._groups(p.actions.gather),
                   self._groups(p.actions.advance)) for p in plan]
        first = self._groups(a for a in plan[0].actions.gather if a[0] not in (READ, READ_PART))
        steps = [float(self.scenario.instances[n].step) for n in self.scheme.names]
        return CompiledLoop(function, calls, table, groups, first, self._direct, steps,  # type: ignore[arg-type]
                            length, tb.start_ticks, tb.stop_ticks, tb.tick_num, tb.tick_den,
                            self.stop, yield_every, watches)

    def _step_loop(self) -> bool:
        """Every communication point from the start to the stop time; ``False`` if it stopped
        early (a failure, noted in :attr:`failure`, or a stop request)."""
        tb, table = self.tb, self.table
        assert table is not None
        length, plan = self.scheme.plan([tb.step_ticks[n] for n in self.scheme.names],
                                        tb.output_ticks)
        plan = self._partial_reads(plan)
        self._staged = self._stageable(plan)
        self._direct = self._direct_stages(plan)
        points = [(p.offset, p.record, self._bind(p.actions.gather),
                   self._bind(p.actions.advance), p.at_stop) for p in plan]
        # at the start the outputs were read while initialising: gather only keeps them
        first_gather = self._bind(a for a in plan[0].actions.gather if a[0] not in (READ, READ_PART))
        calls = [self.calls[n] for n in self.scheme.names]
        start, stop = tb.start_ticks, tb.stop_ticks
        num, den = tb.tick_num, tb.tick_den
        held, recorded = table.held, table.recorded
        # the CSV recorder takes each row as a tuple; other observers get a reused numpy row
        append = self.recorder.append if self.recorder is not None else None
        samplers = tuple(o.sample for o in self.observers if overrides(o, "sample"))
        row: Any = None
        if samplers:
            import numpy as np

            row = np.empty(len(self.columns) + 1)
        finished = tuple(o.step_finished for o in self.observers
                         if overrides(o, "step_finished"))
        stop_request = self.stop

        def emit(t: float) -> None:
            values = (t, *recorded(held))
            if append is not None:
                append(values)
            if samplers:
                row[:] = values
                for sample in samplers:
                    sample(t, row)

        def fail(i: int, status: int, ticks: int, t: float, record: bool) -> bool:
            """Stop: note the failure; keep the row of this point (values known here)."""
            self._fail(calls[i].inst, calls[i].failed, status, ticks)
            if record:
                emit(t)
            return False

        def last_point(actions: PointActions, ticks: int, record: bool) -> bool:
            """The stop time: outputs gathered, nothing steps."""
            t = (ticks * num) / den
            for call, i in self._bind(actions.gather) + self._bind(actions.advance):
                st = call(t)
                if st > 1:
                    return fail(i, st, ticks, t, record)
            if record:
                emit(t)
            for f in finished:
                f(t)
            if stop_request.with_reason:  # an observer's verdict on the last point
                self.last_good_ticks = ticks
                return False
            return True

        to_recorder = append

        def deliver(values: tuple[float, ...]) -> None:
            """A row the C loop recorded, to the recorder and the (late) samplers."""
            if to_recorder is not None:
                to_recorder(values)
            row[:] = values
            for sample in samplers:
                sample(values[0], row)

        self.phase = "step"
        # the step loop in C where it applies: no observer told about every point (a progress
        # display is told every YIELD_EVERY points; an observer's per-point verdict is a watched
        # value the C loop checks, Observer.watch_limit) and no sampler that needs its row
        # before the next point (an in-memory recorder takes them late, Observer.late_samples)
        coarse = all(o.coarse_steps for o in self.observers if overrides(o, "step_finished"))
        late = all(o.late_samples for o in self.observers if overrides(o, "sample"))
        watches = self._watches()
        loop = self._compiled(plan, length, YIELD_EVERY if finished else 0, watches) if (
            coarse and late and watches is not None) else None
        rows_to = deliver if samplers else append
        code = loop.run(rows_to) if loop is not None else ABI  # (ABI: a binary of another layout)
        self.step_loop = "c" if code != ABI else "python"
        if loop is not None and code != ABI:
            state = loop.state
            while True:
                self.last_good_ticks = state.last_good
                if code == STOP_TICK:
                    ticks, (_, record, _, _, at_stop) = state.ticks, points[state.p]
                    return ticks > stop or last_point(at_stop, ticks, record)
                if code == STOPPED:  # point t done, its row written: stop here
                    return False
                if code in (YIELD, WATCH):  # (the last point's t)
                    for f in finished:
                        f(state.t)
                    if stop_request.requested:
                        return False
                if code in (PYTHON, FAILED):
                    i, call, parts = loop.current()
                    st = (call(state.t) if code == PYTHON or parts is None
                          else parts.after_failure(state.mask, state.status, state.failed))
                    if st > 1:
                        return fail(i, st, state.ticks, state.t, points[state.p][1])
                    state.a += 1  # go on after it
                elif code not in (ROWS, YIELD, WATCH):
                    raise WmrFmuError(f"the step loop in C returned {code} (unknown)")
                code = loop.run(rows_to)
        base = start
        while True:
            for offset, record, gather, advance, at_stop in points:
                ticks = base + offset
                if ticks >= stop:
                    return ticks > stop or last_point(at_stop, ticks, record)
                t = (ticks * num) / den
                for call, i in (gather if ticks != start else first_gather):
                    st = call(t)
                    if st > 1:
                        return fail(i, st, ticks, t, record)
                self.last_good_ticks = ticks
                for call, i in advance:
                    st = call(t)
                    if st > 1:
                        return fail(i, st, ticks, t, record)
                if record:
                    emit(t)
                for f in finished:
                    f(t)
                if stop_request.requested:  # point t done, its row written: stop here
                    return False
            base += length

    # -- the whole run --------------------------------------------------------------------------

    def run(self) -> RunResult:
        # the output folder is checked (a folder, writable) and locked for the whole run
        # (wmr_fmu.outdir): a second run into it is refused instead of silently overwriting
        with ExitStack() as stack:
            if self.out_dir is not None:
                try:
                    stack.enter_context(run_folder(self.out_dir))
                except BaseException:
                    self.system.cleanup()
                    raise
            return self._run()

    def _run(self) -> RunResult:
        tb, out, stop = self.tb, self.out_dir, self.stop
        csv_path = out / "result.csv" if out is not None else None
        meta_path = out / "meta.json" if out is not None else None
        wall0 = time.perf_counter()
        recorder: CsvRecorder | None = None
        ok = False
        error: BaseException | None = None
        started: list[Observer] = []
        polling = stop.polling()
        polling.__enter__()  # FMU code may run from here on: a signal only requests a stop
        try:
            for o in self.observers:
                o.run_started(self)
                started.append(o)
            if not stop.requested:  # (requested before the run started: nothing to do)
                ok = self._initialize()
                if ok:
                    for o in self.observers:
                        o.initialized(self)
                if csv_path is not None:
                    recorder = CsvRecorder(csv_path, self.columns,
                                           integer_columns=self.integer_columns,
                                           **({"chunk_rows": self.chunk_rows}
                                              if self.chunk_rows else {}))
                    self.recorder = recorder
            ok = ok and not stop.requested  # requested while initialising: no step is taken
            if ok:
                step_wall0 = time.perf_counter()
                ok = self._step_loop()
                self.step_wall = time.perf_counter() - step_wall0
                if ok:
                    self.last_good_ticks = tb.stop_ticks
        except BaseException as exc:  # KeyboardInterrupt too: still write what we have
            error = exc
            ok = False
        finally:
            with stop.shielded():  # nothing interrupts the clean-up
                polling.__exit__(None, None, None)
                self.phase = "terminate" if ok else self.phase
                pool = self.instance_pool
                for inst in self.instances.values():
                    if pool is not None:  # reset and kept, or released (never raises)
                        pool.give_back(inst, self.batching)
                        continue
                    with contextlib.suppress(Exception):  # release never raises; best effort
                        inst.release()
                wall = time.perf_counter() - wall0
                if recorder is not None:
                    try:
                        recorder.finish()
                    except OutputError as exc:  # temporary file removed; reported below
                        error = exc if error is None else error
                        ok = False
                self.system.cleanup()
                # a stop request ends the run as interrupted (or stopped) whatever it broke on
                # the way (a forced one lands inside an FMU call, which then returns Fatal)
                interrupted = stop.requested and not ok
                meta = run_meta(self, ok, wall, recorder, error, interrupted)
                meta_error: OutputError | None = None
                try:
                    if meta_path is not None:
                        write_json_atomic(meta_path, meta)
                except OutputError as exc:  # its temporary file is removed too
                    if error is None and ok:
                        raise
                    meta_error = exc
                finally:
                    for o in started:
                        o.run_finished(self)
        return self._outcome(ok, error, interrupted, meta, meta_error)

    def _outcome(self, ok: bool, error: BaseException | None, interrupted: bool,
                 meta: dict[str, Any], meta_error: OutputError | None) -> RunResult:
        """The result, or the exception the run ends with."""
        sc, tb, out, stop = self.scenario, self.tb, self.out_dir, self.stop
        meta_note = "meta.json written" if meta_error is None else f"and {meta_error}"
        if interrupted and stop.with_reason:
            assert stop.reason is not None and stop.by is not None
            raise RunStoppedError(one_line(f"{sc.path}: stopped by the {stop.by}: {stop.reason} "
                                      f"({kept_text(self, meta)})"), stop.reason, stop.by, meta)
        if interrupted:
            raise Interrupted(stop.signum, kept_text(self, meta), meta) from None
        until = tb.seconds(self.last_good_ticks)
        if isinstance(error, OutputError):
            raise OutputError(f"{error} (the run got to t = {until:g} s; no rows kept, the "
                              f"temporary file removed; {meta_note})") from None
        if error is not None:
            raise error
        if not ok:
            f = self.failure or {}
            raise SimulationFailedError(
                one_line(f"{sc.path}: instance '{f.get('instance')}' returned {f.get('status')} "
                         f"from {f.get('function')} at t = {f.get('time'):g} s"
                         + (f": {message_line(f['message'])}" if f.get("message") else "")
                         + f" (results up to t = {until:g} s in "
                         + (f"{out}" if out is not None else "memory")
                         + ("" if meta_error is None else f"; {meta_note}") + ")"),
                meta)
        return RunResult(out, out / "result.csv" if out is not None else None,
                         out / "meta.json" if out is not None else None, meta, self.columns)


def run_scenario(scenario: Any, out_dir: Path | str | None, *,
                 resolve_fmu: FmuResolver | None = None, progress: bool = True,
                 stop: StopRequest | None = None,
                 observers: Iterable[Observer] = ()) -> RunResult:
    """Load, check, initialise, run and record a scenario; write ``result.csv`` and ``meta.json``.

    Raises :class:`~wmr_fmu.errors.WmrFmuError` for bad input (nothing is run),
    :class:`SimulationFailedError` when an FMU fails, :class:`~wmr_fmu.stop.Interrupted` when
    ``stop`` was requested and :class:`~wmr_fmu.stop.RunStoppedError` when an observer stopped the run
    (partial results and meta are written in every case).
    """
    system = load_system(scenario, resolve_fmu)
    try:
        master = Master(system, Path(out_dir) if out_dir is not None else None,
                        progress=progress, stop=stop, observers=observers)
    except BaseException:
        system.cleanup()
        raise
    return master.run()

