"""Jacobi coupling: every instance due at t reads its outputs, then all take inputs, then all step.

Each instance's inputs over [t, t + h) are its sources' outputs at t, whatever the order: the
instances could step in parallel. The price is one step of delay on every direct-feed-through
connection (a controller's command reacts to the camera's frame of the previous point).
"""

from __future__ import annotations

from collections.abc import Sequence

from .base import KEEP, READ, STEP, WRITE, CouplingScheme, PointActions


class Jacobi(CouplingScheme):
    mode = "jacobi"

    def point(self, due: Sequence[int], keep: frozenset[int], last: bool) -> PointActions:
        gather = [(READ, i) for i in due] + [(KEEP, i) for i in due if i in keep]
        if last:
            return PointActions(tuple(gather), ())
        advance = [(WRITE, i) for i in due] + [(STEP, i) for i in due]
        return PointActions(tuple(gather), tuple(advance))
