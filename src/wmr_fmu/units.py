"""When two declared units may be connected: the master's unit rule (issue 13, item 6).

FMI 2.0 defines a unit by its SI ``BaseUnit`` exponents (kg, m, s, A, K, mol, cd, rad), a factor
and an offset. The pixel is not an SI unit: nothing in a ``BaseUnit`` can tell ``px/s`` from
``1/s`` or ``px.m`` from ``m``. So:

* our FMUs declare the px units **without** a ``BaseUnit`` (``fmubuild.UNIT_DEFINITIONS``): the
  model description states honestly that px has no SI definition;
* the master connects an output to an input when the unit names are equal, or when both units
  have a ``BaseUnit`` with the same signature *and* the same power of px (counted in the unit
  names). The second part also refuses px ↔ m for FMUs built by other tools (or by an older
  wmr-fmu) that gave a px unit the base unit of its SI part.

A port without a unit connects to anything (FMI: unit unknown).
"""

from __future__ import annotations

import re
from collections.abc import Hashable

#: One factor of a unit name: a symbol with an optional integer exponent (``px``, ``m2``, ``s-1``).
_FACTOR = re.compile(r"^([A-Za-z]+)(-?\d+)?$")


def pixel_exponent(unit: str) -> int:
    """The power of px in a unit name written as ``a.b/c.d`` (``px/s`` → 1, ``px/m`` → 1,
    ``1/px2`` → −2, ``m`` → 0). Factors that do not parse count as 0."""
    numerator, _, denominator = unit.partition("/")
    power = 0
    for sign, part in ((1, numerator), (-1, denominator)):
        for token in re.split(r"[.*/]", part):
            m = _FACTOR.match(token.strip())
            if m and m.group(1) == "px":
                power += sign * int(m.group(2) or 1)
    return power


def units_compatible(
    source: str | None, source_base: Hashable | None, target: str | None,
    target_base: Hashable | None,
) -> bool:
    """Whether an output in ``source`` may drive an input in ``target`` (names as declared,
    ``*_base`` the ``BaseUnit`` signatures or ``None`` when the unit has no ``BaseUnit``)."""
    if source is None or target is None or source == target:
        return True
    if source_base is None or target_base is None or source_base != target_base:
        return False
    return pixel_exponent(source) == pixel_exponent(target)
