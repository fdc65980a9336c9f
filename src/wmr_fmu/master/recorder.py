"""The recorders — observers of a run (:mod:`.observers`) that keep its rows — and the
``result.csv`` / ``meta.json`` file helpers.

:class:`CsvRecorder` (the runner makes one when it has an output folder) records into
preallocated arrays written to ``result.csv`` in chunks, atomically; :class:`MemoryRecorder`
keeps the rows in memory (a sweep's metrics) and formats them as the same ``result.csv`` bytes on
request.

Rows are collected as tuples in a chunk of bounded size (:data:`CHUNK_VALUES` values, whatever
the number of columns); a full chunk is appended to a temporary file next to the destination,
so memory stays bounded for long runs. No numpy: a run imports none. :meth:`CsvRecorder.finish`
flushes the last rows and renames the temporary file to ``result.csv`` (also after a failed
run: the rows up to the last good communication point are kept).

A write that fails (no space left, quota, file too large, I/O error) raises
:class:`~wmr_fmu.outdir.OutputError` naming ``result.csv``; the recorder then takes no more rows,
and :meth:`CsvRecorder.finish` removes the temporary file (a full disk is not kept full by it)
and raises the error again. :meth:`CsvRecorder.identity` — the SHA-256 and size of the file that
was moved into place — goes into ``meta.json``, so a ``result.csv`` and a ``meta.json`` of
different runs are recognised as such (``wmr-fmu plot`` refuses them).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..atomic import commit, discard, temporary_path, write_atomic
from ..outdir import OutputError, output_error
from .observers import Observer

if TYPE_CHECKING:
    import numpy as np

    from .runner import Master

#: values per chunk of the CSV recorder (rows = this / columns): ≈ 8 MB of Python floats
CHUNK_VALUES = 1 << 18


def csv_header(columns: Sequence[str]) -> str:
    """Quoted, comma-separated header (the FMI cross-check format)."""
    return ",".join('"' + c.replace('"', '""') + '"' for c in ["time", *columns])


def _integer_text(v: float) -> str:
    return str(int(v)) if v == v else repr(v)  # NaN stays "nan"


def format_row_tuples(rows: Sequence[Sequence[float]], integer_columns: Iterable[int]) -> str:
    """CSV text of rows: shortest round-trip decimals (``repr``), integer columns without a
    fraction. Column by column with C-level ``map``s (a column that holds one value throughout
    is formatted once), then joined row by row: the same text as value by value."""
    if not rows:
        return "\n"
    cols = set(integer_columns)
    n = len(rows)
    texts = []
    for k, column in enumerate(zip(*rows, strict=True)):
        fmt = _integer_text if k in cols else repr
        first = column[0]
        if first == first and column.count(first) == n and _same_sign(column, first):
            texts.append([fmt(first)] * n)
        else:
            texts.append(list(map(fmt, column)))
    return "\n".join(map(",".join, zip(*texts, strict=True))) + "\n"


def _same_sign(column: Sequence[float], first: float) -> bool:
    """(``count`` compares with ``==``: 0.0 and -0.0 are equal but print differently)"""
    if first != 0.0:
        return True
    return len({repr(v) for v in column}) == 1


def format_rows(rows: np.ndarray, integer_columns: np.ndarray) -> str:
    """:func:`format_row_tuples` of a 2-D array."""
    return format_row_tuples(rows.tolist(), integer_columns.tolist())


class CsvRecorder(Observer):
    """Fixed-width rows of floats: ``time`` then one column per recorded signal (the observer
    that writes ``result.csv``: the runner makes one when it has an output folder)."""

    name = "recorder"

    def __init__(self, path: Path, columns: Sequence[str], chunk_rows: int | None = None,
                 integer_columns: Sequence[int] = ()) -> None:
        self.path = path
        self.columns = list(columns)
        self.width = len(columns) + 1
        self.chunk_rows = chunk_rows if chunk_rows else max(64, CHUNK_VALUES // self.width)
        self.chunk: list[tuple[float, ...]] = []
        self.rows_written = 0
        self.tmp_path = temporary_path(path)
        self._sha256 = hashlib.sha256()
        self._bytes = 0
        #: the first write error: no more rows are taken, finish() drops the temporary file
        self.error: OutputError | None = None
        self._identity: dict[str, Any] | None = None
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(self.tmp_path, "wb")  # noqa: SIM115
        except OSError as exc:
            raise output_error(path, exc) from None
        self._integer = [i + 1 for i in integer_columns]
        self.last_row: tuple[float, ...] | None = None
        self._write(csv_header(self.columns) + "\n")

    def _write(self, text: str) -> None:
        if self.error is not None:
            raise self.error
        data = text.encode("utf-8")
        try:
            self._file.write(data)
        except OSError as exc:
            self.error = output_error(self.path, exc)
            raise self.error from None
        self._sha256.update(data)
        self._bytes += len(data)

    def sample(self, t: float, row: Sequence[float]) -> None:
        self.append(tuple(row.tolist() if hasattr(row, "tolist") else row))

    def append(self, row: tuple[float, ...]) -> None:
        """One row (time first), kept as it is (the runner hands over a new tuple each time)."""
        chunk = self.chunk
        chunk.append(row)
        if len(chunk) == self.chunk_rows:
            self.flush()

    def flush(self) -> None:
        if self.chunk:
            self._write(format_row_tuples(self.chunk, self._integer))
            self.last_row = self.chunk[-1]
            self.rows_written += len(self.chunk)
            self.chunk = []

    @property
    def rows(self) -> int:
        return self.rows_written + len(self.chunk)

    @property
    def rows_kept(self) -> int:
        """Rows in the ``result.csv`` this recorder wrote (0 when it could not be written)."""
        return self.rows if self._identity is not None else 0

    def identity(self) -> dict[str, Any] | None:
        """``{"sha256": …, "bytes": …}`` of the ``result.csv`` moved into place, else None."""
        return self._identity

    def finish(self) -> None:
        """Write the remaining rows and move the file into place.

        After a write error (now or earlier) the temporary file is removed and the
        :class:`~wmr_fmu.outdir.OutputError` raised.
        """
        if self._identity is not None:
            return
        if self.error is None:
            try:
                self.flush()
                self._file.close()
                commit(self.tmp_path, self.path)
            except OutputError:
                pass
            except OSError as exc:
                self.error = output_error(self.path, exc)
            else:
                self._identity = {"sha256": self._sha256.hexdigest(), "bytes": self._bytes}
                return
        self.abort()
        raise self.error

    def abort(self) -> None:
        """Drop the temporary file (nothing was run, or it could not be written). Never raises."""
        if not self._file.closed:
            with contextlib.suppress(OSError):  # a flush failing again still closes the file
                self._file.close()
        discard(self.tmp_path)


class MemoryRecorder(Observer):
    """The recorded rows in memory (a sweep's metrics need no file)."""

    name = "memory recorder"

    def __init__(self, chunk_rows: int = 4096) -> None:
        self._chunk_rows = chunk_rows
        self._chunks: list[np.ndarray] = []
        self._n = 0
        self.columns: list[str] = []
        self.integer_columns: list[int] = []

    def run_started(self, run: Master) -> None:
        self.columns = list(run.columns)
        self.integer_columns = list(run.integer_columns)

    def sample(self, t: float, row: np.ndarray) -> None:
        k = self._n % self._chunk_rows
        if k == 0:
            import numpy as np

            self._chunks.append(np.empty((self._chunk_rows, row.size), dtype=np.float64))
        self._chunks[-1][k] = row
        self._n += 1

    @property
    def rows(self) -> np.ndarray:
        """Every recorded row (``time`` in column 0)."""
        import numpy as np

        if not self._chunks:
            return np.empty((0, len(self.columns) + 1))
        return np.concatenate(self._chunks)[: self._n]

    def series(self) -> dict[str, np.ndarray]:
        """``{"time": …, "instance.output": …}``, as :func:`~.recorder.read_result_csv` gives."""
        rows = self.rows
        return {name: rows[:, k].copy() for k, name in enumerate(["time", *self.columns])}

    def csv_bytes(self) -> bytes:
        """The ``result.csv`` the run would have written, byte for byte."""
        text = csv_header(self.columns) + "\n"
        if self._n:
            text += format_row_tuples(self.rows.tolist(), [i + 1 for i in self.integer_columns])
        return text.encode("utf-8")


def write_json_atomic(path: Path, data: dict[str, Any]) -> None:
    """Write ``path`` through a temporary file; on an ``OSError`` the temporary file is removed
    and :class:`~wmr_fmu.outdir.OutputError` names ``path``."""
    try:
        write_atomic(path, json.dumps(data, indent=2, sort_keys=False) + "\n")
    except OSError as exc:
        raise output_error(path, exc) from None


def read_result_csv(path: Path) -> tuple[list[str], np.ndarray]:
    """Column names (``time`` first) and the data of a ``result.csv``."""
    import numpy as np

    with open(path, encoding="utf-8") as f:
        header = f.readline().strip()
    names = [h.strip().strip('"') for h in header.split(",")]
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    if data.size == 0:
        data = np.empty((0, len(names)))
    return names, data
