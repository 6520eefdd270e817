"""A stills zip, read within bounds: member count, each member's size and ratio, the total inflated.

The checks use the zip's directory alone before anything is inflated, and reading a member stops at
its declared size, so a zip bomb costs what its directory says and no more. These helpers are small
on purpose: a shared zip-safety module can replace them (same three calls).
"""

from __future__ import annotations

import lzma
import re
import zipfile
import zlib
from os import PathLike

from shadowgt import settings as cfg
from shadowgt.errors import FootageError

ZIP_METHODS = {zipfile.ZIP_STORED: "stored", zipfile.ZIP_DEFLATED: "deflate", zipfile.ZIP_BZIP2: "bzip2",
               zipfile.ZIP_LZMA: "LZMA"}
"""Compression methods Python's zipfile reads."""
_JUNK = re.compile(r"(?:^|/)(?:__MACOSX/|\.[^/]*$|Thumbs\.db$|desktop\.ini$)", re.IGNORECASE)
"""Directory entries, macOS resource forks, hidden files and Windows' thumbnails are skipped."""
_READ_CHUNK_BYTES = 1 << 20


def open_zip(path: str | PathLike) -> zipfile.ZipFile:
    """The zip at ``path``; FootageError naming ``file`` when it is not a readable one (a truncated
    upload loses the central directory, at the zip's end)."""
    try:
        return zipfile.ZipFile(path)
    except (zipfile.BadZipFile, zipfile.LargeZipFile, OSError, ValueError, EOFError, NotImplementedError) as e:
        raise FootageError("file", f"not a readable zip file (truncated or corrupt: {type(e).__name__}): "
                                   "upload it again, whole") from None


def zip_members(zf: zipfile.ZipFile, archive_bytes: int, *, max_members: int | None = None,
                max_member_bytes: int | None = None, max_ratio: float | None = None,
                max_total_bytes: int | None = None) -> list[zipfile.ZipInfo]:
    """The zip's members worth reading (junk skipped), checked from its directory alone.

    The limits default to the settings ``FOOTAGE_MAX_STILLS``, ``FOOTAGE_MAX_STILL_BYTES``,
    ``FOOTAGE_MAX_ZIP_RATIO`` and ``FOOTAGE_MAX_STILLS_BYTES``.

    Raises
    ------
    FootageError
        Naming ``file`` (and the member): too many members, one too big or inflating more than
        ``max_ratio`` : 1, one running past the archive's end, encrypted, an unreadable method, or
        all of them together more than ``max_total_bytes`` uncompressed.
    """
    max_members = cfg.FOOTAGE_MAX_STILLS if max_members is None else max_members
    max_member_bytes = cfg.FOOTAGE_MAX_STILL_BYTES if max_member_bytes is None else max_member_bytes
    max_ratio = cfg.FOOTAGE_MAX_ZIP_RATIO if max_ratio is None else max_ratio
    max_total_bytes = cfg.FOOTAGE_MAX_STILLS_BYTES if max_total_bytes is None else max_total_bytes
    infos = [i for i in zf.infolist() if not i.is_dir() and not _JUNK.search(i.filename)]
    if len(infos) > max_members:
        raise FootageError("file", f"the zip holds {len(infos)} files; at most {max_members} stills")
    total = 0
    for info in infos:
        name = info.filename[:200]
        if info.compress_type not in ZIP_METHODS:
            raise FootageError("file", f"{name} uses zip compression method {info.compress_type}, which is not read "
                                       f"here: use {', '.join(ZIP_METHODS.values())}")
        if info.flag_bits & 0x1:
            raise FootageError("file", f"{name} is encrypted: zip the stills without a password")
        if info.file_size > max_member_bytes:
            raise FootageError("file", f"{name} is {info.file_size} bytes uncompressed; a still may have at most "
                                       f"{max_member_bytes}")
        if info.file_size > max_ratio * max(info.compress_size, 1):
            raise FootageError("file", f"{name} inflates {info.compress_size} bytes to {info.file_size} (over "
                                       f"{max_ratio:g}:1): not a still, a zip bomb")
        if info.header_offset + info.compress_size > archive_bytes:
            raise FootageError("file", f"{name} runs past the end of the zip (truncated): upload it again, whole")
        total += info.file_size
        if total > max_total_bytes:
            raise FootageError("file", f"the stills add up to more than {max_total_bytes} bytes uncompressed")
    return infos


def read_member(zf: zipfile.ZipFile, info: zipfile.ZipInfo) -> bytes:
    """A member's bytes, inflated no further than its declared size and checked against its CRC.

    Raises
    ------
    FootageError
        Naming ``file`` and the member when its data is corrupt, truncated or inflates past its size.
    """
    name = info.filename[:200]
    parts, n = [], 0
    try:
        with zf.open(info) as f:
            while block := f.read(_READ_CHUNK_BYTES):
                n += len(block)
                if n > info.file_size:
                    raise FootageError("file", f"{name} inflates past its declared {info.file_size} bytes")
                parts.append(block)
    except FootageError:
        raise
    except (zipfile.BadZipFile, zlib.error, lzma.LZMAError, EOFError, OSError, RuntimeError, ValueError,
            NotImplementedError) as e:
        # BadZipFile: a bad CRC or local header; EOFError: data cut short; OSError: bzip2's errors.
        raise FootageError("file", f"{name} cannot be read from the zip ({type(e).__name__}: "
                                   f"{str(e)[:200]})") from None
    return b"".join(parts)
