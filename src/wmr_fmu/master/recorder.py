"""The recorders — observers of a run (:mod:`.observers`) that keep its rows — and the
``result.csv`` / ``meta.json`` file helpers.

:class:`CsvRecorder` (the runner makes one when it has an output folder) records into
preallocated arrays written to ``result.csv`` in chunks, atomically; :class:`MemoryRecorder`
keeps the rows in memory (a sweep's metrics) and formats them as the same ``result.csv`` bytes on
request.

Rows are collected as tuples in a chunk of bounded size (:data:`CHUNK_VALUES` values, whatever
the number of columns); a full chunk is appended to a temporary file next to the destination,
so memory stays bounded for long runs. No numpy: a run imports none. Where a second CPU is
available the rows are formatted and appended by a writer process instead, while the run steps
(:mod:`.csv_writer`: the same bytes; see :class:`CsvRecorder`). :meth:`CsvRecorder.finish`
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
from collections.abc import Sequence
from itertools import starmap
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..atomic import commit, discard, temporary_path, write_atomic
from ..outdir import OutputError, output_error
from .csv_writer import format_row_tuples
from .observers import Observer

if TYPE_CHECKING:
    import numpy as np

    from .runner import Master

#: values per chunk of the CSV recorder (rows = this / columns): ≈ 8 MB of Python floats
CHUNK_VALUES = 1 << 18


def csv_header(columns: Sequence[str]) -> str:
    """Quoted, comma-separated header (the FMI cross-check format)."""
    return ",".join('"' + c.replace('"', '""') + '"' for c in ["time", *columns])


def format_rows(rows: np.ndarray, integer_columns: np.ndarray) -> str:
    """:func:`format_row_tuples` of a 2-D array."""
    return format_row_tuples(rows.tolist(), integer_columns.tolist())


class CsvRecorder(Observer):
    """Fixed-width rows of floats: ``time`` then one column per recorded signal (the observer
    that writes ``result.csv``: the runner makes one when it has an output folder).

    The recorder starts a **writer process** (:mod:`.csv_writer`) when it is made (before the
    first step); once it has started up (≈ 10 ms), the rows go to it as packed doubles,
    :data:`WRITER_SEND_VALUES` at a time, and it formats and appends them on another core while
    the run steps; ``finish`` waits for it (a run that ends before the writer is ready writes
    its rows itself, and the writer is ended). Same bytes, same failures: a write error in the writer
    is raised here as the same :class:`~wmr_fmu.outdir.OutputError` at the next hand-over (or at
    ``finish``); a writer that dies is named in a warning and the recorder writes the rest itself
    (the file cut back to the rows the writer confirmed, the others formatted here).
    Whether there is a writer: :func:`_writer_enabled` (``WMR_FMU_CSV_WRITER``).
    """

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
        self._digest: str | None = None  # the writer's SHA-256 of the whole file
        self._bytes = 0
        #: the first write error: no more rows are taken, finish() drops the temporary file
        self.error: OutputError | None = None
        #: one-line warnings for meta.json (a writer process that died)
        self.warnings: list[str] = []
        self._identity: dict[str, Any] | None = None
        self._integer = [i + 1 for i in integer_columns]
        self.last_row: tuple[float, ...] | None = None
        self._limit = self.chunk_rows
        # spawned before the file exists: the file still appears right before the first step
        self._writer = _Writer.start(self.width, self._integer) if _writer_enabled() else None
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(self.tmp_path, "wb")  # noqa: SIM115
        except OSError as exc:
            self._stop_writer()
            raise output_error(path, exc) from None
        self._header = (csv_header(self.columns) + "\n").encode("utf-8")
        self._write(self._header)
        if self._writer is not None:
            self._attach_writer()

    def _write(self, data: bytes) -> None:
        if self.error is not None:
            raise self.error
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
        if len(chunk) >= self._limit:
            self._hand_over()

    def _hand_over(self) -> None:
        writer = self._writer
        if writer is not None:
            if not writer.ready and len(self.chunk) < self.chunk_rows:
                writer.poll()
                if not writer.ready and not writer.eof:  # still starting: the rows wait here
                    return
            if not writer.sent_rows and (not writer.ready
                                         or not _packable(self.chunk, self._integer)):
                self._drop_writer()
            else:
                self._send()
                return
        if len(self.chunk) >= self.chunk_rows:
            self.flush()

    def flush(self) -> None:
        """Write the pending rows (to the writer process, if there is one)."""
        if not self.chunk:
            return
        if self._writer is not None:
            self._send()
            return
        self._write(format_row_tuples(self.chunk, self._integer).encode("utf-8"))
        self.last_row = self.chunk[-1]
        self.rows_written += len(self.chunk)
        self.chunk = []

    # -- the writer process -----------------------------------------------------------------

    def _attach_writer(self) -> None:
        """Give the writer process the file (it takes rows once it has confirmed it: until then,
        and if it cannot start, they wait here)."""
        import os

        writer = self._writer
        assert writer is not None
        try:
            self._file.flush()  # the header is in the file: the writer appends after it
        except OSError:
            self._drop_writer()  # written here: the error comes with the first rows, as before
            return
        writer.size, writer.rows = self._bytes, self.rows_written  # in the file already
        self._limit = max(1, min(self.chunk_rows, WRITER_SEND_VALUES // self.width))
        if not writer.send(b"P", os.fsencode(self.tmp_path) + b"\0" + self._header):
            self._drop_writer()  # it could not start: the rows are written here

    def _drop_writer(self) -> None:
        """No rows for the writer after all (it has none yet): end it, write them here."""
        self._stop_writer()
        self._limit = self.chunk_rows

    def _send(self) -> None:
        writer = self._writer
        assert writer is not None
        chunk = self.chunk
        if self.error is not None:
            raise self.error
        self._check(writer.poll())
        payload = b"".join(starmap(writer.pack_row, chunk))
        # the rows are the writer's from here on (until it confirms them, it keeps a copy):
        # whatever interrupts the hand-over, no row is lost or written twice
        self.last_row = chunk[-1]
        self.rows_written += len(chunk)
        self.chunk = []
        if not writer.send(b"R", payload, chunk):
            self._writer_died()

    def _check(self, errno: int | None) -> None:
        """A write error the writer reported: the recorder's own error, as if it wrote."""
        if errno is not None:
            import os

            self._stop_writer()
            self.error = output_error(self.path, OSError(errno, os.strerror(errno)))
            raise self.error

    def _stop_writer(self) -> None:
        if self._writer is not None:
            self._writer.kill()
            self._writer = None

    def _writer_died(self) -> None:
        """The writer ended without being asked: note it, cut the file back to the rows it
        confirmed and write every other row here (the rows sent but not confirmed, then the
        pending ones)."""
        writer = self._writer
        assert writer is not None
        self._check(writer.poll())
        unconfirmed = writer.unconfirmed()
        size, rows = writer.size, writer.rows
        how = writer.kill()
        self._writer = None
        self._limit = self.chunk_rows
        warning = (f"{self.path}: the writer process (pid {writer.pid}) {how}; the run writes "
                   f"the file itself from row {rows + 1} on (nothing lost)")
        self.warnings.append(warning)
        import logging

        logging.getLogger(__name__).warning("%s", warning)
        chunk = self.chunk
        try:
            self._file.seek(size)
            self._file.truncate()
            self._sha256 = hashlib.sha256()
            with open(self.tmp_path, "rb") as f:
                while block := f.read(1 << 20):
                    self._sha256.update(block)
            self._bytes = size
        except OSError as exc:
            self.error = output_error(self.path, exc)
            raise self.error from None
        self.rows_written = rows
        self.chunk = []
        for rows_of_message in unconfirmed:
            self.chunk.extend(rows_of_message)
        self.chunk.extend(chunk)
        pending, self.chunk = self.chunk, []
        for k in range(0, len(pending), self.chunk_rows):
            self.chunk = pending[k:k + self.chunk_rows]
            self.flush()

    def _finish_writer(self) -> None:
        """Hand over the last rows, wait for the writer to write them and take its SHA-256 (a
        run that ended before the writer was ready: the rows are written here)."""
        writer = self._writer
        assert writer is not None
        writer.poll()
        if not writer.sent_rows and (not writer.ready
                                     or not _packable(self.chunk or [()], self._integer)):
            self._drop_writer()
            self.flush()
            return
        if self.chunk:
            self._send()
        writer = self._writer
        if writer is None:  # it died on the way: the rows were written here
            self.flush()
            return
        done = writer.end()
        self._check(writer.poll())
        if done is None:  # died before writing everything: the rest is written here
            self._writer_died()
            self.flush()
            return
        self._writer = None
        self._bytes, self.rows_written, self._digest = done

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
                if self._writer is not None:
                    self._finish_writer()
                else:
                    self.flush()
                self._file.close()
                commit(self.tmp_path, self.path)
            except OutputError:
                pass
            except OSError as exc:
                self.error = output_error(self.path, exc)
            else:
                digest = self._digest or self._sha256.hexdigest()
                self._identity = {"sha256": digest, "bytes": self._bytes}
                return
        self.abort()
        raise self.error

    def abort(self) -> None:
        """Drop the temporary file (nothing was run, or it could not be written); the writer
        process, if any, is ended. Never raises."""
        self._stop_writer()
        if not self._file.closed:
            with contextlib.suppress(OSError):  # a flush failing again still closes the file
                self._file.close()
        discard(self.tmp_path)


