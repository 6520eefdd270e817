"""Footage as an input (``POST /v1/footage``): stored per key, probed once, counted, expired.

An upload is streamed into a staging folder, probed (in a bounded process, by the API), and then
renamed into place, so a footage id names a complete footage or nothing. Layout under
``SHADOWGT_DATA_DIR/footage``::

    <id>/source              the uploaded file (a video, or a zip of stills), as uploaded
    <id>/info.pickle         the probe's FootageInfo (frame table, decode index): what plans and
                             workers read, written by this package
    <id>/footage.json        the answer of GET /v1/footage/{id}, with its owner
    <id>/frames/000123.png   decoded frames, made on first request (a bounded process) and kept
    .staging-<id>/           an upload being received or probed

State in Redis, hash ``shadowgt:footage:<id>`` (:func:`footage_key`): ``owner``, ``created_at``,
``used_ts`` (when it was uploaded, or last used by a job), ``bytes`` (every file of it, counted to
the owner's ``quota_bytes_per_key``). The sorted set :data:`USED_INDEX` orders footage by
``used_ts`` for the retention sweep, which removes footage unused for ``retention_days`` unless a
queued or running job uses it (:meth:`FootageStore.expired`); the set
``shadowgt:footage:<id>:jobs`` names the jobs that use it.
"""

from __future__ import annotations

import json
import os
import pickle
import shutil
import time
from pathlib import Path

import redis

from shadowgt import quota
from shadowgt.errors import JobNotFound, StorageError
from shadowgt.footage.info import FootageInfo
from shadowgt.queue import is_job_id, new_job_id, utc_now_iso
from shadowgt.store import atomic_write

FOOTAGE_ROOT = "footage"
"""The folder of footage inputs in the data directory."""
SOURCE_FILE = "source"
INFO_FILE = "info.pickle"
DOCUMENT_FILE = "footage.json"
FRAMES_DIR = "frames"
STAGING_PREFIX = ".staging-"
USED_INDEX = "shadowgt:footage:used"
"""Sorted set: footage id → when it was last uploaded or used (seconds since 1970)."""


class FootageNotFound(JobNotFound):
    """No footage with that id (for this caller)."""


def footage_key(footage_id: str) -> str:
    return f"shadowgt:footage:{footage_id}"


def footage_jobs_key(footage_id: str) -> str:
    return f"shadowgt:footage:{footage_id}:jobs"


def is_footage_id(text: str) -> bool:
    """Whether ``text`` is a footage id (32 hex digits, as job ids); file paths are not."""
    return is_job_id(text)


def folder_bytes(folder: Path) -> int:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())


def load_info(folder: Path | str) -> FootageInfo:
    """The probe's answer stored in a footage's folder (``info.pickle``, written by :meth:`FootageStore.commit`).

    Raises
    ------
    StorageError
        The file is missing or unreadable.
    """
    path = Path(folder) / INFO_FILE
    try:
        with open(path, "rb") as f:
            info = pickle.load(f)  # written by this package, in the data directory: trusted
    except (OSError, pickle.UnpicklingError, EOFError, AttributeError, ImportError) as e:
        raise StorageError(f"the footage's probe ({path.name}) cannot be read: {e}") from e
    if not isinstance(info, FootageInfo):
        raise StorageError(f"{path} holds no FootageInfo")
    return info


