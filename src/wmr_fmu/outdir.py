"""Output folders: checked before a run, locked while it runs, and errors that name the file.

:func:`run_folder` is held by every co-simulation run (``wmr-fmu run``, the Python API, a sweep's
store) for as long as it writes into its folder:

* the folder is created if missing; ``--out`` naming an existing file, a folder that cannot be
  created or written (read-only, no permission), or a result file name that is taken by a folder
  is a :class:`OutputError` before anything runs;
* the folder is locked with ``flock`` on the folder itself (no lock file is left behind; the lock
  dies with the process, also with ``kill -9``): a second run into the same folder, from this
  machine, gets a one-line error instead of both "succeeding" with the last one silently
  overwriting the other. Within one process the lock is re-entrant (``wmr-fmu run`` holds it
  around the run and its plots). Where ``fcntl`` does not exist (Windows) there is no lock.

:class:`OutputError` is what writing a result raises on any ``OSError`` (no space left, quota,
file too large, I/O error): one line naming the file and the reason.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path

from .errors import WmrFmuError, one_line

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows: no advisory locks
    fcntl = None  # type: ignore[assignment]


class OutputError(WmrFmuError):
    """A result file or folder could not be written (the message names it and why)."""


def reason(exc: OSError) -> str:
    """``No space left on device`` (the errno's text), or the exception's text."""
    return exc.strerror or str(exc) or type(exc).__name__


def output_error(path: Path | str, exc: OSError, doing: str = "cannot write") -> OutputError:
    return OutputError(one_line(f"{path}: {doing} ({reason(exc)})"))


#: Folders this process holds locked: resolved path -> (descriptor, depth).
_HELD: dict[str, list[int]] = {}


def _check_folder(out: Path, files: Iterable[str]) -> None:
    if out.exists() and not out.is_dir():
        raise OutputError(one_line(f"{out}: not a folder (a file of that name exists); "
                                   "--out must be a folder"))
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise output_error(out, exc, "cannot create the output folder") from None
    for name in files:
        p = out / name
        if p.is_dir() and not p.is_symlink():
            raise OutputError(one_line(f"{p}: is a folder, not a file; remove it or choose "
                                       "another --out"))


def _probe(out: Path) -> None:
    """Create and remove an empty file: a read-only folder fails here, before anything runs."""
    try:
        fd, name = tempfile.mkstemp(prefix=".wmr-fmu-probe.", dir=out)
    except OSError as exc:
        raise output_error(out, exc, "output folder not writable") from None
    os.close(fd)
    with contextlib.suppress(OSError):
        os.unlink(name)


@contextmanager
def run_folder(out: Path | str, files: Iterable[str] = ("result.csv", "meta.json"),
               what: str = "run") -> Iterator[Path]:
    """Hold ``out`` for one run (see the module): checked, created, writable and locked."""
    out = Path(out)
    key = os.path.realpath(out)
    held = _HELD.get(key)
    if held is not None:
        held[1] += 1
        try:
            yield out
        finally:
            held[1] -= 1
        return
    _check_folder(out, files)
    fd = -1
    if fcntl is not None:
        try:
            fd = os.open(out, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
        except OSError as exc:
            raise output_error(out, exc, "cannot open the output folder") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            raise OutputError(one_line(
                f"{out}: another wmr-fmu {what} is writing into this folder (it is locked); "
                "wait for it to end or choose another --out")) from None
    try:
        _probe(out)
        _HELD[key] = [fd, 1]
        try:
            yield out
        finally:
            del _HELD[key]
    finally:
        if fd >= 0:
            os.close(fd)  # releases the lock
