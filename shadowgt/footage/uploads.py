"""Real footage stored with a job: the zip's rules, staging, the swap into place, and each upload's generation.

``POST /v1/jobs/{id}/footage`` takes a zip of frames named like the masks
(``000000.png`` or ``.jpg``, optionally under ``footage/`` or ``frames/``).
Storing one goes:

1. :func:`footage_members`: the zip's directory alone, against
   :data:`FOOTAGE_LIMITS` (:mod:`shadowgt.archive`: methods, sizes, the ratio
   cap, the total cap) and the names (a frame of the job, once).
2. :func:`stage_footage`: each member streamed into a staging folder beside the
   job's files, one at a time (memory stays at a block of inflated bytes), and
   its header read back from the file (Pillow: format and size; no pixel is
   decoded). A bad frame or a full disk here leaves the job's files as they were.
3. :func:`swap_into_place`: the job's ``footage/``, ``overlays/`` and
   ``objects.png`` are moved aside into a trash folder and the staging folder
   renamed to ``footage/`` (renames in one folder: nothing is copied); it
   hands back an undo for step 4.
4. :func:`commit_state`: one Redis script bumps the footage's ``generation``,
   replaces its state (``queued``, the new frame count) and charges the key
   the difference in bytes (with the job, so a purge gives them back).
5. The trash folder is removed; a worker makes the overlays
   (``worker.footage.make_overlays``) for that generation.

The overlay task checks the generation between frames
(:func:`is_current`) and writes its state and charges its bytes only while it
is current (:func:`set_state_if_current`, :func:`charge_if_current`), so an
older task still running stops at its next frame and never overwrites the newer
upload's status. State: Redis hash :func:`shadowgt.overlay.footage_key`
(``status``, ``frames``, ``overlays_done``, ``errors``, ``created_at``,
``finished_at``, ``generation``, ``bytes``: footage, overlays and
``objects.png`` together).
"""

from __future__ import annotations

import shutil
import uuid
import zipfile
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterator

import redis

from shadowgt import archive
from shadowgt import settings as limits
from shadowgt.archive import ArchiveError, ZipLimits
from shadowgt.errors import ShadowgtError
from shadowgt.overlay import FOOTAGE_DIR, FOOTAGE_NAME, OBJECTS_FILE, OVERLAYS_DIR, footage_key
from shadowgt.queue import job_key

FOOTAGE_LIMITS = ZipLimits(max_member_bytes=limits.MAX_FOOTAGE_MEMBER_BYTES,
                           max_ratio=limits.MAX_FOOTAGE_MEMBER_RATIO,
                           max_total_bytes=limits.MAX_FOOTAGE_TOTAL_BYTES,
                           max_members=limits.MAX_FOOTAGE_FRAMES, what="frames")
"""The rules of :mod:`shadowgt.archive` for a footage zip."""
LABEL = "frames"
"""The upload's form field: zip-level errors name it alone."""
STAGING_PREFIX = ".footage-staging-"
TRASH_PREFIX = ".footage-trash-"
UPLOAD_LOCK_TTL_S = 600
"""How long an upload holds its job's footage lock at most (an API killed mid-upload leaves it this long)."""

# KEYS: footage hash, job hash. ARGV: new bytes, then field, value pairs of the new state.
# The new generation; the bytes' difference is charged to the job and its owner (when the job is there).
_COMMIT = """
local old = tonumber(redis.call('HGET', KEYS[1], 'bytes') or '0') or 0
local gen = redis.call('HINCRBY', KEYS[1], 'generation', 1)
redis.call('HSET', KEYS[1], 'bytes', ARGV[1], unpack(ARGV, 2))
local ttl = redis.call('TTL', KEYS[2])
if ttl > 0 then redis.call('EXPIRE', KEYS[1], ttl) end
local delta = tonumber(ARGV[1]) - old
if delta ~= 0 and redis.call('EXISTS', KEYS[2]) == 1 then
  redis.call('HINCRBY', KEYS[2], 'bytes', delta)
  local bk = redis.call('HGET', KEYS[2], 'bytes_key')
  if bk then redis.call('INCRBY', bk, delta) end
end
return gen
"""

# KEYS: footage hash. ARGV: generation, then field, value pairs. 1 when set (the generation is current).
_SET_IF_CURRENT = """
if redis.call('HGET', KEYS[1], 'generation') ~= ARGV[1] then return 0 end
redis.call('HSET', KEYS[1], unpack(ARGV, 2))
return 1
"""

