"""The recorder's writer process (:mod:`wmr_fmu.master.csv_writer`) on values whose text is easy to
get wrong: the file it writes is byte for byte the one the recorder writes in its own process
(``WMR_FMU_CSV_WRITER=0``), for ±0, NaN, ±inf, subnormals, powers of two, integers beyond 2⁵³,
the decimal/exponent boundaries of ``repr`` (1e16, 1e-5) and random bit patterns, with constant
columns (formatted once) and integer columns (no fraction)."""

from __future__ import annotations

import math
import random
import struct
from pathlib import Path

import pytest

from wmr_fmu.master.recorder import WRITER_SEND_VALUES, CsvRecorder

EDGES = [0.0, -0.0, math.nan, math.inf, -math.inf, 5e-324, -5e-324, 2.2250738585072014e-308,
         2.225073858507201e-308, 1.7976931348623157e308, 2.0 ** 53, 2.0 ** 53 + 2, 1e16, 9999999999999998.0,
         1e-5, 0.0001, 1e-4 - 1e-20, 0.1, 1 / 3, 2.0 ** -1074, 2.0 ** 1023, 123456789012345680.0]


def _rows(n: int, width: int, seed: int) -> list[tuple[float, ...]]:
    rnd = random.Random(seed)
    rows = []
    for i in range(n):
        row = [i * 0.01]
        for k in range(1, width):
            if k == 1:
                row.append(-0.0)  # a constant column of -0.0
            elif k == 2:
                row.append(float(rnd.randrange(-5, 5)))  # an integer column
            elif k % 3 == 0:
                row.append(EDGES[(i + k) % len(EDGES)])
            else:
                bits = rnd.getrandbits(64)
                row.append(struct.unpack("<d", struct.pack("<Q", bits))[0])
        rows.append(tuple(row))
    return rows


def _write(path: Path, rows: list[tuple[float, ...]], width: int) -> tuple[bytes, dict]:
    rec = CsvRecorder(path, [f"c{k}" for k in range(1, width)], integer_columns=[1])
    if rec._writer is not None:  # (a run steps while it starts up; here the rows come at once)
        assert rec._writer.wait_ready()
    for row in rows:
        rec.append(row)
    used = rec._writer is not None
    rec.finish()
    data = path.read_bytes()
    return data, {"writer": used, **rec.identity()}


@pytest.mark.parametrize("width", [2, 9, 38])
def test_writer_bytes_equal_the_recorders_own(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                              width: int) -> None:
    monkeypatch.setenv("WMR_FMU_CSV_WRITER", "1")  # (by default only where a core is free)
    rows = _rows(5 * WRITER_SEND_VALUES // width + 7, width, width)
    via_writer, ident = _write(tmp_path / "a.csv", rows, width)
    assert ident["writer"], "the writer process did not start"
    monkeypatch.setenv("WMR_FMU_CSV_WRITER", "0")
    own, own_ident = _write(tmp_path / "b.csv", rows, width)
    assert not own_ident["writer"]
    assert via_writer == own
    assert ident["sha256"] == own_ident["sha256"] and ident["bytes"] == own_ident["bytes"] == len(own)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.csv", "b.csv"]