class FootageStore:
    """Footage inputs in a data directory, with their state in Redis: what the API and the workers share.

    Parameters
    ----------
    connection : redis.Redis
    data_dir : str or path-like
    """

    def __init__(self, connection: redis.Redis, data_dir: Path | str):
        self.redis = connection
        self.root = Path(data_dir) / FOOTAGE_ROOT

    # -- where things are ----------------------------------------------------

    def folder(self, footage_id: str) -> Path:
        if not is_footage_id(footage_id):
            raise FootageNotFound(footage_id)
        return self.root / footage_id

    def source(self, footage_id: str) -> Path:
        """The uploaded file."""
        return self.folder(footage_id) / SOURCE_FILE

    def frame_path(self, footage_id: str, index: int) -> Path:
        """Where decoded frame ``index`` is kept once made (a PNG)."""
        return self.folder(footage_id) / FRAMES_DIR / f"{int(index):06d}.png"

    # -- storing -------------------------------------------------------------

    def new_staging(self) -> tuple[str, Path]:
        """A new footage id and its (empty) staging folder."""
        footage_id = new_job_id()
        staging = self.root / f"{STAGING_PREFIX}{footage_id}"
        with quota.writing("the footage"):
            staging.mkdir(parents=True)
        return footage_id, staging

    def commit(self, footage_id: str, staging: Path, info: FootageInfo, owner: str, extra: dict | None = None) -> dict:
        """Move a probed upload into place as footage ``footage_id`` of ``owner``; its document.

        ``staging`` holds ``source``; the probe (``info.pickle``) and the document are written beside
        it, the folder is renamed into place, its bytes are counted to ``owner``'s quota and its state
        written. Until then nothing of it is visible; on failure the staging folder is left for the
        caller to remove.
        """
        doc = {"id": footage_id, **info.document(), **(extra or {}), "created_at": utc_now_iso()}
        with quota.writing("the footage"):
            atomic_write(staging / INFO_FILE, pickle.dumps(info, protocol=pickle.HIGHEST_PROTOCOL))
            atomic_write(staging / DOCUMENT_FILE, json.dumps({**doc, "owner": owner}).encode())
        nbytes = folder_bytes(staging)
        doc["size_bytes"] = nbytes
        os.replace(staging, self.folder(footage_id))
        now = time.time()
        pipe = self.redis.pipeline()
        pipe.hset(footage_key(footage_id), mapping={"owner": owner, "created_at": doc["created_at"],
                                                    "used_ts": repr(now), "bytes": nbytes})
        pipe.zadd(USED_INDEX, {footage_id: now})
        pipe.execute()
        quota.charge(self.redis, owner, nbytes)
        return doc

    def charge_file(self, footage_id: str, owner: str, nbytes: int) -> None:
        """Count ``nbytes`` more kept with the footage (a decoded frame) to it and its owner."""
        if self.redis.exists(footage_key(footage_id)):  # not one removed meanwhile
            self.redis.hincrby(footage_key(footage_id), "bytes", int(nbytes))
            quota.charge(self.redis, owner, nbytes)

    # -- reading -------------------------------------------------------------

    def owner_of(self, footage_id: str) -> str | None:
        if not is_footage_id(footage_id):
            return None
        owner = self.redis.hget(footage_key(footage_id), "owner")
        return None if owner is None else owner.decode()

    def check_owner(self, footage_id: str, owner: str) -> None:
        """FootageNotFound unless footage ``footage_id`` exists and belongs to ``owner``."""
        if self.owner_of(footage_id) != owner or not self.folder(footage_id).is_dir():
            raise FootageNotFound(footage_id)

    def document(self, footage_id: str, owner: str) -> dict:
        """The answer of ``GET /v1/footage/{id}`` (FootageNotFound for another key's or an unknown id)."""
        self.check_owner(footage_id, owner)
        try:
            doc = json.loads((self.folder(footage_id) / DOCUMENT_FILE).read_text(encoding="utf-8"))
        except (OSError, ValueError) as e:
            raise StorageError(f"the footage's record cannot be read: {e}") from e
        doc.pop("owner", None)
        doc["size_bytes"] = int(self.redis.hget(footage_key(footage_id), "bytes") or 0)
        return doc

    def info(self, footage_id: str, owner: str | None = None) -> FootageInfo:
        """The probe's answer; with ``owner``, FootageNotFound unless it is that key's."""
        if owner is not None:
            self.check_owner(footage_id, owner)
        folder = self.folder(footage_id)
        if not folder.is_dir():
            raise FootageNotFound(footage_id)
        return load_info(folder)

    # -- use by jobs and expiry ---------------------------------------------

    def use(self, footage_id: str, job_id: str) -> None:
        """Job ``job_id`` uses the footage: it is kept while the job is queued or running, and its
        retention counts from now."""
        now = time.time()
        pipe = self.redis.pipeline()
        pipe.sadd(footage_jobs_key(footage_id), job_id)
        pipe.hset(footage_key(footage_id), "used_ts", repr(now))
        pipe.zadd(USED_INDEX, {footage_id: now}, xx=True)
        pipe.execute()

    def touch(self, footage_id: str) -> None:
        """Its retention counts from now (a job that used it ended)."""
        now = time.time()
        if self.redis.exists(footage_key(footage_id)):
            self.redis.hset(footage_key(footage_id), "used_ts", repr(now))
            self.redis.zadd(USED_INDEX, {footage_id: now})

    def users(self, footage_id: str) -> list[str]:
        """The ids of the jobs that used it."""
        return sorted(m.decode() for m in self.redis.smembers(footage_jobs_key(footage_id)))

    def unused_since(self, cutoff_ts: float, limit: int = 10_000) -> list[str]:
        """Footage last uploaded or used before ``cutoff_ts`` (seconds since 1970)."""
        return [m.decode() for m in self.redis.zrangebyscore(USED_INDEX, "-inf", cutoff_ts, start=0, num=limit)]

    def remove(self, footage_id: str) -> bool:
        """Forget the footage and remove its files, giving its bytes back to its owner; False when unknown."""
        key = footage_key(footage_id)
        owner, nbytes = self.redis.hmget(key, "owner", "bytes")
        pipe = self.redis.pipeline()
        pipe.delete(key, footage_jobs_key(footage_id))
        pipe.zrem(USED_INDEX, footage_id)
        deleted = pipe.execute()[0]
        if deleted and owner is not None:
            quota.charge(self.redis, owner.decode(), -int(nbytes or 0))
        shutil.rmtree(self.root / footage_id, ignore_errors=True)
        return bool(deleted)

    def orphans(self, grace_s: float, now_s: float | None = None) -> list[Path]:
        """Staging folders and footage folders without state, older than ``grace_s``: left by a crash."""
        if not self.root.is_dir():
            return []
        now_s = time.time() if now_s is None else now_s
        out = []
        for d in self.root.iterdir():
            try:
                old = d.is_dir() and now_s - d.stat().st_mtime > grace_s
            except OSError:
                continue
            if not old:
                continue
            name = d.name[len(STAGING_PREFIX):] if d.name.startswith(STAGING_PREFIX) else d.name
            if is_footage_id(name) and (d.name != name or not self.redis.exists(footage_key(name))):
                out.append(d)
        return out


