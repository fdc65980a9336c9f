"""The one checked reader and extractor of zip archives (``.fmu``, ``.ssp``).

Every member the project reads or extracts from an archive goes through :class:`CheckedArchive`
(:func:`open_archive`). Opening an archive checks, before anything is read:

* the number of members and the size of the central directory (both held in memory);
* every member name: refused when it is empty or absolute (``/x``, ``C:x``, ``\\\\server\\x``),
  has a ``..`` component, contains a NUL character, is a symbolic link (Unix mode ``S_IFLNK`` in
  the member's external attributes) or names the same path as another member (``a``, ``./a``) —
  extracting any of these could write outside the extraction folder, follow a link out of it,
  or make it ambiguous which member is used;
* the *declared* sizes: no member and not the whole archive larger than the size limit, no member
  inflating more than the ratio limit relative to its compressed size, no encrypted member.

Reading (:meth:`CheckedArchive.read`, XML members into memory) and extracting
(:meth:`CheckedArchive.extract_all`, :meth:`CheckedArchive.copy_to`) then inflate each member in
64 kB pieces and check the *actual* bytes while streaming, not trusting the header: a member that
inflates beyond what it declares, beyond the limit, or beyond the ratio (counted against the
compressed bytes really read) is stopped at once; its CRC-32 and its length are checked at its
end. Corrupt compressed data, a bad CRC, a truncated archive: one line naming the archive and the
member. So memory and temporary disk stay bounded whatever the archive.

The limits have defaults a user can raise with environment variables (read when an archive is
opened, inherited by sweep workers):

========================== ======= =====================================================
variable                   default what it bounds
========================== ======= =====================================================
``WMR_FMU_MAX_ARCHIVE``    1G      uncompressed bytes of one archive (all members), hence
                                   of one extraction folder and of any one member
``WMR_FMU_MAX_XML``        64M     one XML member read into memory (``modelDescription.xml``,
                                   ``SystemStructure.ssd``, ``.ssv``) and the central directory
``WMR_FMU_MAX_RATIO``      200     uncompressed / compressed size of a member (checked for
                                   members above 1 MiB)
``WMR_FMU_MAX_MEMBERS``    100000  members of one archive
========================== ======= =====================================================

Sizes take a ``K``, ``M`` or ``G`` suffix (powers of 1024). Extraction folders
(:func:`extraction_dir`) are removed when the FMU or run is done, at interpreter exit, by
:func:`remove_all_extractions` before a watchdog ends the process, and — for processes that were
killed or crashed — by the next ``wmr-fmu`` process that extracts anything (folders named
``wmr_fmu_fmu_<pid>_*`` / ``wmr_fmu_ssp_<pid>_*`` whose process no longer exists).
"""

from __future__ import annotations

import atexit
import io
import os
import re
import shutil
import stat
import struct
import tempfile
import zipfile
import zlib
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Any

from .errors import WmrFmuError

CHUNK = 1 << 16
#: Members that inflate to at most this much are not held to the ratio limit (harmless).
RATIO_FLOOR = 1 << 20

_ENV = {
    "max_archive": ("WMR_FMU_MAX_ARCHIVE", "1G"),
    "max_xml": ("WMR_FMU_MAX_XML", "64M"),
    "max_ratio": ("WMR_FMU_MAX_RATIO", "200"),
    "max_members": ("WMR_FMU_MAX_MEMBERS", "100000"),
}
_UNITS = {"": 1, "K": 1 << 10, "M": 1 << 20, "G": 1 << 30}


def _parse_limit(variable: str, text: str, *, size: bool) -> int | float:
    m = re.fullmatch(r"\s*(\d+(?:\.\d+)?)\s*([KMG]?)i?B?\s*", text, re.IGNORECASE) if size else \
        re.fullmatch(r"\s*(\d+(?:\.\d+)?)\s*", text)
    value = float(m.group(1)) * (_UNITS[m.group(2).upper()] if size else 1) if m else 0.0
    if not m or not value > 0:
        raise WmrFmuError(f"environment variable {variable}={text!r}: expected a positive "
                          + ("size in bytes (suffix K, M or G allowed)" if size else "number"))
    return int(value) if size else value


def format_size(n: float) -> str:
    for unit, factor in (("GiB", 1 << 30), ("MiB", 1 << 20), ("kiB", 1 << 10)):
        if n >= factor:
            return f"{n / factor:.4g} {unit}"
    return f"{int(n)} bytes"


