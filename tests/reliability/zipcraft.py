"""Hand-made zip archives for the archive tests: any member name, declared size, CRC or method.

:func:`write_zip` writes the local headers, data and central directory itself, so a test can
declare sizes and CRCs that do not match the data (Python's :mod:`zipfile` always writes true
ones). :func:`raw_members` takes the members of an existing archive with their compressed bytes
unchanged, and :func:`zero_bomb` makes a deflate stream that inflates to many zeros from a small,
repeated piece (no compression work: a bomb of hundreds of MB costs a few ms to write and a few
hundred kB of disk).
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Iterable
from dataclasses import dataclass, replace
from pathlib import Path

SYMLINK_ATTR = 0o120777 << 16
STORED, DEFLATED = 0, 8


@dataclass(frozen=True)
class RawMember:
    """One member: its name, method and compressed bytes (``data`` may be a list of pieces)."""

    name: str
    data: bytes | tuple[bytes, ...]
    crc: int
    file_size: int  # declared uncompressed size
    method: int = DEFLATED
    external_attr: int = 0o644 << 16
    compress_size: int | None = None  # declared; None: the true length of data

    @property
    def pieces(self) -> tuple[bytes, ...]:
        return self.data if isinstance(self.data, tuple) else (self.data,)

    @property
    def true_compress_size(self) -> int:
        return sum(len(p) for p in self.pieces)

    def with_(self, **changes: object) -> RawMember:
        return replace(self, **changes)  # type: ignore[arg-type]


def member(name: str, payload: bytes, method: int = DEFLATED, **kw: object) -> RawMember:
    """A member holding ``payload`` (compressed with raw deflate unless stored)."""
    if method == DEFLATED:
        c = zlib.compressobj(6, zlib.DEFLATED, -15)
        data = c.compress(payload) + c.flush()
    else:
        data = payload
    return RawMember(name, data, zlib.crc32(payload), len(payload), method, **kw)  # type: ignore[arg-type]


def raw_members(path: Path) -> list[RawMember]:
    """The members of a zip file with their compressed data as stored."""
    import zipfile

    out = []
    with zipfile.ZipFile(path) as zf, open(path, "rb") as f:
        for info in zf.infolist():
            f.seek(info.header_offset)
            header = f.read(30)
            n, m = struct.unpack("<HH", header[26:30])
            f.seek(info.header_offset + 30 + n + m)
            out.append(RawMember(info.filename, f.read(info.compress_size), info.CRC,
                                 info.file_size, info.compress_type, info.external_attr))
    return out


def repeated(name: str, chunk: bytes, count: int) -> RawMember:
    """A deflated member that inflates to ``chunk`` repeated ``count`` times, truthfully declared.

    The chunk is compressed once and its compressed piece repeated (a full flush makes it
    byte-aligned and free of history), so even a multi-GB member costs milliseconds to write."""
    c = zlib.compressobj(9, zlib.DEFLATED, -15)
    piece = c.compress(chunk) + c.flush(zlib.Z_FULL_FLUSH)
    tail = zlib.compressobj(9, zlib.DEFLATED, -15).flush()  # an empty final block
    crc = 0
    for _ in range(count):
        crc = zlib.crc32(chunk, crc)
    return RawMember(name, (piece,) * count + (tail,), crc, len(chunk) * count)


def zero_bomb(name: str, size_mib: int) -> RawMember:
    """A member that inflates to ``size_mib`` MiB of zeros from about 1 kB per MiB."""
    return repeated(name, bytes(1 << 20), size_mib)


def write_zip(path: Path, members: Iterable[RawMember], truncate_at: int | None = None) -> Path:
    """Write ``members`` as a zip archive (declared sizes and CRCs as given, no zip64)."""
    central = bytearray()
    count = 0
    with open(path, "wb") as f:
        for m in members:
            name = m.name.encode("utf-8", "surrogateescape")
            flags = 0x800  # names in UTF-8
            csize = m.true_compress_size if m.compress_size is None else m.compress_size
            offset = f.tell()
            f.write(struct.pack("<4sHHHHHIIIHH", b"PK\x03\x04", 20, flags, m.method, 0, 0x21,
                                m.crc & 0xFFFFFFFF, csize & 0xFFFFFFFF,
                                m.file_size & 0xFFFFFFFF, len(name), 0))
            f.write(name)
            for piece in m.pieces:
                f.write(piece)
            central += struct.pack("<4sHHHHHHIIIHHHHHII", b"PK\x01\x02", 0x031E, 20, flags,
                                   m.method, 0, 0x21, m.crc & 0xFFFFFFFF, csize & 0xFFFFFFFF,
                                   m.file_size & 0xFFFFFFFF, len(name), 0, 0, 0, 0,
                                   m.external_attr & 0xFFFFFFFF, offset)
            central += name
            count += 1
        cd_offset = f.tell()
        f.write(central)
        f.write(struct.pack("<4sHHHHIIH", b"PK\x05\x06", 0, 0, count, count, len(central),
                            cd_offset, 0))
        if truncate_at is not None:
            f.truncate(truncate_at)
    return path
