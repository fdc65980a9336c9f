"""What a coupling scheme is: at each communication point, the FMI actions in their order.

A scheme answers one question — *at a communication point where these instances are due, what
is done to each of them, in which order?* — with a :class:`PointActions`: two lists of actions,

* ``gather`` — collect the outputs at t of the instances whose step ended at t (at the start
  time these were read while initialising, so the runner skips the reads there);
* ``advance`` — everything else: set inputs, read outputs that depend on them, step.

An action is ``(verb, instance index)`` with the verbs :data:`READ` (get the outputs into the
signal table), :data:`WRITE` (set the inputs from the signal table), :data:`STEP` (``fmi2DoStep``
from t over the instance's step) and :data:`KEEP` (copy the instance's outputs into the values
recorded at the next output point). The runner (:mod:`..runner`) binds each action to a
prepared FMI call once per run; its hot loop only dispatches them. At the stop time nothing
steps: :meth:`CouplingScheme.point` is asked with ``last=True``.

A scheme subclass sets :attr:`CouplingScheme.mode` (its name in ``meta.json``), chooses its
:attr:`~CouplingScheme.order` (``__init__``) and implements :meth:`~CouplingScheme.point`.
:meth:`CouplingScheme.plan` turns that into the plan of one period of the time base's pattern.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import ClassVar

from ..graph import Edge, connected_feedthrough, has_feedthrough
from ..timebase import build_pattern

READ, WRITE, STEP, KEEP = "read", "write", "step", "keep"

Action = tuple[str, int]


@dataclass(frozen=True)
class PointActions:
    gather: tuple[Action, ...]
    advance: tuple[Action, ...]


@dataclass(frozen=True)
class PlannedPoint:
    """One communication point of the repeating pattern."""

    offset: int  # ticks from the start of the period
    record: bool  # an output point: a row is recorded after it
    actions: PointActions
    #: the same point when it is the stop time (nothing steps)
    at_stop: PointActions


class CouplingScheme(ABC):
    """Base of the coupling schemes; see the module."""

    #: the scheme's name in ``meta.json`` (``coupling_mode``)
    mode: ClassVar[str]

    def __init__(self, names: Sequence[str], edges: Sequence[Edge],
                 feedthrough: Mapping[str, Mapping[str, Sequence[str]]]) -> None:
        self.names = list(names)
        self.edges = list(edges)
        #: per instance: the connected outputs' direct dependencies on inputs
        self.feedthrough = connected_feedthrough(self.names, self.edges, feedthrough)
        #: per instance index: some connected output depends directly on an input
        self.feeds = [has_feedthrough(self.feedthrough[n]) for n in self.names]
        #: instance names in the order they are handled at a point (subclasses may reorder)
        self.order: list[str] = list(self.names)

    @abstractmethod
    def point(self, due: Sequence[int], keep: frozenset[int], last: bool) -> PointActions:
        """The actions at a point where ``due`` (instance indices, in :attr:`order`) have a
        communication point; ``keep``: those whose values are to be kept for recording; ``last``:
        the stop time (no step)."""

    def plan(self, step_ticks: Sequence[int], output_ticks: int) -> tuple[int, list[PlannedPoint]]:
        """The pattern's length in ticks and its points, each with its actions.

        An instance's values are kept when a record point falls at this point or before its
        next communication point (sample-and-hold between its points).
        """
        rank = {name: k for k, name in enumerate(self.order)}
        length, pattern = build_pattern(step_ticks, output_ticks)
        planned = []
        for p in pattern:
            due = sorted(p.due, key=lambda i: rank[self.names[i]])
            next_record = (p.offset // output_ticks + 1) * output_ticks
            keep = frozenset(i for i in due
                             if p.record or next_record < p.offset + step_ticks[i])
            planned.append(PlannedPoint(p.offset, p.record, self.point(due, keep, False),
                                        self.point(due, keep, True)))
        return length, planned
