"""Extracted FMUs cached per content: a run extracts one of our FMUs once, not every time.

An FMU whose binary is our C runtime (:data:`.native.RUNTIME_MANIFEST`; it never writes into its
extraction folder, and takes any path) is extracted into ``<cache>/<SHA-256 of the .fmu>/`` and
used from there by every later process that loads a file with the same bytes. The folder is:

* **validated**: it is built in a private temporary folder next to it (every member inflated
  and checked by :mod:`wmr_fmu.archive_safety`, as for a temporary extraction), then gets a
  manifest (every file with its size) written last, then is renamed into place in one step. A
  folder is used only when its manifest is there and every file listed has its size (a damaged
  or half-deleted entry is removed and extracted again), when the archive it came from passes
  the archive limits in force, and when it and the cache folder belong to this user and nobody
  else may write into them (an entry is created ``0700``: it holds a binary this process loads);
  the ``.fmu`` is identified by the SHA-256 of all its bytes, so an FMU rebuilt or edited in
  place is a new entry;
* **safe with concurrent runs**: two processes extracting the same FMU each build their own
  temporary folder; the first rename wins, the other drops its copy and uses the winner's;
* **cleaned**: entries not used for :data:`MAX_AGE_DAYS` days go, and beyond
  :data:`MAX_ENTRIES` the least recently used (using an entry touches its manifest), whenever a
  new entry is added; temporary folders of crashed processes after an hour.

The cache lives in ``$WMR_FMU_CACHE`` if set (``off``: no cache, every run extracts into a
temporary folder as before), else ``$XDG_CACHE_HOME/wmr-fmu/fmus``, else ``~/.cache/wmr-fmu/fmus``;
a cache folder whose path is not absolute or not plain ASCII, or that cannot be written, is not
used.
"""

from __future__ import annotations

import contextlib
import hashlib
import logging
import os
import re
import shutil
import time
from pathlib import Path

from ..archive_safety import RATIO_FLOOR, ArchiveLimits, CheckedArchive

ENV = "WMR_FMU_CACHE"
MANIFEST = ".wmr_fmu_cache"
MAX_AGE_DAYS = 30
MAX_ENTRIES = 64
_TMP_PREFIX = ".tmp-"
_STALE_TMP_S = 3600.0
_DIGEST = re.compile(r"^[0-9a-f]{64}$")
_SAFE = re.compile(r"^[A-Za-z0-9_./-]+$")

log = logging.getLogger("wmr_fmu.fmu_cache")


def cache_root() -> Path | None:
    """The cache folder (not created here), or ``None`` when caching is off."""
    value = os.environ.get(ENV)
    if value is not None:
        if value.strip().lower() in ("", "off", "0", "no", "false"):
            return None
        root = Path(value).expanduser()
    else:
        base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
        root = Path(base) / "wmr-fmu" / "fmus"
    if not root.is_absolute():  # no home folder (or a relative setting): no cache, not one in cwd
        return None
    return root if _SAFE.match(str(root)) else None


def file_digest(path: Path) -> str:
    """SHA-256 of the file's bytes."""
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


def _figures(archive: CheckedArchive) -> str:
    """What the archive limits bound, of the archive an entry came from (its declared sizes)."""
    infos = archive.infolist()
    ratio = max((i.file_size / max(i.compress_size, 1) for i in infos if i.file_size > RATIO_FLOOR),
                default=0.0)
    xml = max((i.file_size for i in infos if i.filename == "modelDescription.xml"), default=0)
    return (f"archive {len(infos)} {sum(i.file_size for i in infos)} "
            f"{max((i.file_size for i in infos), default=0)} {ratio!r} {xml}")


def _within(figures: str, limits: ArchiveLimits) -> bool:
    """Whether the entry's archive passes the limits in force now (else it is read and refused
    as any archive, with the archive reader's message)."""
    try:
        _, members, total, largest, ratio, xml = figures.split()
        return (int(members) <= limits.max_members and int(total) <= limits.max_archive
                and int(largest) <= limits.max_archive and float(ratio) <= limits.max_ratio
                and int(xml) <= limits.max_xml)
    except ValueError:
        return False


def _manifest_ok(entry: Path, limits: ArchiveLimits) -> bool | None:
    """True: valid; False: damaged; None: valid, but its archive exceeds today's limits."""
    try:
        lines = (entry / MANIFEST).read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError):
        return False
    if len(lines) < 2 or lines[0] != "wmr-fmu fmu cache 1" or not lines[1].startswith("archive "):
        return False
    for line in lines[2:]:
        size, _, name = line.partition(" ")
        try:
            if os.stat(entry / name).st_size != int(size):
                return False
        except (OSError, ValueError):
            return False
    return True if _within(lines[1], limits) else None