@dataclass(frozen=True)
class ArchiveLimits:
    """Bounds on what an archive may make the process hold in memory or write to disk."""

    max_archive: int = 1 << 30
    max_xml: int = 64 << 20
    max_ratio: float = 200.0
    max_members: int = 100_000

    @classmethod
    def from_env(cls) -> ArchiveLimits:
        values: dict[str, Any] = {}
        for field, (variable, default) in _ENV.items():
            text = os.environ.get(variable, default)
            values[field] = _parse_limit(variable, text, size=field != "max_ratio")
        return cls(**values)


def unsafe_reason(info: zipfile.ZipInfo) -> str | None:
    """Why a member must not be extracted, or None when its name and type are safe."""
    name = info.filename.replace("\\", "/")
    if "\x00" in name:
        return "NUL character in its name"
    if name.startswith("/") or re.match(r"^[A-Za-z]:", name):
        return "absolute path"
    if ".." in PurePosixPath(name).parts:
        return "'..' in its path"
    if not PurePosixPath(name).parts:
        return "empty name"
    mode = info.external_attr >> 16
    if stat.S_ISLNK(mode):
        return "symbolic link"
    return None


def check_archive_members(members: Iterable[zipfile.ZipInfo], archive: Path | str,
                          where: str | None = None) -> None:
    """Raise :class:`WmrFmuError` for the first unsafe or duplicated member name."""
    prefix = f"{where}: " if where else ""
    seen: set[str] = set()
    for info in members:
        reason = unsafe_reason(info)
        # the path it would be extracted to ('./a', 'a' and 'a\\' are one file)
        key = "/".join(PurePosixPath(info.filename.replace("\\", "/")).parts)
        if reason is None and key in seen:
            reason = "a second member with that path"
        if reason is not None:
            raise WmrFmuError(
                f"{prefix}{archive}: unsafe archive member {info.filename!r} ({reason}); "
                "nothing was extracted"
            )
        seen.add(key)


def _entries_in_directory(path: Path) -> tuple[int, int] | None:
    """(members, central directory bytes) from the end record, before zipfile reads it all."""
    try:
        with open(path, "rb") as f:
            end = zipfile._EndRecData(f)  # type: ignore[attr-defined]  # stable since Python 2
    except (OSError, struct.error, zipfile.BadZipFile):
        return None
    if not end:
        return None
    return int(end[zipfile._ECD_ENTRIES_TOTAL]), int(end[zipfile._ECD_SIZE])  # type: ignore[attr-defined]


