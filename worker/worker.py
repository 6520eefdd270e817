"""The RQ worker shadowgt runs: RQ's, with abandoned chunks noticed quickly.

RQ notices a chunk whose worker died (SIGKILL, a lost host) only when the
chunk's heartbeat has expired *and* a live worker runs its maintenance. RQ's
defaults (heartbeat every 30 s plus 60 s of slack, maintenance every 10 min)
would leave such a chunk waiting up to ~12 minutes; these settings bound it to
``ABANDONED_CHUNK_BOUND_S`` before the chunk is retried on a live worker.
"""

from __future__ import annotations

from rq import Worker
from rq.job import Job

HEARTBEAT_INTERVAL_S = 5
"""How often a busy worker refreshes its chunk's heartbeat."""
HEARTBEAT_SLACK_S = 10
"""How long past a missed heartbeat a chunk counts as abandoned."""
MAINTENANCE_INTERVAL_S = 15
"""How often each worker looks for abandoned chunks."""
ABANDONED_CHUNK_BOUND_S = HEARTBEAT_INTERVAL_S + HEARTBEAT_SLACK_S + MAINTENANCE_INTERVAL_S
"""Longest wait before a dead worker's chunk is retried (plus the retry interval)."""


class ShadowgtWorker(Worker):
    def __init__(self, *args, **kwargs):
        kwargs.setdefault("job_monitoring_interval", HEARTBEAT_INTERVAL_S)
        kwargs.setdefault("maintenance_interval", MAINTENANCE_INTERVAL_S)
        super().__init__(*args, **kwargs)

    def get_heartbeat_ttl(self, job: Job, working_time: float = 0.0) -> int:
        return self.job_monitoring_interval + HEARTBEAT_SLACK_S
