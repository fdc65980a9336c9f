"""The coupling schemes, one module each (see :mod:`.base` for what a scheme is).

* :class:`~.jacobi.Jacobi` — ``coupling = "jacobi"``;
* :class:`~.derived.DerivedGaussSeidel` — ``coupling = "gauss-seidel"`` (default), order derived;
* :class:`~.ordered.OrderedGaussSeidel` — ``coupling = "gauss-seidel"`` with ``order = [...]``.

A new scheme is a new module with a :class:`~.base.CouplingScheme` subclass and a case in
:func:`scheme_for`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

from ..graph import Edge
from .base import KEEP, READ, STEP, WRITE, CouplingScheme, PlannedPoint, PointActions
from .derived import DerivedGaussSeidel
from .jacobi import Jacobi
from .ordered import OrderedGaussSeidel

if TYPE_CHECKING:
    from ...scenario import Scenario

__all__ = ["KEEP", "READ", "STEP", "WRITE", "CouplingScheme", "DerivedGaussSeidel", "Jacobi",
           "OrderedGaussSeidel", "PlannedPoint", "PointActions", "scheme_for"]


def scheme_for(scenario: Scenario, edges: Sequence[Edge],
               feedthrough: Mapping[str, Mapping[str, Sequence[str]]]) -> CouplingScheme:
    """The coupling scheme a scenario asks for."""
    names = list(scenario.instances)
    if scenario.coupling == "jacobi":
        return Jacobi(names, edges, feedthrough)
    if scenario.order is not None:
        return OrderedGaussSeidel(names, edges, feedthrough, scenario.order)
    return DerivedGaussSeidel(names, edges, feedthrough)