def write_frame_png(folder: str, index: int, out_path: str) -> int:
    """Decode frame ``index`` of the footage stored in ``folder`` and write it to ``out_path`` as PNG; bytes written.

    Raises
    ------
    IndexError
        No such frame.
    shadowgt.errors.FootageError
        The frame cannot be decoded.
    """
    from shadowgt.footage.decode import frame_png

    png = frame_png(Path(folder) / SOURCE_FILE, int(index), info=load_info(folder))
    with open(out_path, "wb") as f:
        f.write(png)
    return len(png)


def frame_png_bounded(folder: Path | str, index: int, out_path: Path | str, *, timeout_s: float,
                      memory_bytes: int) -> int:
    """:func:`write_frame_png` in a bounded process (CPU and wall clock ``timeout_s``, ``memory_bytes``):
    what the API calls for ``GET /v1/footage/{id}/frames/{n}.png``. The child may write one PNG of at
    most a camera-sized frame's bytes.

    Raises
    ------
    shadowgt.errors.FootageError
        Naming ``file``: the frame cannot be decoded, or the decoder crashed.
    shadowgt.errors.BoundedProcessError
        A bound was reached.
    """
    from shadowgt import settings as cfg
    from shadowgt.bounded import run_bounded
    from shadowgt.errors import BoundedProcessDied, FootageError
    from shadowgt.footage.probe import BOUNDED_PRELOAD

    try:
        return run_bounded(write_frame_png, str(folder), int(index), str(out_path), cpu_s=timeout_s,
                           memory_bytes=memory_bytes, timeout_s=timeout_s,
                           file_bytes=cfg.MAX_IMAGE_PIXELS * 4 + (1 << 20), preload=BOUNDED_PRELOAD,
                           what="decoding the frame")
    except BoundedProcessDied as e:
        raise FootageError("file", f"the frame cannot be decoded: {e}") from None
