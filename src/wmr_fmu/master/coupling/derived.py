"""Gauss–Seidel derived from the connection graph (the default coupling).

The order is not given but derived: instances with direct feed-through (an output depends on an
input at the same time, e.g. a camera projecting the robot's pose) in dependency order, then the
state-only ones (their outputs at t are known from their state alone, e.g. the plant).

At a point t:

1. the state-only instances' outputs at t (their state after the step that ended at t) are read;
2. the direct-feed-through instances are handled in dependency order: set inputs, read their
   outputs at t (which now see this point's inputs), step;
3. the state-only instances take their inputs and step.

So every input over [t, t + h) is its source's value *at t*: no look-ahead and no delay on a
feed-through edge (unlike :mod:`.jacobi`), and a state-only instance never sees a value from
after t (unlike :mod:`.ordered` with the plant first).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from ..graph import Edge, gauss_seidel_order
from .base import KEEP, READ, STEP, WRITE, Action, CouplingScheme, PointActions


class DerivedGaussSeidel(CouplingScheme):
    mode = "derived"

    def __init__(self, names: Sequence[str], edges: Sequence[Edge],
                 feedthrough: Mapping[str, Mapping[str, Sequence[str]]]) -> None:
        super().__init__(names, edges, feedthrough)
        self.order = gauss_seidel_order(self.names, self.edges, self.feedthrough)

    def point(self, due: Sequence[int], keep: frozenset[int], last: bool) -> PointActions:
        state_only = [i for i in due if not self.feeds[i]]
        gather = [(READ, i) for i in state_only] + [(KEEP, i) for i in state_only if i in keep]
        advance: list[Action] = []
        for i in due:
            if self.feeds[i]:
                advance += [(WRITE, i), (READ, i)] + ([(KEEP, i)] if i in keep else [])
                if not last:
                    advance.append((STEP, i))
        if not last:
            advance += [(WRITE, i) for i in state_only] + [(STEP, i) for i in state_only]
        return PointActions(tuple(gather), tuple(advance))
