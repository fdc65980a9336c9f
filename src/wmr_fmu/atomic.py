"""Atomic file writes: a file is written under a temporary name next to it and moved into place.

Every file wmr-fmu writes for someone else to read (results, ``meta.json``, plots, sweep tables,
SSP archives, built FMUs, the compiled runtime) goes through :func:`replacing` (or
:func:`write_atomic`, or :func:`temporary_path`/:func:`commit`/:func:`discard` for a file
written over a whole run): a reader sees the old file or the complete new one, never a torn one,
and a failure — an ``OSError``, a crash in the writer, Ctrl-C — leaves no temporary file behind
(a killed process leaves ``.<name>.<pid>.tmp``, which names the process that left it).

The helpers raise the ``OSError`` they meet; callers that report output errors turn it into
:class:`~wmr_fmu.outdir.OutputError` naming the file.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


def temporary_path(path: Path, suffix: str = "") -> Path:
    """The temporary name of ``path`` for this process: ``.<name>.<pid>.tmp<suffix>`` in the same
    folder (so the final move is a rename within one file system). ``suffix`` keeps an
    extension a writer needs (matplotlib picks the image format from it)."""
    return path.with_name(f".{path.name}.{os.getpid()}.tmp{suffix}")


def commit(tmp: Path, path: Path, *, fsync: bool = False) -> None:
    """Move the finished temporary file ``tmp`` onto ``path`` (``fsync``: flush it to disk
    first, so that a power loss cannot leave an empty file behind the new name)."""
    if fsync:
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
    os.replace(tmp, path)


def discard(tmp: Path) -> None:
    """Remove a temporary file if it is there. Never raises."""
    with contextlib.suppress(OSError):
        tmp.unlink(missing_ok=True)


@contextmanager
def replacing(path: Path, *, suffix: str = "", fsync: bool = False,
              mkdir: bool = True) -> Iterator[Path]:
    """Yield the temporary path to write ``path`` through; when the block ends normally the file
    is moved onto ``path``, otherwise (any exception, KeyboardInterrupt too) it is removed and
    the exception goes on. ``mkdir``: create the parent folder first."""
    path = Path(path)
    tmp = temporary_path(path, suffix)
    try:
        if mkdir:
            path.parent.mkdir(parents=True, exist_ok=True)
        yield tmp
        commit(tmp, path, fsync=fsync)
    except BaseException:
        discard(tmp)
        raise


def write_atomic(path: Path, data: bytes | str, *, fsync: bool = False,
                 mkdir: bool = True) -> None:
    """Write ``data`` (text as UTF-8) to ``path`` atomically (see :func:`replacing`)."""
    payload = data.encode("utf-8") if isinstance(data, str) else data
    with replacing(path, fsync=fsync, mkdir=mkdir) as tmp:
        tmp.write_bytes(payload)
