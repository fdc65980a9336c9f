"""Recording into preallocated arrays, written to ``result.csv`` in chunks, atomically.

Rows are collected in a fixed-size numpy chunk; a full chunk is appended to a temporary file
next to the destination, so memory stays bounded for long runs. :meth:`CsvRecorder.finish`
flushes the last rows and renames the temporary file to ``result.csv`` (also after a failed
run: the rows up to the last good communication point are kept).
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

DEFAULT_CHUNK_ROWS = 8192


def csv_header(columns: Sequence[str]) -> str:
    """Quoted, comma-separated header (the FMI cross-check format)."""
    return ",".join('"' + c.replace('"', '""') + '"' for c in ["time", *columns])


def format_rows(rows: np.ndarray, integer_columns: np.ndarray) -> str:
    """CSV text of rows: shortest round-trip decimals, integer columns without a fraction."""
    lines = []
    cols = set(integer_columns.tolist())
    for row in rows.tolist():
        lines.append(",".join(
            str(int(v)) if (i in cols and v == v) else repr(v) for i, v in enumerate(row)
        ))
    return "\n".join(lines) + "\n"


class CsvRecorder:
    """Fixed-width rows of floats: ``time`` then one column per recorded signal."""

    def __init__(self, path: Path, columns: Sequence[str], chunk_rows: int = DEFAULT_CHUNK_ROWS,
                 integer_columns: Sequence[int] = ()) -> None:
        self.path = path
        self.columns = list(columns)
        self.width = len(columns) + 1
        self.chunk = np.empty((chunk_rows, self.width), dtype=np.float64)
        self.rows_in_chunk = 0
        self.rows_written = 0
        path.parent.mkdir(parents=True, exist_ok=True)
        self.tmp_path = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        self._file = open(self.tmp_path, "w", encoding="utf-8", newline="\n")  # noqa: SIM115
        self._file.write(csv_header(self.columns) + "\n")
        self._integer = np.array([i + 1 for i in integer_columns], dtype=np.intp)
        self.last_row: np.ndarray | None = None

    def row(self) -> np.ndarray:
        """The next row to fill (time at index 0); call :meth:`commit` after filling it."""
        return self.chunk[self.rows_in_chunk]

    def commit(self) -> None:
        self.rows_in_chunk += 1
        if self.rows_in_chunk == len(self.chunk):
            self.flush()

    def flush(self) -> None:
        if self.rows_in_chunk:
            self._file.write(format_rows(self.chunk[: self.rows_in_chunk], self._integer))
            self.last_row = self.chunk[self.rows_in_chunk - 1].copy()
            self.rows_written += self.rows_in_chunk
            self.rows_in_chunk = 0

    @property
    def rows(self) -> int:
        return self.rows_written + self.rows_in_chunk

    def finish(self) -> None:
        """Write the remaining rows and move the file into place."""
        self.flush()
        self._file.close()
        os.replace(self.tmp_path, self.path)

    def abort(self) -> None:
        """Drop the temporary file (nothing was run)."""
        if not self._file.closed:
            self._file.close()
        self.tmp_path.unlink(missing_ok=True)


def write_json_atomic(path: Path, data: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=False) + "\n", encoding="utf-8")
    os.replace(tmp, path)


def read_result_csv(path: Path) -> tuple[list[str], np.ndarray]:
    """Column names (``time`` first) and the data of a ``result.csv``."""
    with open(path, encoding="utf-8") as f:
        header = f.readline().strip()
    names = [h.strip().strip('"') for h in header.split(",")]
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    if data.size == 0:
        data = np.empty((0, len(names)))
    return names, data
