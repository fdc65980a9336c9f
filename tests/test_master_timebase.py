"""Integer time base: exact communication points, commensurability, the multi-rate pattern."""

from __future__ import annotations

from fractions import Fraction

import pytest

from wmr_fmu.master.timebase import (
    TimeBaseError,
    build_pattern,
    build_time_base,
    exact_seconds,
    fraction_gcd,
)


def test_exact_seconds_reads_decimals_and_fractions() -> None:
    assert exact_seconds(0.1) == Fraction(1, 10)
    assert exact_seconds("1/300") == Fraction(1, 300)
    assert exact_seconds(2) == Fraction(2)
    for bad in (True, float("nan"), "abc", [1]):
        with pytest.raises((TypeError, ValueError)):
            exact_seconds(bad)  # type: ignore[arg-type]


def test_tick_is_the_gcd_of_all_times() -> None:
    assert fraction_gcd([Fraction(1, 100), Fraction(1, 1000), Fraction(3, 1000)]) == Fraction(
        1, 1000
    )
    tb = build_time_base(Fraction(0), Fraction(2), {"a": Fraction(1, 100), "b": Fraction(1, 300)},
                         Fraction(1, 50))
    assert tb.tick == Fraction(1, 300)
    assert tb.step_ticks == {"a": 3, "b": 1} and tb.output_ticks == 6


def test_communication_points_exact_after_a_million_steps() -> None:
    step = Fraction(1, 10)
    tb = build_time_base(Fraction(0), Fraction(10**6, 10), {"x": step}, step)
    n = tb.step_ticks["x"]
    naive = 0.0
    drifted = False
    for k in range(10**6 + 1):
        t = tb.seconds(k * n)
        if k % 1000 == 0 or k > 10**6 - 10:
            assert t == float(k * step)  # correctly rounded exact rational
        naive_point = naive
        naive += 0.1
        drifted = drifted or naive_point != t
    assert tb.seconds(10**6 * n) == 100000.0
    assert drifted  # summing 0.1 drifts; the tick count does not


def test_start_time_offset_is_exact() -> None:
    tb = build_time_base(Fraction(1, 3), Fraction(4, 3), {"x": Fraction(1, 1000)},
                         Fraction(1, 100))
    assert tb.seconds(tb.start_ticks) == float(Fraction(1, 3))
    assert tb.seconds(tb.start_ticks + 1000 * tb.step_ticks["x"]) == float(Fraction(4, 3))


@pytest.mark.parametrize(
    ("steps", "stop", "match"),
    [
        ({"x": Fraction(0)}, Fraction(1), "must be > 0"),
        ({"x": Fraction(-1, 10)}, Fraction(1), "must be > 0"),
        ({"x": Fraction(1, 10)}, Fraction(0), "greater than start_time"),
        ({"x": Fraction(3, 10)}, Fraction(1), "not a whole number of 'x' steps"),
        ({"x": Fraction(1, 1000), "y": Fraction(1, 10**10)}, Fraction(1), "not commensurate"),
        ({"x": Fraction(1, 999983), "y": Fraction(1, 999979)}, Fraction(1), "not commensurate"),
    ],
)
def test_bad_time_bases(steps: dict[str, Fraction], stop: Fraction, match: str) -> None:
    with pytest.raises(TimeBaseError, match=match):
        build_time_base(Fraction(0), stop, steps, Fraction(1, 1))


def test_pattern_lists_due_instances_and_record_points() -> None:
    length, points = build_pattern([1, 3], 2)
    assert length == 6
    assert [(p.offset, p.due, p.record) for p in points] == [
        (0, (0, 1), True), (1, (0,), False), (2, (0,), True), (3, (0, 1), False),
        (4, (0,), True), (5, (0,), False),
    ]
    length, points = build_pattern([4], 2)  # output finer than the only step
    assert [(p.offset, p.due, p.record) for p in points] == [(0, (0,), True), (2, (), True)]
