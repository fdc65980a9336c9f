"""Checks on zip archives (``.fmu``, ``.ssp``) before anything is extracted from them.

A member is refused when its name is absolute (``/x``, ``C:x``, ``\\\\server\\x``), has a ``..``
component, contains a NUL character, or when it is a symbolic link (Unix mode ``S_IFLNK`` in
the member's external attributes): extracting any of these could write outside the extraction
folder, or make a later write follow a link out of it. The error names the archive and the
member and says that nothing was extracted.
"""

from __future__ import annotations

import re
import stat
import zipfile
from collections.abc import Iterable
from pathlib import Path, PurePosixPath

from .errors import WmrFmuError


def unsafe_reason(info: zipfile.ZipInfo) -> str | None:
    """Why a member must not be extracted, or None when it is safe."""
    name = info.filename.replace("\\", "/")
    if "\x00" in name:
        return "NUL character in its name"
    if name.startswith("/") or re.match(r"^[A-Za-z]:", name):
        return "absolute path"
    if ".." in PurePosixPath(name).parts:
        return "'..' in its path"
    mode = info.external_attr >> 16
    if stat.S_ISLNK(mode):
        return "symbolic link"
    return None


def check_archive_members(members: Iterable[zipfile.ZipInfo], archive: Path | str,
                          where: str | None = None) -> None:
    """Raise :class:`WmrFmuError` for the first unsafe member (see the module)."""
    for info in members:
        reason = unsafe_reason(info)
        if reason is not None:
            prefix = f"{where}: " if where else ""
            raise WmrFmuError(
                f"{prefix}{archive}: unsafe archive member {info.filename!r} ({reason}); "
                "nothing was extracted"
            )
