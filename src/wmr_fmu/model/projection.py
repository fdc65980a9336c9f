"""Parameter projection (36)-(37) with explicit per-element bound vectors.

Every branch of the printed (36)-(37) returns U; we implement the standard operator the text
describes: the rate is 0 when the estimate is at (or beyond) its upper bound and U > 0, or at (or
beyond) its lower bound and U < 0; otherwise it is U. A box whose lower bound equals its upper
bound (a zero nominal value) freezes that parameter.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass


@dataclass(frozen=True)
class ParameterBox:
    """Per-element bounds lower ≤ φ̂ ≤ upper for one parameter vector (``name`` for messages)."""

    lower: tuple[float, ...]
    upper: tuple[float, ...]
    name: str = "phi"

    def __post_init__(self) -> None:
        lower = tuple(float(x) for x in self.lower)
        upper = tuple(float(x) for x in self.upper)
        if len(lower) != len(upper):
            raise ValueError(
                f"{self.name}: {len(lower)} lower bounds but {len(upper)} upper bounds"
            )
        for i, (lo, hi) in enumerate(zip(lower, upper, strict=True), start=1):
            if not (math.isfinite(lo) and math.isfinite(hi)):
                raise ValueError(f"{self.name}_lower_{i}/{self.name}_upper_{i} must be finite")
            if lo > hi:
                raise ValueError(
                    f"{self.name}_lower_{i} = {lo!r} is above {self.name}_upper_{i} = {hi!r}"
                )
        object.__setattr__(self, "lower", lower)
        object.__setattr__(self, "upper", upper)

    def __len__(self) -> int:
        return len(self.lower)

    def check_inside(self, estimate: Sequence[float], what: str = "initial") -> None:
        """Raise ``ValueError`` naming the element if ``estimate`` lies outside the box."""
        if len(estimate) != len(self.lower):
            raise ValueError(
                f"{self.name}_{what} has {len(estimate)} elements, expected {len(self.lower)}"
            )
        for i, (x, lo, hi) in enumerate(zip(estimate, self.lower, self.upper, strict=True), 1):
            if not math.isfinite(x):
                raise ValueError(f"{self.name}_{what}_{i} must be finite, got {x!r}")
            if not lo <= x <= hi:
                raise ValueError(
                    f"{self.name}_{what}_{i} = {x!r} is outside its bounds [{lo!r}, {hi!r}]"
                )

    def contains(self, estimate: Sequence[float], tol: float = 0.0) -> bool:
        return all(
            lo - tol <= x <= hi + tol
            for x, lo, hi in zip(estimate, self.lower, self.upper, strict=True)
        )


def project_rate(estimate: float, rate: float, lower: float, upper: float) -> float:
    """proj{U} of (36)-(37): 0 if pushing out of [lower, upper] at a bound, else U."""
    if (estimate >= upper and rate > 0.0) or (estimate <= lower and rate < 0.0):
        return 0.0
    return rate


def project_rates(
    estimate: Sequence[float], rates: Sequence[float], box: ParameterBox
) -> tuple[list[float], bool]:
    """Apply :func:`project_rate` element-wise; also return whether any bound was active.

    A frozen element (lower = upper, a zero nominal value) is not counted as active: its box is
    a modelling choice, not a bound the adaptation ran into.
    """
    lower, upper = box.lower, box.upper
    if not len(estimate) == len(rates) == len(lower):
        raise ValueError(f"{box.name}: {len(estimate)} estimates, {len(rates)} rates and "
                         f"{len(lower)} bounds")
    out = list(rates)
    total = sum(out)
    if total != total:  # a NaN rate (or +inf and -inf): element-wise, as project_rate does
        return _project_rates_elementwise(estimate, rates, box)
    active = False
    for i, x in enumerate(estimate):  # project_rate, inlined (13 times per AVSDC step)
        u = out[i]
        if (x >= upper[i] and u > 0.0) or (x <= lower[i] and u < 0.0):
            out[i] = 0.0
            if lower[i] != upper[i]:
                active = True
    return out, active


def _project_rates_elementwise(
    estimate: Sequence[float], rates: Sequence[float], box: ParameterBox
) -> tuple[list[float], bool]:
    """:func:`project_rates` by :func:`project_rate`: with a NaN rate, which passes through
    and counts as active (NaN != NaN)."""
    out = []
    active = False
    for x, u, lo, hi in zip(estimate, rates, box.lower, box.upper, strict=True):
        p = project_rate(x, u, lo, hi)
        if p != u and lo != hi:
            active = True
        out.append(p)
    return out, active


def integrate_projected(
    estimate: list[float], rates: Sequence[float], box: ParameterBox, dt: float
) -> bool:
    """Advance ``estimate`` in place by dt·proj{U} and clip to the box (discrete-time projection).

    Returns True when a bound was active (the projection changed a rate or the clip bit); a
    frozen element (lower = upper) never counts.
    """
    active = False
    lower, upper = box.lower, box.upper
    for i, u in enumerate(rates):
        x = estimate[i]
        lo, hi = lower[i], upper[i]
        if (x >= hi and u > 0.0) or (x <= lo and u < 0.0):
            if lo != hi:
                active = True
            continue
        x += dt * u
        if x > hi:
            x = hi
            active = True
        elif x < lo:
            x = lo
            active = True
        estimate[i] = x
    return active


def box_from_nominal(
    nominal: Sequence[float],
    low_factor: float = 0.6,
    high_factor: float = 1.3,
    margin: float = 0.0,
    name: str = "phi",
) -> ParameterBox:
    """Bounds [low_factor·φ, high_factor·φ] around a nominal vector (Section 5: 0.6 and 1.3).

    For negative φ the two products swap (so lower < upper always); for φ = 0 the box is {0}
    (the parameter never moves) unless an absolute ``margin`` widens every box by ±margin.
    """
    if not 0.0 < low_factor <= high_factor:
        raise ValueError(
            f"need 0 < low_factor <= high_factor, got {low_factor!r} and {high_factor!r}"
        )
    if margin < 0.0 or not math.isfinite(margin):
        raise ValueError(f"margin must be finite and >= 0, got {margin!r}")
    lower, upper = [], []
    for p in (float(x) for x in nominal):
        a, b = low_factor * p, high_factor * p
        lower.append(min(a, b) - margin)
        upper.append(max(a, b) + margin)
    return ParameterBox(tuple(lower), tuple(upper), name)
