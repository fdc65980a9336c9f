"""The results of a sweep on disk: ``runs.csv`` (one row per finished run) and ``sweep.json``.

Why CSV and not Parquet: rows arrive one at a time, in any order, from runs that take seconds, and
an interrupted sweep must lose nothing that finished. An append-only CSV does exactly that — every
row is written with one ``write`` of a whole line, flushed and ``fsync``-ed before the next run is
counted as done, so a kill leaves at most one torn last line, which the next ``--resume`` drops
(rewriting the file atomically) and reruns. Parquet files are immutable: the same guarantee would
need one part file per run plus a compaction step, for tables of at most a few thousand rows that
any tool reads as CSV in milliseconds. Floats are written with ``repr`` (exact round trip).

The folder is held with :func:`wmr_fmu.outdir.run_folder` while the sweep runs (checked, writable,
locked against a second sweep into it). A write that fails (no space left, quota, I/O error) is a
one-line :class:`~wmr_fmu.outdir.OutputError` naming the file; its temporary file is removed, and
a row that could not be appended whole is cut off again, so ``runs.csv`` stays complete rows.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
from collections.abc import Iterable
from contextlib import ExitStack
from pathlib import Path
from typing import Any

from ..atomic import write_atomic
from ..errors import WmrFmuError
from ..outdir import output_error, run_folder

RUNS_FILE = "runs.csv"
META_FILE = "sweep.json"
SERIES_DIR = "series"
#: Columns every runs.csv starts with; the sweep's parameters and the metrics follow.
LEADING_COLUMNS = ("index", "grid_point", "sample", "status", "message", "attempts", "worker",
                   "wall_time_s", "stepping_wall_time_s")


def format_value(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return "nan" if math.isnan(value) else repr(value)
    if isinstance(value, list | tuple):
        return json.dumps(list(value))
    return str(value)


def parse_value(text: str) -> Any:
    """Inverse of :func:`format_value` for numbers and booleans; other text stays a string."""
    if text in ("true", "false"):
        return text == "true"
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        return text


def write_text_atomic(path: Path, text: str | bytes) -> None:
    try:
        write_atomic(path, text, fsync=True, mkdir=False)
    except OSError as exc:
        raise output_error(path, exc) from None


def _line(values: Iterable[Any]) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow([format_value(v) for v in values])
    return buf.getvalue()


class RunStore:
    """``DIR/runs.csv`` opened for appending, with the rows already there."""

    def __init__(self, directory: Path, columns: list[str], meta: dict[str, Any], *,
                 resume: bool) -> None:
        self.directory = directory
        self.columns = columns
        self.path = directory / RUNS_FILE
        self.meta_path = directory / META_FILE
        self._folder = ExitStack()
        self._folder.enter_context(run_folder(directory, (RUNS_FILE, META_FILE), what="sweep"))
        try:
            self._open(meta, resume)
        except BaseException:
            self._folder.close()
            raise

    def _open(self, meta: dict[str, Any], resume: bool) -> None:
        directory = self.directory
        columns = self.columns
        self.done: dict[int, dict[str, str]] = {}
        if self.path.exists() or self.meta_path.exists():
            if not resume:
                raise WmrFmuError(f"{directory}: already holds a sweep ({RUNS_FILE}); pass "
                                  "--resume to run only what is missing, or choose another --out")
            self._check_meta(meta)
            self._load_and_repair()
        else:
            write_text_atomic(self.meta_path, json.dumps(meta, indent=2) + "\n")
            write_text_atomic(self.path, _line(columns))
        try:
            self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND)
        except OSError as exc:
            raise output_error(self.path, exc, "cannot open") from None

    def _check_meta(self, meta: dict[str, Any]) -> None:
        try:
            old = json.loads(self.meta_path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise WmrFmuError(f"{self.meta_path}: unreadable ({exc}); cannot resume") from None
        if old.get("fingerprint") != meta["fingerprint"] or old.get("columns") != self.columns:
            raise WmrFmuError(
                f"{self.directory}: was written by a different sweep (sweep file, base scenario or "
                f"seed changed: fingerprint {old.get('fingerprint')} ≠ {meta['fingerprint']}); "
                "use another --out"
            )

    def _load_and_repair(self) -> None:
        if not self.path.exists():
            write_text_atomic(self.path, _line(self.columns))
            return
        text = self.path.read_text(encoding="utf-8")
        complete = text if text.endswith("\n") else text[: text.rfind("\n") + 1]
        rows = list(csv.reader(io.StringIO(complete)))
        if not rows or rows[0] != self.columns:
            raise WmrFmuError(f"{self.path}: header does not match this sweep; use another --out")
        kept = [rows[0]]
        for row in rows[1:]:
            if len(row) != len(self.columns):
                continue
            rec = dict(zip(self.columns, row, strict=True))
            try:
                index = int(rec["index"])
            except ValueError:
                continue
            if index in self.done:
                continue
            self.done[index] = rec
            kept.append(row)
        if len(kept) != len(rows) or complete != text:
            buf = io.StringIO()
            csv.writer(buf, lineterminator="\n").writerows(kept)
            write_text_atomic(self.path, buf.getvalue())

    def append(self, record: dict[str, Any]) -> None:
        """Write one finished run durably."""
        data = _line(record.get(c) for c in self.columns).encode("utf-8")
        size = os.fstat(self._fd).st_size
        try:
            view = memoryview(data)
            while view:
                view = view[os.write(self._fd, view):]
            os.fsync(self._fd)
        except OSError as exc:
            with contextlib.suppress(OSError):  # no torn last row
                os.ftruncate(self._fd, size)
            raise output_error(self.path, exc) from None
        self.done[int(record["index"])] = {c: format_value(record.get(c)) for c in self.columns}

    def write_series(self, index: int, csv_bytes: bytes) -> Path:
        d = self.directory / SERIES_DIR
        try:
            d.mkdir(exist_ok=True)
        except OSError as exc:
            raise output_error(d, exc, "cannot create") from None
        path = d / f"run-{index:06d}.csv"
        write_text_atomic(path, csv_bytes)
        return path

    def close(self) -> None:
        try:
            if getattr(self, "_fd", -1) >= 0:
                os.close(self._fd)
                self._fd = -1
        finally:
            self._folder.close()  # the folder's lock


def read_runs(directory: Path) -> tuple[list[str], list[dict[str, Any]]]:
    """Columns and rows (values parsed) of ``DIR/runs.csv``, complete rows only, by index."""
    path = directory / RUNS_FILE
    if not path.is_file():
        raise WmrFmuError(f"{directory}: no {RUNS_FILE} (not a sweep output directory?)")
    text = path.read_text(encoding="utf-8")
    complete = text if text.endswith("\n") else text[: text.rfind("\n") + 1]
    rows = list(csv.reader(io.StringIO(complete)))
    if not rows:
        raise WmrFmuError(f"{path}: empty")
    columns = rows[0]
    records = []
    for row in rows[1:]:
        if len(row) != len(columns):
            continue
        rec = {c: (v if c in ("status", "message", "worker") else parse_value(v))
               for c, v in zip(columns, row, strict=True)}
        records.append(rec)
    records.sort(key=lambda r: r["index"])
    return columns, records
