"""Which keys keep which assets: the per-key count and byte bounds, the quota, and retention.

Assets are stored by content (:mod:`shadowgt.assets`), once however many keys
upload the same bytes; each key that uploaded one holds a *claim* on it and
pays for it: its bytes (the upload, the parsed mesh, the record) count to the
key's ``quota_bytes_per_key`` (:mod:`shadowgt.quota`) and to its
``max_asset_bytes_per_key``, the claim to its ``max_assets_per_key``.

Keys (``{o}`` an owner tag, as :func:`shadowgt.queue.owner_tag`)::

    shadowgt:owner:{o}:assets        sorted set: asset id → when the key last used it (s since the epoch)
    shadowgt:owner:{o}:asset_bytes   hash: asset id → bytes the key pays for it
    shadowgt:assets                  sorted set: "{owner}/{asset id}" → the same time (the sweep's index)

A claim is *used* when the key uploads the asset again or submits a job or a
preview that uses it (:func:`touch`). A claim unused for ``asset_retention_days``
expires: the retention sweep (``worker.jobs.sweep``) releases it — **unless
one of the key's queued or running jobs uses the asset**, whose chunks read the
mesh or texture from the store while they render: those claims are kept (and
touched) until the job has ended. A finished job needs its assets no more (its
files are rendered); footage uploaded later to a job whose mesh expired gets an
overlay task that fails naming the missing asset. When no key claims an asset
any more, its folder goes.
"""

from __future__ import annotations

import time
from pathlib import Path

import redis

from shadowgt.errors import InsufficientStorage
from shadowgt.queue import KEY_PREFIX, owner_active_key, owner_bytes_key, owner_tag
from shadowgt.store import DataDir

ASSETS_INDEX_KEY = f"{KEY_PREFIX}:assets"


def owner_assets_key(owner: str) -> str:
    return f"{KEY_PREFIX}:owner:{owner_tag(owner)}:assets"


def owner_asset_bytes_key(owner: str) -> str:
    return f"{KEY_PREFIX}:owner:{owner_tag(owner)}:asset_bytes"


# KEYS: owner's assets zset, owner's asset bytes hash, the global index, the owner's quota counter.
# ARGV: asset id, index member, now, bytes, max count (0: none), max bytes (0: none), quota (0: none).
# 1: claimed; 0: already the key's (its time refreshed); -1: over the count; -2: over the bytes; -3: over the quota.
_CLAIM = """
if redis.call('ZSCORE', KEYS[1], ARGV[1]) then
  redis.call('ZADD', KEYS[1], ARGV[3], ARGV[1])
  redis.call('ZADD', KEYS[3], ARGV[3], ARGV[2])
  return 0
end
local max_count, max_bytes, nbytes = tonumber(ARGV[5]), tonumber(ARGV[6]), tonumber(ARGV[4])
if max_count > 0 and redis.call('ZCARD', KEYS[1]) >= max_count then return -1 end
if max_bytes > 0 then
  local total = 0
  for _, v in ipairs(redis.call('HVALS', KEYS[2])) do total = total + tonumber(v) end
  if total + nbytes > max_bytes then return -2 end
end
local quota = tonumber(ARGV[7])
if quota > 0 and (tonumber(redis.call('GET', KEYS[4]) or '0') or 0) + nbytes > quota then return -3 end
redis.call('ZADD', KEYS[1], ARGV[3], ARGV[1])
redis.call('HSET', KEYS[2], ARGV[1], nbytes)
redis.call('ZADD', KEYS[3], ARGV[3], ARGV[2])
redis.call('INCRBY', KEYS[4], nbytes)
return 1
"""

# Same keys; ARGV: asset id, index member. Gives the claim's bytes back; 1 when there was a claim.
_RELEASE = """
local nbytes = tonumber(redis.call('HGET', KEYS[2], ARGV[1]) or '0') or 0
local had = redis.call('ZREM', KEYS[1], ARGV[1])
redis.call('HDEL', KEYS[2], ARGV[1])
redis.call('ZREM', KEYS[3], ARGV[2])
if had == 1 and nbytes ~= 0 then redis.call('DECRBY', KEYS[4], nbytes) end
return had
"""


def _member(owner: str, asset_id: str) -> str:
    return f"{owner}/{asset_id}"


def _keys(owner: str) -> list[str]:
    return [owner_assets_key(owner), owner_asset_bytes_key(owner), ASSETS_INDEX_KEY, owner_bytes_key(owner)]


def has_claim(connection: redis.Redis, owner: str, asset_id: str) -> bool:
    return connection.zscore(owner_assets_key(owner), asset_id) is not None


