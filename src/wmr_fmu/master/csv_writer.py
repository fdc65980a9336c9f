"""The text of ``result.csv`` rows, and the writer process that formats and writes them while the
run steps.

:func:`format_row_tuples` is the one formatter of ``result.csv`` rows (shortest round-trip decimals,
``repr``; integer columns without a fraction). It is used in the run's own process
(:class:`~wmr_fmu.master.recorder.CsvRecorder` without a writer, :class:`MemoryRecorder`) and,
run as a script (``python -I -S csv_writer.py WIDTH INTEGER_COLUMNS``), by the **writer
process**: the recorder hands it the kept rows as packed doubles and the writer formats them with
the same function of the same interpreter (so the bytes are those of an in-process run by
construction) and appends them to the temporary file, on another core while the run steps.

This module imports nothing but the standard library (the writer starts with ``-I -S``: no site,
no package), and nothing at all when imported by the recorder.

The pipe protocol. Parent to writer (the writer's stdin): messages ``kind`` (1 byte) + payload
length (``uint32``, little endian) + payload; ``P`` the temporary file's path, a NUL and the bytes
already in it (the header, written by the parent: hashed, not written again; the writer opens the
file to append), ``R`` rows (``WIDTH`` doubles each, native byte order),
``E`` the end. Writer to parent (its stdout): records of :data:`STATUS` — ``A`` (bytes in the file,
rows in the file) after ``P`` (it is ready) and after every ``R`` written in full, ``X`` (errno,
rows) when a write failed (then it exits), ``D`` (bytes, rows, SHA-256 of the whole file) at the
end.
"""

from __future__ import annotations

TYPE_CHECKING = False  # (typing is not imported: the writer starts with as few modules as it can)
if TYPE_CHECKING:
    from collections.abc import Iterable, Sequence

#: writer -> parent status record: kind, bytes (or errno), rows, SHA-256 digest (``D`` only)
STATUS = "<cQQ32s"
STATUS_SIZE = 49
#: parent -> writer message header: kind, payload length
MESSAGE = "<cI"
MESSAGE_SIZE = 5
#: the writer's exit code after a write error it reported (``X``)
EXIT_WRITE_ERROR = 3


def _integer_text(v: float) -> str:
    return str(int(v)) if v == v else repr(v)  # NaN stays "nan"


def _same_sign(column: Sequence[float], first: float) -> bool:
    """(``count`` compares with ``==``: 0.0 and -0.0 are equal but print differently)"""
    if first != 0.0:
        return True
    return len({repr(v) for v in column}) == 1


def format_columns(columns: Iterable[Sequence[float]], n: int, integer_columns: Iterable[int]) -> str:
    """CSV text of ``n`` rows given column by column (``time`` first): shortest round-trip
    decimals (``repr``), integer columns without a fraction. Each column with a C-level ``map`` (a
    column that holds one value throughout is formatted once), then joined row by row: the same
    text as value by value."""
    if not n:
        return "\n"
    cols = set(integer_columns)
    texts = []
    for k, column in enumerate(columns):
        fmt = _integer_text if k in cols else repr
        first = column[0]
        if first == first and column.count(first) == n and _same_sign(column, first):
            texts.append([fmt(first)] * n)
        else:
            texts.append(list(map(fmt, column)))
    return "\n".join(map(",".join, zip(*texts, strict=True))) + "\n"


def format_row_tuples(rows: Sequence[Sequence[float]], integer_columns: Iterable[int]) -> str:
    """CSV text of rows (see :func:`format_columns`)."""
    if not rows:
        return "\n"
    return format_columns(zip(*rows, strict=True), len(rows), integer_columns)


def format_flat(values: Sequence[float], width: int, integer_columns: Iterable[int]) -> str:
    """CSV text of rows given as one flat sequence, row after row (the writer's packed rows)."""
    return format_columns([values[k::width] for k in range(width)], len(values) // width,
                          integer_columns)


def _writer(width: int, integer_columns: list[int]) -> int:  # pragma: no cover - child
    import os
    import struct
    import sys

    try:  # the built-in module: no OpenSSL to load (≈ 3 ms of start-up)
        from _sha256 import sha256
    except ImportError:
        from hashlib import sha256

    read = sys.stdin.buffer.read
    pack = struct.Struct(STATUS).pack
    header = struct.Struct(MESSAGE).unpack
    sha = sha256()
    size = rows = 0
    # test hook (tests/reliability): end this process with SIGKILL halfway through writing the
    # rows message after the N first ones, as a crash would
    fault = os.environ.get("WMR_FMU_CSV_WRITER_FAULT", "")
    die_after = int(fault[5:]) if fault.startswith("kill:") else -1
    messages = 0
    fd = -1
    while True:
        head = read(MESSAGE_SIZE)
        if len(head) < MESSAGE_SIZE:  # the parent is gone without an end: leave the file to it
            return 1
        kind, length = header(head)
        payload = read(length) if length else b""
        if len(payload) < length:
            return 1
        if kind == b"E":
            os.write(1, pack(b"D", size, rows, sha.digest()))
            return 0
        if kind == b"P":  # started up: ready for rows
            path, _, prefix = payload.partition(b"\0")
            try:
                fd = os.open(path, os.O_WRONLY | os.O_APPEND)
            except OSError as exc:
                os.write(1, pack(b"X", exc.errno or 0, rows, b""))
                return EXIT_WRITE_ERROR
            sha.update(prefix)
            size += len(prefix)
            os.write(1, pack(b"A", size, rows, b""))
            continue
        # (struct, not array: array imports collections.abc, ≈ 2 ms of start-up)
        values = struct.unpack(f"{length // 8}d", payload)
        n = len(values) // width
        data = format_flat(values, width, integer_columns).encode("utf-8")
        view = memoryview(data)
        try:
            if messages == die_after:
                os.write(fd, view[: len(view) // 2])
                os.kill(os.getpid(), 9)
            while view:
                view = view[os.write(fd, view):]
        except OSError as exc:
            os.write(1, pack(b"X", exc.errno or 0, rows, b""))
            return EXIT_WRITE_ERROR
        messages += 1
        sha.update(data)
        size += len(data)
        rows += n
        os.write(1, pack(b"A", size, rows, b""))


if __name__ == "__main__":  # pragma: no cover - the writer process
    import _signal  # (signal would import enum: ≈ 2 ms of start-up)
    import os
    import sys

    # the run's process coordinates stopping: a signal meant for it must not end the writer
    _signal.signal(_signal.SIGINT, _signal.SIG_IGN)
    _signal.signal(_signal.SIGTERM, _signal.SIG_IGN)
    try:
        code = _writer(int(sys.argv[1]), [int(c) for c in sys.argv[2].split(",") if c])
    except BaseException:  # reported by its exit code, never a traceback
        code = 70
    os._exit(code)