# KEYS: footage hash, job hash. ARGV: generation, bytes. 1 when charged (the generation is current).
_CHARGE_IF_CURRENT = """
if redis.call('HGET', KEYS[1], 'generation') ~= ARGV[1] then return 0 end
redis.call('HINCRBY', KEYS[1], 'bytes', ARGV[2])
if redis.call('EXISTS', KEYS[2]) == 1 then
  redis.call('HINCRBY', KEYS[2], 'bytes', ARGV[2])
  local bk = redis.call('HGET', KEYS[2], 'bytes_key')
  if bk then redis.call('INCRBY', bk, ARGV[2]) end
end
return 1
"""


class FootageError(ArchiveError):
    """A footage zip (``name`` is :data:`LABEL`) or a frame in it (``name`` is the member) that is refused."""


class FootageBusy(ShadowgtError):
    """Another footage upload of the same job is being stored (the API answers 409)."""


# KEYS: the lock. ARGV: the holder's token. Delete it only when it is still ours.
_UNLOCK = """
if redis.call('GET', KEYS[1]) == ARGV[1] then return redis.call('DEL', KEYS[1]) end
return 0
"""


@contextmanager
def upload_lock(connection: redis.Redis, job_id: str, ttl_s: float = UPLOAD_LOCK_TTL_S) -> Iterator[None]:
    """Hold the job's footage lock while one upload is checked, staged and swapped in.

    Raises
    ------
    FootageBusy
        When another upload holds it.
    """
    key, token = footage_key(job_id) + ":lock", uuid.uuid4().hex
    if not connection.set(key, token, nx=True, ex=max(1, int(ttl_s))):
        raise FootageBusy(f"another footage upload of job {job_id} is being stored: retry when it has answered")
    try:
        yield
    finally:
        connection.eval(_UNLOCK, 1, key, token)


def footage_members(zf: zipfile.ZipFile, frames_total: int, archive_bytes: int | None = None
                    ) -> dict[int, zipfile.ZipInfo]:
    """Frame index → zip member, from the directory alone (nothing is inflated).

    Raises
    ------
    FootageError
        Naming the member: a zip bomb or an oversized frame (:data:`FOOTAGE_LIMITS`), a
        name not like ``000000.png``, a frame the job does not have, a frame twice, no frame.
    """
    members: dict[int, zipfile.ZipInfo] = {}
    try:
        for info in archive.safe_members(zf, FOOTAGE_LIMITS, archive_bytes):
            shown = info.filename[:200]
            m = FOOTAGE_NAME.fullmatch(info.filename)
            if m is None:
                raise FootageError(shown, f"{shown!r} is not a frame name: use 000000.png or 000000.jpg "
                                          "(six-digit frame index)")
            i = int(m.group(1))
            if i >= frames_total:
                raise FootageError(shown, f"{shown}: the job has frames 0 to {frames_total - 1}")
            if i in members:
                raise FootageError(shown, f"frame {i} is in the zip twice ({members[i].filename} and {shown})")
            members[i] = info
    except FootageError:
        raise
    except ArchiveError as e:
        raise FootageError(e.name, e.msg) from None
    if not members:
        raise FootageError(LABEL, "the zip holds no frame (000000.png or 000000.jpg)")
    return members


def new_staging(job_root: Path | str) -> Path:
    """A fresh staging folder beside the job's files (same file system: the swap is a rename)."""
    d = Path(job_root) / f"{STAGING_PREFIX}{uuid.uuid4().hex}"
    d.mkdir(parents=True)
    return d


def stage_footage(zf: zipfile.ZipFile, members: dict[int, zipfile.ZipInfo], staging: Path, width_px: int,
                  height_px: int) -> int:
    """Stream each frame into ``staging`` as ``000000.png``/``.jpg`` and check its header; bytes written.

    Raises
    ------
    FootageError
        A frame that cannot be read from the zip, is not a PNG or JPEG, or is not the camera's size.
    OSError
        A write failed (a full disk): the caller removes ``staging``.
    """
    from PIL import Image

    total = 0
    for i, info in sorted(members.items()):
        shown = info.filename[:200]
        part = staging / f"{i:06d}.part"
        try:
            total += archive.extract_bounded(zf, info, part, FOOTAGE_LIMITS.max_member_bytes)
        except ArchiveError as e:
            raise FootageError(e.name, e.msg) from None
        try:
            with Image.open(part) as im:  # the header only: decoding is the worker's
                fmt, size = im.format, im.size
        except Exception as e:  # Pillow raises several types for bytes that are not an image
            raise FootageError(shown, f"{shown} is not an image ({type(e).__name__})") from None
        if fmt not in ("PNG", "JPEG"):
            raise FootageError(shown, f"{shown} is a {fmt} image; frames must be PNG or JPEG")
        if size != (width_px, height_px):
            raise FootageError(shown, f"{shown} is {size[0]}×{size[1]} px; the camera is {width_px}×{height_px} px")
        part.rename(staging / f"{i:06d}.{'png' if fmt == 'PNG' else 'jpg'}")
    return total