class CheckedArchive:
    """An archive opened for bounded reading and extraction (see the module)."""

    def __init__(self, path: Path | str, *, kind: str = "archive", where: str | None = None,
                 limits: ArchiveLimits | None = None) -> None:
        self.path = Path(path)
        self.kind = kind
        self.label = f"{where}: {self.path}" if where else str(self.path)
        self.limits = limits if limits is not None else ArchiveLimits.from_env()
        self._inflated = 0  # actual bytes produced so far by this archive
        lim = self.limits
        try:
            file_size = self.path.stat().st_size
        except OSError as exc:
            raise WmrFmuError(f"{self.label}: cannot read the {kind} ({exc.strerror or exc})") from None
        if file_size > lim.max_archive:
            raise WmrFmuError(f"{self.label}: the {kind} file is {format_size(file_size)}, more "
                              f"than the limit of {format_size(lim.max_archive)} (raise it with "
                              "WMR_FMU_MAX_ARCHIVE); nothing was extracted")
        counts = _entries_in_directory(self.path)
        if counts is not None and counts[0] > lim.max_members:
            raise WmrFmuError(f"{self.label}: {kind} has {counts[0]:,} members, more than the "
                              f"limit of {lim.max_members:,} (WMR_FMU_MAX_MEMBERS); nothing was "
                              "extracted")
        if counts is not None and counts[1] > lim.max_xml:
            raise WmrFmuError(f"{self.label}: {kind}'s central directory is "
                              f"{format_size(counts[1])}, more than the limit of "
                              f"{format_size(lim.max_xml)} (WMR_FMU_MAX_XML); nothing was extracted")
        try:
            self._zf = zipfile.ZipFile(self.path)
            self._raw = open(self.path, "rb")  # noqa: SIM115 - closed in close()
        except (zipfile.BadZipFile, OSError, ValueError, EOFError, struct.error) as exc:
            raise WmrFmuError(f"{where}: unreadable {kind} {self.path} (not a zip archive: "
                              f"{_one_line(exc)})" if where else
                              f"{self.path}: not a readable {kind} (zip): {_one_line(exc)}") from None
        try:
            self._infos = self._zf.infolist()
            if len(self._infos) > lim.max_members:
                raise WmrFmuError(f"{self.label}: {kind} has {len(self._infos):,} members, more "
                                  f"than the limit of {lim.max_members:,} (WMR_FMU_MAX_MEMBERS)")
            check_archive_members(self._infos, self.path, where)
            self._by_name = {i.filename: i for i in self._infos}
            self._check_declared()
        except BaseException:
            self.close()
            raise

    # -- checks on the headers ------------------------------------------------------------

    def _member_error(self, info: zipfile.ZipInfo, what: str) -> WmrFmuError:
        return WmrFmuError(f"{self.label}: member {info.filename!r}: {what}")

    def _check_declared(self) -> None:
        lim = self.limits
        total = 0
        for info in self._infos:
            if info.flag_bits & 0x1:
                raise self._member_error(info, "encrypted members are not supported")
            if info.file_size > lim.max_archive:
                raise self._member_error(
                    info, f"declares {format_size(info.file_size)} uncompressed, more than the "
                    f"limit of {format_size(lim.max_archive)} (raise it with WMR_FMU_MAX_ARCHIVE); "
                    "nothing was extracted")
            if (info.file_size > RATIO_FLOOR
                    and info.file_size > lim.max_ratio * max(info.compress_size, 1)):
                raise self._member_error(
                    info, f"declares {format_size(info.file_size)} from "
                    f"{format_size(info.compress_size)} compressed, a ratio above the limit of "
                    f"{lim.max_ratio:g} (raise it with WMR_FMU_MAX_RATIO); nothing was extracted")
            total += info.file_size
        if total > lim.max_archive:
            raise WmrFmuError(
                f"{self.label}: {self.kind} declares {format_size(total)} uncompressed in "
                f"{len(self._infos)} members, more than the limit of "
                f"{format_size(lim.max_archive)} (raise it with WMR_FMU_MAX_ARCHIVE); nothing was "
                "extracted")

    # -- streaming ------------------------------------------------------------------------

    def _pieces(self, info: zipfile.ZipInfo) -> Iterator[tuple[bytes, int]]:
        """(inflated piece, compressed bytes read so far) — raw, unchecked."""
        f = self._raw
        f.seek(info.header_offset)
        header = f.read(30)
        if len(header) < 30 or header[:4] != b"PK\x03\x04":
            raise self._member_error(info, "corrupt archive (no local header where the central "
                                     "directory says)")
        n, m = struct.unpack("<HH", header[26:30])
        f.seek(info.header_offset + 30 + n + m)
        left = info.compress_size
        read = 0
        if info.compress_type == zipfile.ZIP_STORED:
            while left > 0:
                piece = f.read(min(CHUNK, left))
                if not piece:
                    raise self._member_error(info, "the archive is truncated")
                left -= len(piece)
                read += len(piece)
                yield piece, read
            return
        if info.compress_type == zipfile.ZIP_DEFLATED:
            d = zlib.decompressobj(-15)
            pending = b""
            while not d.eof:
                if not pending:
                    if left <= 0:
                        raise self._member_error(info, "corrupt compressed data (ends early)")
                    pending = f.read(min(CHUNK, left))
                    if not pending:
                        raise self._member_error(info, "the archive is truncated")
                    left -= len(pending)
                    read += len(pending)
                out = d.decompress(pending, CHUNK)
                pending = d.unconsumed_tail
                if out:
                    yield out, read
            return
        # other methods (bzip2, lzma): zipfile's own reader; ratio against the declared size
        try:
            with self._zf.open(info) as src:
                while True:
                    piece = src.read(CHUNK)
                    if not piece:
                        return
                    yield piece, info.compress_size
        except WmrFmuError:
            raise
        except Exception as exc:  # each decompressor has its own errors (LZMAError, OSError, ...)
            raise self._member_error(
                info, f"corrupt or unsupported compressed data (method {info.compress_type}: "
                f"{_one_line(exc)})") from None

    def stream(self, name: str, cap: int | None = None, cap_hint: str = "") -> Iterator[bytes]:
        """The inflated bytes of one member, checked while they stream (see the module)."""
        info = self._info(name)
        lim = self.limits
        cap = lim.max_archive if cap is None else cap
        if info.file_size > cap:
            raise self._member_error(
                info, f"declares {format_size(info.file_size)} uncompressed, more than the limit "
                f"of {format_size(cap)}{cap_hint}")
        out = 0
        crc = 0
        try:
            for piece, read in self._pieces(info):
                out += len(piece)
                if out > info.file_size:
                    raise self._member_error(
                        info, f"inflates to more than the {info.file_size:,} bytes it declares "
                        "(corrupt or hostile archive); stopped")
                if out > cap:
                    raise self._member_error(
                        info, f"inflates beyond the limit of {format_size(cap)}{cap_hint}; "
                        "stopped")
                if self._inflated + out > lim.max_archive:
                    raise WmrFmuError(
                        f"{self.label}: {self.kind} inflates beyond the limit of "
                        f"{format_size(lim.max_archive)} (raise it with WMR_FMU_MAX_ARCHIVE); "
                        f"stopped in member {info.filename!r}")
                if out > RATIO_FLOOR and out > lim.max_ratio * max(read, 1):
                    raise self._member_error(
                        info, f"inflates {format_size(out)} from {format_size(read)} compressed, "
                        f"a ratio above the limit of {lim.max_ratio:g} (raise it with "
                        "WMR_FMU_MAX_RATIO); stopped")
                crc = zlib.crc32(piece, crc)
                yield piece
        except (zlib.error, zipfile.BadZipFile, EOFError, NotImplementedError, RuntimeError,
                ValueError) as exc:
            raise self._member_error(info, f"corrupt compressed data ({_one_line(exc)})") from None
        except OSError as exc:
            raise self._member_error(info, f"cannot read it ({_one_line(exc)})") from None
        if out != info.file_size:
            raise self._member_error(info, f"holds {out:,} bytes but declares {info.file_size:,} "
                                     "(corrupt archive)")
        if crc != info.CRC:
            raise self._member_error(info, "bad CRC-32 (corrupt archive)")
        self._inflated += out

    # -- the operations -------------------------------------------------------------------

    def _info(self, name: str) -> zipfile.ZipInfo:
        try:
            return self._by_name[name]
        except KeyError:
            raise KeyError(name) from None

    def names(self) -> list[str]:
        return [i.filename for i in self._infos]

    def infolist(self) -> list[zipfile.ZipInfo]:
        return list(self._infos)

    def __contains__(self, name: object) -> bool:
        return name in self._by_name

    def read(self, name: str) -> bytes:
        """One (XML) member into memory, at most ``WMR_FMU_MAX_XML`` bytes; KeyError if absent."""
        hint = " for a member read into memory (raise it with WMR_FMU_MAX_XML)"
        return b"".join(self.stream(name, self.limits.max_xml, hint))

    def verify_all(self) -> None:
        """Inflate every member and check it (sizes, ratio, CRC) without keeping anything."""
        for info in self._infos:
            for _ in self.stream(info.filename):
                pass

    def copy_to(self, name: str, target: Path) -> None:
        """Stream one member into a file (removed again when the member is refused)."""
        try:
            with open(target, "wb") as dst:
                for piece in self.stream(name):
                    dst.write(piece)
        except BaseException:
            target.unlink(missing_ok=True)
            raise

    def extract_all(self, dest: Path, skip: Callable[[str], bool] | None = None) -> None:
        """Every member (but those ``skip`` names) into ``dest`` (which the caller removes if
        this raises)."""
        for info in self._infos:
            if skip is not None and skip(info.filename):
                continue
            target = dest.joinpath(*PurePosixPath(info.filename.replace("\\", "/")).parts)
            if info.is_dir():
                target.mkdir(parents=True, exist_ok=True)
                continue
            target.parent.mkdir(parents=True, exist_ok=True)
            self.copy_to(info.filename, target)

    def close(self) -> None:
        for handle in ("_zf", "_raw"):
            obj = getattr(self, handle, None)
            if obj is not None:
                obj.close()

    def __enter__(self) -> CheckedArchive:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_archive(path: Path | str, *, kind: str = "archive", where: str | None = None,
                 limits: ArchiveLimits | None = None) -> CheckedArchive:
    """Open ``path`` for checked reading (a one-line :class:`WmrFmuError` if it is unsafe)."""
    return CheckedArchive(path, kind=kind, where=where, limits=limits)


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text if text else type(exc).__name__