def lookup(root: Path, digest: str) -> Path | None:
    """The valid entry of ``digest`` (touched: used now), or ``None``; a damaged one is removed.
    The archive limits (``WMR_FMU_MAX_*``) are read, as when an archive is opened: an entry
    whose archive exceeds them is not used (the archive is then read, and refused, as any)."""
    limits = ArchiveLimits.from_env()  # (a bad value is refused here too, naming the variable)
    entry = root / digest
    if not entry.is_dir() or not _own(root, 0o002) or not _own(entry, 0o022):
        return None
    ok = _manifest_ok(entry, limits)
    if ok is None:
        return None
    if not ok:
        _remove(entry)
        return None
    with contextlib.suppress(OSError):
        os.utime(entry / MANIFEST)
    return entry


def _own(path: Path, others: int) -> bool:
    """Whether ``path`` belongs to this user and has none of the write bits ``others`` (an entry
    holds a binary this process loads: one another user could have planted is never used)."""
    if not hasattr(os, "getuid"):
        return True
    try:
        st = os.stat(path)
    except OSError:
        return False
    return st.st_uid == os.getuid() and not st.st_mode & others


def _remove(entry: Path) -> None:
    """Rename away first (no process can take a half-removed folder for an entry), then delete."""
    trash = entry.with_name(f"{_TMP_PREFIX}rm-{entry.name[:16]}-{os.getpid()}-{time.monotonic_ns()}")
    try:
        os.rename(entry, trash)
    except OSError:
        return
    shutil.rmtree(trash, ignore_errors=True)


def differs_from(entry: Path, fmu: Path) -> bool:
    """Whether a binary in ``entry`` is not the archive's (CRC-32 of each ``binaries/`` member
    the entry holds): a binary that does not load is the cache's fault only then."""
    import zipfile
    import zlib

    try:
        with zipfile.ZipFile(fmu) as zf:
            for info in zf.infolist():
                if not info.filename.startswith("binaries/") or info.is_dir():
                    continue
                cached = entry / info.filename
                if cached.is_file() and zlib.crc32(cached.read_bytes()) != info.CRC:
                    return True
    except (OSError, zipfile.BadZipFile):
        return False
    return False


def discard(entry: Path) -> None:
    """Remove an entry whose binary does not load although it has its size and is not the
    archive's (:func:`differs_from`): the next use extracts the FMU again."""
    log.warning("removing the damaged cache entry %s (its binary is not the FMU's); extracting "
                "the FMU again", entry)
    _remove(entry)


def store(root: Path, digest: str, archive: CheckedArchive, skip: object) -> Path | None:
    """Extract ``archive`` (already verified) into the entry of ``digest``; the entry (this
    process's or a concurrent one's), or ``None`` when the cache cannot be written."""
    if not _DIGEST.match(digest):
        return None
    entry = root / digest
    try:
        root.mkdir(parents=True, exist_ok=True)
        tmp = root / f"{_TMP_PREFIX}{digest[:16]}-{os.getpid()}-{time.monotonic_ns()}"
        tmp.mkdir(mode=0o700)  # (the entry: this user's alone)
    except OSError as exc:
        log.debug("FMU cache %s not used: %s", root, exc)
        return None
    try:
        archive.extract_all(tmp, skip=skip)  # type: ignore[arg-type]
        lines = ["wmr-fmu fmu cache 1", _figures(archive)]
        for dirpath, _, files in os.walk(tmp):
            for name in sorted(files):
                p = Path(dirpath, name)
                lines.append(f"{p.stat().st_size} {p.relative_to(tmp).as_posix()}")
        (tmp / MANIFEST).write_text("\n".join(lines) + "\n", encoding="utf-8")
        try:
            os.rename(tmp, entry)
        except OSError:  # a concurrent process was first (or a damaged entry is in the way)
            shutil.rmtree(tmp, ignore_errors=True)
            return lookup(root, digest)
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        log.debug("FMU cache %s not used: %s", root, exc)
        return None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    clean(root, keep=digest)
    return entry


def clean(root: Path, keep: str = "") -> int:
    """Remove entries unused for :data:`MAX_AGE_DAYS`, the least recently used beyond
    :data:`MAX_ENTRIES`, and stale temporary folders; the number removed."""
    now = time.time()
    entries: list[tuple[float, Path]] = []
    removed = 0
    try:
        children = list(root.iterdir())
    except OSError:
        return 0
    for child in children:
        try:
            if child.name.startswith(_TMP_PREFIX):
                if now - child.stat().st_mtime > _STALE_TMP_S:
                    shutil.rmtree(child, ignore_errors=True)
                    removed += 1
            elif _DIGEST.match(child.name) and child.name != keep:
                entries.append(((child / MANIFEST).stat().st_mtime, child))
        except OSError:
            continue
    entries.sort(reverse=True)
    for k, (used, entry) in enumerate(entries):
        if now - used > MAX_AGE_DAYS * 86400.0 or k + 1 >= MAX_ENTRIES:
            _remove(entry)
            removed += 1
    return removed
