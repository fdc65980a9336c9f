"""Classic Gauss–Seidel in an order the scenario gives (``order = [...]``).

At a point t every instance due is handled in that order, each completely before the next:
set its inputs from the signal table (the outputs its sources published last, which for a
source earlier in the order are already those *after* its step from t), then

* a direct-feed-through instance reads its outputs at t and steps;
* a state-only instance steps and then publishes its outputs at t + h.

An instance later in the order therefore sees an earlier state-only instance's outputs from
after its step (look-ahead), which :mod:`.derived` avoids. Kept for comparison with tools that
step in a fixed order.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from ..graph import Edge
from .base import KEEP, READ, STEP, WRITE, Action, CouplingScheme, PointActions


class OrderedGaussSeidel(CouplingScheme):
    mode = "classic"

    def __init__(self, names: Sequence[str], edges: Sequence[Edge],
                 feedthrough: Mapping[str, Mapping[str, Sequence[str]]],
                 order: Sequence[str]) -> None:
        super().__init__(names, edges, feedthrough)
        self.order = list(order)

    def point(self, due: Sequence[int], keep: frozenset[int], last: bool) -> PointActions:
        advance: list[Action] = []
        for i in due:
            kept = [(KEEP, i)] if i in keep else []
            if self.feeds[i]:  # outputs at t need this point's inputs: read, then step
                advance += [(WRITE, i), (READ, i), *kept] + ([] if last else [(STEP, i)])
            else:  # outputs at t are already known (kept); publish those after the step
                advance += [(WRITE, i), *kept] + ([] if last else [(STEP, i), (READ, i)])
        return PointActions((), tuple(advance))