# --------------------------------------------------------------------------- model descriptions

_C_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def model_description_xml(archive: CheckedArchive) -> bytes:
    """The checked bytes of ``modelDescription.xml``; refused when it has a DTD (entities)."""
    from lxml import etree

    try:
        data = archive.read("modelDescription.xml")
    except KeyError:
        raise WmrFmuError(f"{archive.label}: no modelDescription.xml in the FMU") from None
    parser = etree.XMLParser(resolve_entities=False, no_network=True, load_dtd=False)
    try:
        tree = etree.parse(io.BytesIO(data), parser)
    except etree.XMLSyntaxError as exc:
        raise WmrFmuError(f"{archive.label}: modelDescription.xml is not well-formed XML: "
                          f"{_one_line(exc)}") from None
    if tree.docinfo.internalDTD is not None or tree.docinfo.doctype:
        raise WmrFmuError(f"{archive.label}: modelDescription.xml has a DOCTYPE (entity "
                          "declarations are not allowed in an FMU's model description)")
    return data


def read_model_description(path: Path | str, where: str | None = None, *,
                           validate: bool = False, verify: bool = False) -> Any:
    """fmpy's model description of an FMU, read through the checked reader.

    ``verify`` also inflates and checks every other member (a corrupt FMU is refused now rather
    than at extraction). The modelIdentifier of the co-simulation interface must be a plain C
    identifier (FMI 2.0): it names the binary, and a ``/`` or ``..`` in it would load one from
    outside the extraction folder.
    """
    from fmpy import read_model_description as fmpy_read

    with open_archive(path, kind="FMU", where=where) as archive:
        data = model_description_xml(archive)
        if verify:
            archive.verify_all()
        label = archive.label
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_STORED) as zf:
        zf.writestr("modelDescription.xml", data)
    buffer.seek(0)
    try:
        md = fmpy_read(buffer, validate=validate)
    except Exception as exc:
        raise WmrFmuError(f"{label}: unreadable FMU: {_one_line(exc)}") from None
    for interface in (getattr(md, "coSimulation", None), getattr(md, "modelExchange", None)):
        if interface is None:
            continue
        identifier = interface.modelIdentifier
        if not isinstance(identifier, str) or not _C_IDENTIFIER.fullmatch(identifier):
            raise WmrFmuError(
                f"{label}: modelIdentifier {identifier!r} is not a plain C identifier (FMI 2.0: "
                "letters, digits and _, not starting with a digit); the FMU is refused")
    return md


