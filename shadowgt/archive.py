"""Uploaded zip archives, read within bounds: one set of rules for every zip the service takes.

A zip's central directory says, for each member, its method, its compressed
and uncompressed sizes and where its data lies; all of it is the uploader's to
choose. :func:`safe_members` checks the directory alone, before anything is
inflated, against a :class:`ZipLimits`: a method Python reads, no encryption, a
member within ``max_member_bytes`` and ``max_ratio`` (uncompressed ÷
compressed: a zip bomb is about 1000:1, a PNG or JPEG about 1:1, an all-zero
mask PNG about 35:1), its data inside the archive, at most ``max_members``
members and all of them within ``max_total_bytes``. Reading then never trusts
the directory either: :func:`read_bounded` (into memory) and
:func:`extract_bounded` (streamed to a file, a megabyte at a time) stop at the
declared size and check the CRC, so a member that inflates past what it
declared, or whose data is corrupt, is an :class:`ArchiveError` naming it.

Used by the predictions of ``POST /v1/jobs/{id}/evaluate``
(:mod:`shadowgt.evaluation`) and by footage (``POST /v1/jobs/{id}/footage``);
a caller adds its own name rules (``000000.png``) on top.
"""

from __future__ import annotations

import lzma
import os
import re
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO, Iterator

ZIP_METHODS = {zipfile.ZIP_STORED: "stored", zipfile.ZIP_DEFLATED: "deflate", zipfile.ZIP_BZIP2: "bzip2",
               zipfile.ZIP_LZMA: "LZMA"}
"""Compression methods read (Python's zipfile reads these and no others)."""
IGNORED_MEMBER = re.compile(r"(?:^|/)(?:__MACOSX/|\.[^/]*$)")
"""macOS resource forks and hidden files (``.DS_Store``): skipped, as directory entries are."""
READ_CHUNK_BYTES = 1 << 20
"""Inflated bytes read (and written) at a time."""


class ArchiveError(ValueError):
    """A zip (``name`` is the upload's label) or a member of it (``name`` is the member's name,
    clipped to 200 characters) that breaks a rule; ``msg`` says which, in the uploader's terms."""

    def __init__(self, name: str, msg: str):
        super().__init__(f"{name}: {msg}" if name else msg)
        self.name, self.msg = name, msg

    def __reduce__(self):
        return type(self), (self.name, self.msg)


@dataclass(frozen=True)
class ZipLimits:
    """What one upload's zip may hold. Sizes in bytes (uncompressed unless named otherwise)."""

    max_member_bytes: int
    """Largest member."""
    max_ratio: float
    """Largest uncompressed ÷ compressed size of one member."""
    max_total_bytes: int
    """Largest sum of the members' sizes: what reading the whole zip inflates."""
    max_members: int = 100_000
    """Most members (directory entries and ignored files not counted)."""
    what: str = "members"
    """What the members are, for the messages (``"masks"``, ``"frames"``)."""


def open_zip(source: str | os.PathLike | BinaryIO, label: str) -> zipfile.ZipFile:
    """The zip in ``source`` (a path or a binary file); ArchiveError naming ``label`` when it is not one.

    A truncated upload loses the zip's central directory, which is at its end: that is caught here.
    """
    try:
        return zipfile.ZipFile(source)
    except (zipfile.BadZipFile, zipfile.LargeZipFile, OSError, ValueError, EOFError, NotImplementedError) as e:
        raise ArchiveError(label, f"is not a readable zip file (truncated or corrupt: {type(e).__name__})") from None


def archive_size(f: BinaryIO) -> int:
    """Bytes of a seekable binary file (an upload), leaving it at its start."""
    f.seek(0, os.SEEK_END)
    size = f.tell()
    f.seek(0)
    return size


