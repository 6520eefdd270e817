"""Where a job's files live, written atomically.

Layout of one job's folder (the contract's archive layout)::

    masks/000000.png        cast-shadow mask, 8-bit grey, 255 = cast shadow
    images/000000.png       rendered with shadows (8-bit sRGB), when asked for
    shadowless/000000.png   rendered without shadows, when asked for
    frames.csv              the frame table
    request.json            the validated request

Every file is written under a temporary name in the same folder and renamed
into place, so a reader never sees half a PNG and a retried frame overwrites
cleanly. Paths are built from integers and fixed names only.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import os
import shutil
import tempfile
import time
from enum import Enum
from pathlib import Path
from typing import Iterator

from shadowgt.errors import StorageError


class FileKind(str, Enum):
    mask = "masks"
    image = "images"
    shadowless = "shadowless"


FRAME_FILE_FORMAT = "{:06d}.png"


@contextlib.contextmanager
def _atomic_file(path: Path, mode: str = "wb", **open_kw):
    """An open temporary file beside ``path``, renamed onto it when the block ends without error."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".tmp-", dir=path.parent)
        try:
            with os.fdopen(fd, mode, **open_kw) as f:
                yield f
            os.replace(tmp, path)
        except BaseException:
            try:
                os.unlink(tmp)
            except FileNotFoundError:
                pass
            raise
    except OSError as e:
        raise StorageError(f"cannot write {path.name}: {e.strerror or e}") from e


def atomic_write(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file and a rename."""
    with _atomic_file(path) as f:
        f.write(data)


def prune_old_folders(root: Path, max_age_s: float, name_ok) -> int:
    """Remove the folders under ``root`` whose name passes ``name_ok`` and that are older than
    ``max_age_s`` (expired previews, tasks); how many."""
    if not root.is_dir():
        return 0
    now = time.time()
    removed = 0
    for d in root.iterdir():
        try:
            if d.is_dir() and name_ok(d.name) and now - d.stat().st_mtime > max_age_s:
                shutil.rmtree(d, ignore_errors=True)
                removed += 1
        except OSError:
            continue
    return removed


class FrameStore:
    """The files of one job (or one ``shadowgt render --out`` folder)."""

    def __init__(self, root: Path | str):
        self.root = Path(root)

    def frame_path(self, kind: FileKind, index: int) -> Path:
        if not isinstance(index, int) or index < 0:
            raise ValueError("frame index must be a non-negative int")
        return self.root / FileKind(kind).value / FRAME_FILE_FORMAT.format(index)

    def write_frame_file(self, kind: FileKind, index: int, png: bytes) -> None:
        atomic_write(self.frame_path(kind, index), png)

    def copy_frame_file(self, kind: FileKind, source: int, target: int) -> bool:
        """Copy frame ``source``'s file to frame ``target`` (atomically); False if there is none."""
        src = self.frame_path(kind, source)
        try:
            data = src.read_bytes()
        except FileNotFoundError:
            return False
        except OSError as e:
            raise StorageError(f"cannot read {src.name}: {e.strerror or e}") from e
        atomic_write(self.frame_path(kind, target), data)
        return True

    def has_frame_file(self, kind: FileKind, index: int) -> bool:
        return self.frame_path(kind, index).is_file()

    @property
    def request_path(self) -> Path:
        return self.root / "request.json"

    @property
    def frames_csv_path(self) -> Path:
        return self.root / "frames.csv"

    def write_request(self, request_json: dict | str) -> None:
        """The request as a dict (written indented), or as JSON text written as it is (a big scene:
        ``json.dumps(indent=2)`` runs in pure Python)."""
        text = request_json if isinstance(request_json, str) else json.dumps(request_json, indent=2, sort_keys=False)
        atomic_write(self.request_path, text.encode())

    def write_frames_csv(self, columns: list[str], rows) -> None:
        """Write the frame table from ``rows`` (any iterable of dicts), streamed to a temporary
        file and renamed into place: a million rows never sit in memory at once."""
        with _atomic_file(self.frames_csv_path, "w", encoding="utf-8", newline="") as f:
            w = csv.DictWriter(f, fieldnames=columns, extrasaction="ignore", lineterminator="\n")
            w.writeheader()
            for row in rows:
                w.writerow(row)


class DataDir:
    """The shared data directory: one folder a job, found by its id only."""

    def __init__(self, root: Path | str):
        self.root = Path(root)

    def job_store(self, job_id: str) -> FrameStore:
        from shadowgt.queue import is_job_id

        if not is_job_id(job_id):
            raise ValueError("not a job id")
        return FrameStore(self.root / "jobs" / job_id)

def iter_zip(members) -> "Iterator[bytes]":
    """Stream a zip archive while it is written: ``members`` yields (name, path or bytes).

    PNGs are already compressed, so members are stored; zipfile writes data
    descriptors to a stream it cannot seek, and each member's bytes are
    yielded as soon as they are written: memory stays flat for any job size.
    """
    import zipfile

    class _Sink(io.RawIOBase):
        def __init__(self):
            self.chunks: list[bytes] = []
            self.pos = 0

        def writable(self):
            return True

        def write(self, b):
            self.chunks.append(bytes(b))
            self.pos += len(b)
            return len(b)

        def tell(self):
            return self.pos

        def flush(self):
            pass

    sink = _Sink()
    with zipfile.ZipFile(sink, mode="w", compression=zipfile.ZIP_STORED, allowZip64=True) as zf:
        for name, src in members:
            if isinstance(src, (bytes, bytearray)):
                zf.writestr(zipfile.ZipInfo(name, date_time=(2020, 1, 1, 0, 0, 0)), bytes(src))
            else:
                try:
                    with open(src, "rb") as f, zf.open(zipfile.ZipInfo(name, date_time=(2020, 1, 1, 0, 0, 0)), "w", force_zip64=True) as out:
                        while True:
                            block = f.read(1 << 16)
                            if not block:
                                break
                            out.write(block)
                except FileNotFoundError:
                    continue
            if sink.chunks:
                yield b"".join(sink.chunks)
                sink.chunks.clear()
    if sink.chunks:
        yield b"".join(sink.chunks)