# --------------------------------------------------------------------------- extraction folders

_SAFE_PATH = re.compile(r"^[A-Za-z0-9_./-]+$")
_EXTRACTION_NAME = re.compile(r"^wmr_fmu_(?:fmu|ssp)_(\d+)_")
_LIVE_EXTRACTIONS: set[Path] = set()
_STALE_SWEPT: list[bool] = []


def safe_temp_dir(prefix: str) -> Path:
    """A fresh temporary directory whose absolute path pythonfmu can handle."""
    for base in (None, "/tmp", "/var/tmp"):
        if base is not None and not Path(base).is_dir():
            continue
        d = Path(tempfile.mkdtemp(prefix=prefix, dir=base)).resolve()
        if _SAFE_PATH.match(str(d)):
            return d
        shutil.rmtree(d, ignore_errors=True)
    raise WmrFmuError(
        "no temporary directory with a plain ASCII path to extract FMUs into; "
        "set TMPDIR to one (letters, digits, _ . / - only)"
    )


def _process_exists(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, ValueError):
        return True
    return True


def remove_stale_extractions() -> int:
    """Delete extraction folders of processes that no longer exist (killed, crashed)."""
    removed = 0
    bases = {Path(tempfile.gettempdir())} | {Path(p) for p in ("/tmp", "/var/tmp")}
    for base in bases:
        try:
            candidates = list(base.glob("wmr_fmu_*_*_*"))
        except OSError:
            continue
        for d in candidates:
            m = _EXTRACTION_NAME.match(d.name)
            if m and d.is_dir() and not d.is_symlink() and not _process_exists(int(m.group(1))):
                shutil.rmtree(d, ignore_errors=True)
                removed += 1
    return removed


def extraction_dir(kind: str) -> Path:
    """A fresh extraction folder (``kind``: ``fmu`` or ``ssp``), removed at exit at the latest."""
    if not _STALE_SWEPT:
        _STALE_SWEPT.append(True)
        remove_stale_extractions()
        atexit.register(remove_all_extractions)
    d = safe_temp_dir(f"wmr_fmu_{kind}_{os.getpid()}_")
    _LIVE_EXTRACTIONS.add(d)
    return d


def remove_extraction(d: Path) -> None:
    shutil.rmtree(d, ignore_errors=True)
    _LIVE_EXTRACTIONS.discard(d)


def remove_all_extractions() -> None:
    """Remove every extraction folder of this process (at exit, or before ``os._exit``)."""
    for d in list(_LIVE_EXTRACTIONS):
        remove_extraction(d)