def safe_members(zf: zipfile.ZipFile, limits: ZipLimits, archive_bytes: int | None = None
                 ) -> Iterator[zipfile.ZipInfo]:
    """The zip's members, each checked from the directory alone (nothing is inflated).

    Directory entries and :data:`IGNORED_MEMBER` names are skipped. A member must
    use a method of :data:`ZIP_METHODS`, not be encrypted, stay within
    ``limits.max_member_bytes`` and ``limits.max_ratio``, and lie inside the
    archive (when ``archive_bytes`` is given); the members together must stay
    within ``limits.max_members`` and ``limits.max_total_bytes``. A generator: a
    caller checking names as it goes sees the first bad member first.

    Raises
    ------
    ArchiveError
        Naming the member and the rule.
    """
    total = count = 0
    for info in zf.infolist():
        if info.is_dir() or IGNORED_MEMBER.search(info.filename):
            continue
        name = info.filename[:200]
        if info.compress_type not in ZIP_METHODS:
            raise ArchiveError(name, f"{name} uses zip compression method {info.compress_type}, which is not "
                                     f"read here: use {', '.join(ZIP_METHODS.values())}")
        if info.flag_bits & 0x1:
            raise ArchiveError(name, f"{name} is encrypted")
        if info.file_size > limits.max_member_bytes:
            raise ArchiveError(name, f"{name} is {info.file_size} bytes uncompressed; at most {limits.max_member_bytes}")
        if info.file_size > limits.max_ratio * max(info.compress_size, 1):
            raise ArchiveError(name, f"{name} inflates {info.compress_size} bytes to {info.file_size} "
                                     f"(over {limits.max_ratio:g}:1): a zip bomb, not {limits.what}")
        if archive_bytes is not None and info.header_offset + info.compress_size > archive_bytes:
            raise ArchiveError(name, f"{name} runs past the end of the zip (truncated)")
        count += 1
        if count > limits.max_members:
            raise ArchiveError(name, f"more than {limits.max_members} {limits.what} in the zip")
        total += info.file_size
        if total > limits.max_total_bytes:
            raise ArchiveError(name, f"the {limits.what} add up to more than {limits.max_total_bytes} bytes "
                                     "uncompressed")
        yield info


def iter_inflated(zf: zipfile.ZipFile, info: zipfile.ZipInfo, max_bytes: int) -> Iterator[bytes]:
    """A member's bytes, :data:`READ_CHUNK_BYTES` at a time, at most ``min(declared size, max_bytes)``
    in all, its CRC checked at the end (zipfile does that once the declared size is read).

    Raises
    ------
    ArchiveError
        Naming the member when its data is corrupt (deflate, bzip2 or LZMA), truncated,
        fails its CRC, or inflates past its declared size.
    """
    name = info.filename[:200]
    bound = min(info.file_size, max_bytes)
    try:
        with zf.open(info) as f:
            n = 0
            while True:
                block = f.read(READ_CHUNK_BYTES)
                if not block:
                    break
                n += len(block)
                if n > bound:
                    raise ArchiveError(name, f"{name} inflates past its declared {info.file_size} bytes")
                yield block
    except ArchiveError:
        raise
    except zlib.error as e:
        raise ArchiveError(name, f"{name}: corrupt deflate data ({e})") from None
    except lzma.LZMAError as e:
        raise ArchiveError(name, f"{name}: corrupt LZMA data ({e})") from None
    except (zipfile.BadZipFile, EOFError, OSError, RuntimeError, ValueError, NotImplementedError) as e:
        # BadZipFile: a bad CRC or local header; EOFError: data cut short; OSError: bzip2's errors.
        # (A failed write of extract_bounded is raised in its own frame, not here.)
        raise ArchiveError(name, f"{name} cannot be read from the zip ({type(e).__name__}: {str(e)[:200]})") from None


def read_bounded(zf: zipfile.ZipFile, info: zipfile.ZipInfo, max_bytes: int) -> bytes:
    """A member's bytes in memory, at most ``max_bytes``, checked against its CRC (see :func:`iter_inflated`)."""
    return b"".join(iter_inflated(zf, info, max_bytes))


def check_bounded(zf: zipfile.ZipFile, info: zipfile.ZipInfo, max_bytes: int) -> int:
    """Inflate a member once and throw the bytes away, checking its CRC; how many bytes it holds."""
    return sum(len(b) for b in iter_inflated(zf, info, max_bytes))


def extract_bounded(zf: zipfile.ZipFile, info: zipfile.ZipInfo, dest: Path | str, max_bytes: int) -> int:
    """Stream a member into the file ``dest`` (created or replaced), a block at a time; its bytes.

    Memory stays at one block whatever the member's size. ``dest`` is removed when
    the member turns out bad or the write fails.

    Raises
    ------
    ArchiveError
        As :func:`iter_inflated`.
    OSError
        The write failed (a full disk: ``errno.ENOSPC``); the caller decides what that answers.
    """
    dest = Path(dest)
    n = 0
    try:
        with open(dest, "wb") as out:
            for block in iter_inflated(zf, info, max_bytes):
                out.write(block)
                n += len(block)
    except BaseException:
        dest.unlink(missing_ok=True)
        raise
    return n