#: values per hand-over to the writer (16 kB of doubles; the last one is formatted after the run)
WRITER_SEND_VALUES = 2048


def _packable(rows: list[tuple[float, ...]], integer_columns: Sequence[int]) -> bool:
    """Whether the rows keep their text as doubles: every value a float but those of integer
    columns (an ``int`` in a Real column would print as ``1``, not ``1.0``)."""
    skip = set(integer_columns)
    return all(type(v) is float or (k in skip and type(v) in (int, bool))
               for row in (rows[0], rows[-1]) for k, v in enumerate(row))


def _writer_enabled() -> bool:
    """``WMR_FMU_CSV_WRITER``: ``0`` never a writer process, ``1`` always (where ``posix_spawn``
    exists), unset: where a core is free for it (:func:`_core_free`)."""
    import os

    choice = os.environ.get("WMR_FMU_CSV_WRITER", "")
    if choice == "0" or not hasattr(os, "posix_spawn"):
        return False
    return choice == "1" or _core_free()


def _core_free() -> bool:
    """More than one CPU in this process's affinity, and on the machine a 1-minute load average
    below its CPUs − 0.5 and, at this moment, fewer runnable processes than CPUs (this one
    included; ``/proc/loadavg``). With every core busy the writer's work would be added to the
    run's instead of done beside it (measured: ``benchmarks/README.md``)."""
    import os

    mine = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    cpus = os.cpu_count() or 1
    if mine < 2:
        return False
    try:
        with open("/proc/loadavg", "rb") as f:
            fields = f.read().split()
        load, running = float(fields[0]), int(fields[3].split(b"/")[0])
    except (OSError, ValueError, IndexError):
        try:
            load, running = os.getloadavg()[0], 1
        except OSError:
            return True
    return load < cpus - 0.5 and running < cpus


