"""Integer time base for the multi-rate master.

Every time the master handles (start, stop, each FMU's communication step, the output interval)
is an exact rational number of seconds. The *tick* is their greatest common divisor, so each of
them is an exact integer number of ticks and the master counts ticks with Python integers. A
communication point is converted to seconds only when it is handed to an FMU, as the correctly
rounded value of ``ticks * tick``: there is no accumulation, hence no drift — after 10⁶ steps of
0.1 s the point is ``float(Fraction(10**6) * Fraction(1, 10))`` exactly.

Steps are *not commensurate* when the tick would have to be finer than :data:`MIN_TICK` (1 ns) or
when the pattern of communication points repeats only after more than :data:`MAX_PATTERN_POINTS`
points; both are reported as errors before anything runs.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from fractions import Fraction

#: The finest tick the master accepts (1 ns).
MIN_TICK = Fraction(1, 10**9)

#: Largest number of communication points in one repetition of the multi-rate pattern.
MAX_PATTERN_POINTS = 1_000_000


class TimeBaseError(ValueError):
    """Times that cannot be put on one integer time base (message names the culprit)."""


def exact_seconds(value: float | int | str | Fraction) -> Fraction:
    """The exact rational meant by a time written in a file.

    Floats are read through their shortest decimal representation (``0.1`` means 1/10, not the
    binary double nearest to it); strings may be decimals or fractions (``"1/300"``).
    """
    if isinstance(value, bool):
        raise TypeError("a time must be a number, not a boolean")
    if isinstance(value, Fraction):
        return _in_range(value, value)
    if isinstance(value, int):
        return _in_range(Fraction(value), value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"a time must be finite, got {value!r}")
        return Fraction(repr(value))
    if isinstance(value, str):
        exponent = _EXPONENT.search(value)
        if exponent is not None and abs(int(exponent.group(1))) > MAX_EXPONENT:
            # Fraction("1e-99999999") would compute 10**99999999 (seconds of CPU) first
            raise ValueError(f"out of range: {value!r} (exponent beyond ±{MAX_EXPONENT}; a time is a "
                             "double, |t| ≤ 1.8e308 s, and ticks are ≥ 1 ns)")
        try:
            return _in_range(Fraction(value.strip()), value)
        except (ValueError, ZeroDivisionError) as exc:
            if str(exc).startswith("out of range"):
                raise
            raise ValueError(f"not a number of seconds: {value!r}") from exc
    raise TypeError(f"a time must be a number, got {type(value).__name__}")


#: Largest decimal exponent accepted in a time written as text (doubles end at 1.8e308).
MAX_EXPONENT = 400
_EXPONENT = re.compile(r"[eE]\s*([+-]?\d+)\s*$")


def _in_range(t: Fraction, written: object) -> Fraction:
    """``t`` if it is a finite double (every time is handed to the FMUs as one)."""
    try:
        float(t)
    except OverflowError:
        what = f"an integer of {len(str(written))} digits" if isinstance(written, int) else repr(written)
        raise ValueError(f"out of range: {what} (a time is a double: |t| ≤ 1.8e308 s)") from None
    return t


def fraction_gcd(values: Sequence[Fraction]) -> Fraction:
    """Greatest common divisor of positive rationals (gcd of numerators / lcm of denominators)."""
    num = 0
    den = 1
    for v in values:
        if v == 0:
            continue
        num = math.gcd(num, abs(v.numerator))
        den = math.lcm(den, v.denominator)
    if num == 0:
        raise TimeBaseError("no non-zero time to derive a tick from")
    return Fraction(num, den)


def format_seconds(value: Fraction) -> str:
    """Human-readable seconds for messages (decimal when short, else the fraction)."""
    f = float(value)
    if Fraction(repr(f)) == value:
        return f"{f:g}" if Fraction(f"{f:g}") == value else repr(f)
    return f"{value.numerator}/{value.denominator}"


@dataclass(frozen=True)
class TimeBase:
    """The tick and every scenario time as an integer number of ticks."""

    tick: Fraction
    start_ticks: int
    stop_ticks: int
    step_ticks: dict[str, int]
    output_ticks: int

    @property
    def tick_num(self) -> int:
        return self.tick.numerator

    @property
    def tick_den(self) -> int:
        return self.tick.denominator

    def seconds(self, ticks: int) -> float:
        """Correctly rounded seconds of an absolute tick count (no accumulated error)."""
        return (ticks * self.tick_num) / self.tick_den

    def steps_of(self, name: str) -> int:
        """Number of communication steps the instance makes from start to stop."""
        return (self.stop_ticks - self.start_ticks) // self.step_ticks[name]

    @property
    def output_points(self) -> int:
        """Number of recorded rows (start and stop included)."""
        return (self.stop_ticks - self.start_ticks) // self.output_ticks + 1


def build_time_base(
    start: Fraction,
    stop: Fraction,
    steps: Mapping[str, Fraction],
    output_interval: Fraction,
) -> TimeBase:
    """Put start, stop, all steps and the output interval on one integer tick.

    Raises :class:`TimeBaseError` naming what is wrong: a step ≤ 0, stop ≤ start, a duration
    that is not a whole number of some step, or steps that are not commensurate.
    """
    for name, step in steps.items():
        if step <= 0:
            raise TimeBaseError(f"step of '{name}' must be > 0, got {format_seconds(step)} s")
    if output_interval <= 0:
        raise TimeBaseError(
            f"output_interval must be > 0, got {format_seconds(output_interval)} s"
        )
    if stop <= start:
        raise TimeBaseError(
            f"stop_time {format_seconds(stop)} s must be greater than start_time "
            f"{format_seconds(start)} s"
        )
    periods = [*steps.values(), output_interval]
    tick = fraction_gcd([*periods, start])
    if tick < MIN_TICK:
        listed = ", ".join(f"{n} {format_seconds(s)} s" for n, s in steps.items())
        raise TimeBaseError(
            f"steps are not commensurate: their common tick {format_seconds(tick)} s is finer "
            f"than {format_seconds(MIN_TICK)} s ({listed}, output_interval "
            f"{format_seconds(output_interval)} s, start {format_seconds(start)} s)"
        )
    duration = stop - start
    for name, step in steps.items():
        if (duration / step).denominator != 1:
            raise TimeBaseError(
                f"the duration {format_seconds(duration)} s is not a whole number of "
                f"'{name}' steps of {format_seconds(step)} s"
            )
    if (duration / output_interval).denominator != 1:
        raise TimeBaseError(
            f"the duration {format_seconds(duration)} s is not a whole number of output "
            f"intervals of {format_seconds(output_interval)} s"
        )
    ticks = {name: int(step / tick) for name, step in steps.items()}
    output_ticks = int(output_interval / tick)
    pattern = math.lcm(*ticks.values(), output_ticks)
    points = sum(pattern // t for t in [*ticks.values(), output_ticks])
    if points > MAX_PATTERN_POINTS:
        raise TimeBaseError(
            "steps are not commensurate: the multi-rate pattern repeats only every "
            f"{format_seconds(pattern * tick)} s ({points} communication points)"
        )
    return TimeBase(
        tick=tick,
        start_ticks=int(start / tick),
        stop_ticks=int(stop / tick),
        step_ticks=ticks,
        output_ticks=output_ticks,
    )


@dataclass(frozen=True)
class SchedulePoint:
    """One communication point of the repeating pattern, relative to the pattern start."""

    offset: int
    due: tuple[int, ...]
    record: bool


def build_pattern(
    step_ticks: Sequence[int], output_ticks: int
) -> tuple[int, tuple[SchedulePoint, ...]]:
    """The repeating pattern of communication points.

    ``step_ticks[i]`` is instance ``i``'s step. Returns the pattern length in ticks and its points
    in time order; ``due`` lists the instances with a communication point there in index order.
    """
    length = math.lcm(*step_ticks, output_ticks)
    offsets: set[int] = set(range(0, length, output_ticks))
    for st in step_ticks:
        offsets.update(range(0, length, st))
    points = []
    for off in sorted(offsets):
        due = tuple(i for i, st in enumerate(step_ticks) if off % st == 0)
        points.append(SchedulePoint(off, due, off % output_ticks == 0))
    return length, tuple(points)
