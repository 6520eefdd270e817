"""What a key may store: its byte quota and the free-disk guard, for everything the service stores.

One counter a key (``shadowgt:owner:{o}:bytes``, :func:`shadowgt.queue.owner_bytes_key`)
holds the bytes of every file kept for it: its jobs' frames (counted by the
frame-result script of :mod:`shadowgt.queue`), a job's footage and overlays
(counted with the job too, so purging the job gives them back), its assets
(each key that uploaded an asset pays for it once) and its calibrations' and
evaluations' uploads. Before storing, :func:`check_room` refuses with
:class:`~shadowgt.errors.InsufficientStorage` (the API's 507):

* ``loc: ["quota_bytes_per_key"]`` when the key's bytes plus the upload would
  pass ``quota_bytes_per_key`` (a job, whose size is not known in advance, is
  refused once the key is at its quota);
* ``loc: ["data_dir"]`` when the data directory's file system would keep less
  than ``min_free_disk_bytes`` free, and when a write meets a full disk
  (``ENOSPC``, ``EDQUOT``: :func:`writing`).

Uploads that run at once may each pass the check and together pass the quota by
at most what they store (the per-key bound on uploads in flight bounds that).
"""

from __future__ import annotations

import errno
import shutil
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

import redis

from shadowgt.errors import InsufficientStorage, StorageError
from shadowgt.queue import job_key, owner_bytes_key

DISK_FULL_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT})
"""A write that failed with one of these met a full disk (or a file-system quota): a 507, not a 503."""

# Charge a job's owner (and the job, whose purge gives its bytes back) for bytes stored with the job.
# KEYS: job hash. ARGV: bytes (may be negative). 0 when the job is gone (purged: nothing to charge).
_CHARGE_JOB = """
if redis.call('EXISTS', KEYS[1]) == 0 then return 0 end
redis.call('HINCRBY', KEYS[1], 'bytes', ARGV[1])
local bk = redis.call('HGET', KEYS[1], 'bytes_key')
if bk then redis.call('INCRBY', bk, ARGV[1]) end
return 1
"""


def free_disk_bytes(path: Path | str) -> int:
    """Free bytes on the file system of ``path`` (or of its nearest existing parent)."""
    path = Path(path).absolute()
    while not path.exists() and path != path.parent:
        path = path.parent
    return shutil.disk_usage(path).free


def bytes_used(connection: redis.Redis, owner: str) -> int:
    """Bytes the key keeps in the data directory (everything counted: see the module's docstring)."""
    return int(connection.get(owner_bytes_key(owner)) or 0)


def check_room(connection: redis.Redis, owner: str, data_dir: Path | str, *, quota_bytes: int,
               min_free_disk_bytes: int, incoming_bytes: int = 0, freed_bytes: int = 0,
               what: str = "this upload") -> None:
    """Refuse to store ``incoming_bytes`` more for ``owner`` (replacing ``freed_bytes`` of its files).

    Parameters
    ----------
    quota_bytes : int
        The key's quota (``quota_bytes_per_key``); 0 means none.
    min_free_disk_bytes : int
        Free bytes the data directory's file system must keep; 0 means no guard.
    incoming_bytes : int
        What will be stored. 0 (a job, whose size is unknown): refused only at or over the quota.
    freed_bytes : int
        What storing it removes (footage that replaces earlier footage).

    Raises
    ------
    InsufficientStorage
        ``loc`` ``"quota_bytes_per_key"`` or ``"data_dir"``, with a message that says what to do.
    """
    if quota_bytes:
        used = bytes_used(connection, owner)
        over = (used - freed_bytes + incoming_bytes > quota_bytes) if incoming_bytes else used >= quota_bytes
        if over:
            more = f"; {what} needs {incoming_bytes} more" if incoming_bytes else ""
            raise InsufficientStorage("quota_bytes_per_key", (
                f"this key keeps {used} bytes{more}; quota_bytes_per_key is {quota_bytes}: purge jobs "
                "(DELETE /v1/jobs/{id}?purge=true) to free space"))
    if min_free_disk_bytes:
        free = free_disk_bytes(data_dir)
        if free - incoming_bytes < min_free_disk_bytes:
            need = f" ({what} needs {incoming_bytes})" if incoming_bytes else ""
            raise InsufficientStorage("data_dir", (
                f"the data directory has {free} bytes free{need}, less than min_free_disk_bytes "
                f"{min_free_disk_bytes} would be left: nothing more is stored until space is freed"))


def charge(connection: redis.Redis, owner: str, nbytes: int) -> None:
    """Count ``nbytes`` (negative: give back) against ``owner``'s quota."""
    if nbytes:
        connection.incrby(owner_bytes_key(owner), int(nbytes))


def charge_job(connection: redis.Redis, job_id: str, nbytes: int) -> bool:
    """Count ``nbytes`` stored with job ``job_id`` against its owner and the job (its purge gives them
    back); False when the job is gone."""
    return not nbytes or connection.eval(_CHARGE_JOB, 1, job_key(job_id), int(nbytes)) == 1


def is_disk_full(e: BaseException) -> bool:
    return isinstance(e, OSError) and e.errno in DISK_FULL_ERRNOS


@contextmanager
def writing(what: str) -> Iterator[None]:
    """Map a failed write inside the block: a full disk → :class:`InsufficientStorage` (``data_dir``,
    the API's 507), any other ``OSError`` → :class:`StorageError` (503)."""
    try:
        yield
    except InsufficientStorage:
        raise
    except OSError as e:
        if is_disk_full(e):
            raise InsufficientStorage("data_dir", f"the data directory is full: {what} could not be written "
                                                  f"({e.strerror or e}); nothing was kept") from e
        raise StorageError(f"{what} could not be written: {e.strerror or e}") from e