class _Writer:
    """The parent's end of a writer process (:mod:`.csv_writer`)."""

    def __init__(self, pid: int, to_writer: int, from_writer: int, width: int) -> None:
        import struct

        self.pid = pid
        #: one row as packed doubles
        self.pack_row = struct.Struct(f"{width}d").pack
        self._out = to_writer
        self._in = from_writer
        self._buf = b""
        #: bytes and rows in the file, as the writer confirmed them
        self.size = 0
        self.rows = 0
        self._sent: list[tuple[int, list[tuple[float, ...]]]] = []  # (rows after, rows)
        self.sent_rows = 0
        self._errno: int | None = None
        #: it has confirmed the header (started up: from now on it takes rows)
        self.ready = False
        #: it closed its end (it has exited)
        self.eof = False
        self._done: tuple[int, int, str] | None = None
        self._reaped: int | None = None

    @classmethod
    def start(cls, width: int, integer_columns: Sequence[int]) -> _Writer | None:
        """Spawn the writer (None if it cannot be started: the recorder writes itself)."""
        import os
        import sys

        script = str(Path(__file__).with_name("csv_writer.py"))
        r0 = w0 = r1 = w1 = -1
        try:
            r0, w0 = os.pipe()
            r1, w1 = os.pipe()
            with contextlib.suppress(Exception):  # room for a whole short run: no blocking
                import fcntl

                fcntl.fcntl(w0, fcntl.F_SETPIPE_SZ, 1 << 20)
            pid = os.posix_spawn(
                sys.executable,
                [sys.executable, "-I", "-S", script, str(width),
                 ",".join(map(str, integer_columns))],
                os.environ,
                file_actions=[(os.POSIX_SPAWN_DUP2, r0, 0), (os.POSIX_SPAWN_DUP2, w1, 1),
                              (os.POSIX_SPAWN_OPEN, 2, os.devnull, os.O_WRONLY, 0)],
                setsid=True,  # not in the terminal's process group: Ctrl-C is the run's
            )
        except (OSError, ValueError, NotImplementedError):  # (setsid where it is missing)
            for d in (r0, w0, r1, w1):
                if d >= 0:
                    with contextlib.suppress(OSError):
                        os.close(d)
            return None
        os.close(r0)
        os.close(w1)
        os.set_blocking(r1, False)
        return cls(pid, w0, r1, width)

    def send(self, kind: bytes, payload: bytes, rows: list[tuple[float, ...]] | None = None) -> bool:
        """Hand over one message (False: the writer is gone)."""
        import os
        import struct

        if rows is not None:  # kept until confirmed, also if this write is interrupted
            self.sent_rows += len(rows)
            self._sent.append((self.sent_rows, rows))
        if self._out < 0:
            return False
        data = memoryview(struct.pack("<cI", kind, len(payload)) + payload)
        try:
            while data:
                data = data[os.write(self._out, data):]
        except OSError:  # BrokenPipeError: it died
            return False
        return True

    def poll(self, block: bool = False) -> int | None:
        """Read the writer's status records; the errno of a write error it reported, else None.
        ``block``: wait until it closes its end (it has exited)."""
        import os
        import select
        import struct

        while self._in >= 0:
            try:
                data = os.read(self._in, 1 << 16)
            except BlockingIOError:
                if not block:
                    break
                select.select([self._in], [], [])
                continue
            except OSError:
                break
            if not data:
                self.eof = True
                break
            self._buf += data
            while len(self._buf) >= 49:
                kind, a, b, digest = struct.unpack("<cQQ32s", self._buf[:49])
                self._buf = self._buf[49:]
                if kind == b"A":
                    self.size, self.rows = a, b
                    self.ready = True
                    while self._sent and self._sent[0][0] <= b:
                        self._sent.pop(0)
                elif kind == b"X":
                    self._errno = a
                elif kind == b"D":
                    self._done = (a, b, digest.hex())
        return self._errno

    def wait_ready(self) -> bool:
        """Block until the writer has started up (False: it ended first)."""
        import select

        while True:
            self.poll()
            if self.ready or self.eof or self._in < 0:
                return self.ready
            select.select([self._in], [], [])

    def unconfirmed(self) -> list[list[tuple[float, ...]]]:
        """The rows handed over but not confirmed as written, message by message."""
        return [rows for _, rows in self._sent]

    def end(self) -> tuple[int, int, str] | None:
        """Ask the writer to finish; its (bytes, rows, SHA-256) once it has, None if it died first
        (or reported a write error: see :meth:`poll`)."""
        self.send(b"E", b"")
        # (a message cut off by an interruption: the writer sees the end of its input and exits)
        self._close_out()
        self.poll(block=True)  # (also after a failed send: what it reported before it ended)
        self._reap()
        if self._done is not None and self._done[1] != self.sent_rows:
            self._done = None
        return self._done

    def _close_out(self) -> None:
        import os

        if self._out >= 0:
            with contextlib.suppress(OSError):
                os.close(self._out)
            self._out = -1  # (never closed twice: the number may belong to another file by then)

    def _reap(self) -> int:
        import os

        if self._reaped is None:
            self._close_out()
            if self._in >= 0:
                with contextlib.suppress(OSError):
                    os.close(self._in)
                self._in = -1
            while True:
                try:
                    _, status = os.waitpid(self.pid, 0)
                except ChildProcessError:
                    status = 0
                except InterruptedError:
                    continue
                break
            self._reaped = os.waitstatus_to_exitcode(status)
        return self._reaped

    def kill(self) -> str:
        """End the writer (if still running) and reap it; how it ended, in words."""
        import os
        import signal

        if self._reaped is None:
            with contextlib.suppress(OSError):
                os.kill(self.pid, signal.SIGKILL)
        code = self._reap()
        if code < 0:
            with contextlib.suppress(ValueError):
                return f"was killed by {signal.Signals(-code).name}"
            return f"was killed by signal {-code}"
        return f"exited with status {code}"


class MemoryRecorder(Observer):
    """The recorded rows in memory (a sweep's metrics need no file)."""

    name = "memory recorder"
    late_samples = True  # (its rows are read when the run has ended)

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