def usage(connection: redis.Redis, owner: str) -> tuple[int, int]:
    """(assets, bytes) the key keeps."""
    count = int(connection.zcard(owner_assets_key(owner)))
    return count, sum(int(v) for v in connection.hvals(owner_asset_bytes_key(owner)))


def check_bounds(connection: redis.Redis, owner: str, incoming_bytes: int, *, max_assets: int,
                 max_asset_bytes: int) -> None:
    """Refuse one more asset of ``incoming_bytes`` for ``owner`` before it is parsed (:func:`claim` decides
    again, atomically, once the stored size is known).

    Raises
    ------
    InsufficientStorage
        ``loc`` ``"max_assets_per_key"`` or ``"max_asset_bytes_per_key"``.
    """
    count, nbytes = usage(connection, owner)
    if max_assets and count >= max_assets:
        raise InsufficientStorage("max_assets_per_key", f"this key keeps {count} assets; max_assets_per_key is "
                                                        f"{max_assets}: unused assets expire (asset_retention_days)")
    if max_asset_bytes and nbytes + incoming_bytes > max_asset_bytes:
        raise InsufficientStorage("max_asset_bytes_per_key", (
            f"this key's assets take {nbytes} bytes and this one {incoming_bytes} more; max_asset_bytes_per_key "
            f"is {max_asset_bytes}: unused assets expire (asset_retention_days)"))


def claim(connection: redis.Redis, owner: str, asset_id: str, nbytes: int, *, max_assets: int,
          max_asset_bytes: int, quota_bytes: int = 0, now_s: float | None = None) -> bool:
    """Record that ``owner`` keeps the asset (``nbytes`` counted to its bounds and quota); True when the
    claim is new, False when the key had it (its time is refreshed).

    Raises
    ------
    InsufficientStorage
        Over ``max_assets_per_key``, ``max_asset_bytes_per_key`` or ``quota_bytes`` (the key's
        ``quota_bytes_per_key``): nothing recorded.
    """
    now_s = time.time() if now_s is None else now_s
    got = int(connection.eval(_CLAIM, 4, *_keys(owner), asset_id, _member(owner, asset_id), repr(now_s), int(nbytes),
                              int(max_assets), int(max_asset_bytes), int(quota_bytes)))
    if got == -3:
        used = int(connection.get(owner_bytes_key(owner)) or 0)
        raise InsufficientStorage("quota_bytes_per_key", (
            f"this key keeps {used} bytes; this asset needs {nbytes} more; quota_bytes_per_key is {quota_bytes}: "
            "purge jobs (DELETE /v1/jobs/{id}?purge=true) to free space"))
    if got < 0:
        check_bounds(connection, owner, nbytes, max_assets=max_assets, max_asset_bytes=max_asset_bytes)
        raise InsufficientStorage("max_asset_bytes_per_key" if got == -2 else "max_assets_per_key",
                                  "this key keeps as many assets as it may")  # a race: the check above saw room
    return got == 1


def release(connection: redis.Redis, owner: str, asset_id: str) -> bool:
    """Forget the key's claim and give its bytes back to the quota; True when there was one."""
    return connection.eval(_RELEASE, 4, *_keys(owner), asset_id, _member(owner, asset_id)) == 1


def touch(connection: redis.Redis, owner: str, asset_ids, now_s: float | None = None) -> None:
    """The key used these assets (a job or a preview that refers to them): their retention starts again."""
    now_s = time.time() if now_s is None else now_s
    pipe = connection.pipeline()
    for a in set(asset_ids):
        pipe.zadd(owner_assets_key(owner), {a: now_s}, xx=True)
        pipe.zadd(ASSETS_INDEX_KEY, {_member(owner, a): now_s}, xx=True)
    pipe.execute()


def expired(connection: redis.Redis, before_s: float, limit: int = 10_000) -> list[tuple[str, str]]:
    """(owner, asset id) of claims last used before ``before_s``, oldest first."""
    out = []
    for raw in connection.zrangebyscore(ASSETS_INDEX_KEY, "-inf", before_s, start=0, num=limit):
        owner, _, asset_id = raw.decode().rpartition("/")
        out.append((owner, asset_id))
    return out


def used_by_active_jobs(connection: redis.Redis, owner: str, asset_ids: set[str], data_dir: Path | str) -> set[str]:
    """Which of ``asset_ids`` a queued or running job of ``owner`` refers to.

    Reads each active job's stored request (at most ``max_active_jobs_per_key`` of them) and looks
    for the ids in its text: an id is 64 hex digits, so a match is a reference."""
    found: set[str] = set()
    for raw in connection.smembers(owner_active_key(owner)):
        path = DataDir(data_dir).job_store(raw.decode()).request_path
        try:
            text = path.read_bytes()
        except OSError:
            continue
        found |= {a for a in asset_ids if a.encode() in text}
    return found