def swap_into_place(job_root: Path | str, staging: Path) -> tuple[Path, Callable[[], None]]:
    """Move the job's footage, overlays and objects.png aside and ``staging`` into ``footage/``.

    Returns the trash folder (remove it once the new state is committed) and an undo that puts the
    old files back (when committing the state fails).
    """
    root = Path(job_root)
    trash = root / f"{TRASH_PREFIX}{uuid.uuid4().hex}"
    trash.mkdir()
    moved: list[str] = []
    try:
        for name in (FOOTAGE_DIR, OVERLAYS_DIR, OBJECTS_FILE):
            if (root / name).exists():
                (root / name).rename(trash / name)
                moved.append(name)
        staging.rename(root / FOOTAGE_DIR)
    except BaseException:
        _restore(root, trash, moved)
        raise

    def undo() -> None:
        if (root / FOOTAGE_DIR).exists():
            (root / FOOTAGE_DIR).rename(staging)
        _restore(root, trash, moved)

    return trash, undo


def _restore(root: Path, trash: Path, moved: list[str]) -> None:
    for name in moved:
        if (trash / name).exists() and not (root / name).exists():
            (trash / name).rename(root / name)
    shutil.rmtree(trash, ignore_errors=True)


def remove_leftovers(job_root: Path | str) -> None:
    """Staging and trash folders of uploads that died half-way (an API killed mid-upload)."""
    for d in Path(job_root).glob(".footage-*"):
        if d.name.startswith((STAGING_PREFIX, TRASH_PREFIX)):
            shutil.rmtree(d, ignore_errors=True)


def folder_bytes(folder: Path | str) -> int:
    return sum(p.stat().st_size for p in Path(folder).rglob("*") if p.is_file())


def commit_state(connection: redis.Redis, job_id: str, nbytes: int, **fields) -> int:
    """Bump the footage's generation, replace its state with ``fields`` and charge the key the difference
    between ``nbytes`` and what the previous footage counted; the new generation."""
    args: list = [int(nbytes)]
    for k, v in fields.items():
        args += [k, "" if v is None else v]
    return int(connection.eval(_COMMIT, 2, footage_key(job_id), job_key(job_id), *args))


def generation(connection: redis.Redis, job_id: str) -> int | None:
    g = connection.hget(footage_key(job_id), "generation")
    return None if g is None else int(g)


def is_current(connection: redis.Redis, job_id: str, gen: int | None) -> bool:
    """Whether upload ``gen`` is still the job's footage (None: a task queued before generations: always)."""
    return gen is None or generation(connection, job_id) == gen


def set_state_if_current(connection: redis.Redis, job_id: str, gen: int | None, **fields) -> bool:
    """Set footage state fields unless a newer upload replaced generation ``gen``; whether they were set."""
    values = {k: ("" if v is None else v) for k, v in fields.items()}
    if gen is None:
        connection.hset(footage_key(job_id), mapping=values)
        return True
    args: list = [int(gen)]
    for k, v in values.items():
        args += [k, v]
    return connection.eval(_SET_IF_CURRENT, 1, footage_key(job_id), *args) == 1


def charge_if_current(connection: redis.Redis, job_id: str, gen: int | None, nbytes: int) -> bool:
    """Count ``nbytes`` the overlay task wrote against the job and its key, unless generation ``gen``
    was replaced meanwhile (then the caller removes what it wrote); whether it was counted."""
    if gen is None:
        gen = generation(connection, job_id)
        if gen is None:
            return True
    return connection.eval(_CHARGE_IF_CURRENT, 2, footage_key(job_id), job_key(job_id), int(gen), int(nbytes)) == 1
