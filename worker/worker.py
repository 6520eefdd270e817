"""The RQ worker shadowgt runs: RQ's, with abandoned chunks noticed quickly.

RQ notices a chunk whose worker died (SIGKILL, a lost host) only when the
chunk's heartbeat has expired *and* a live worker runs its maintenance. RQ's
defaults (heartbeat every 30 s plus 60 s of slack, maintenance every 10 min)
would leave such a chunk waiting up to ~12 minutes; these settings bound it to
``ABANDONED_CHUNK_BOUND_S`` before the chunk is retried on a live worker.
"""

from __future__ import annotations

import logging
import sys

from rq import Worker, worker_registration
from rq.job import Job
from rq.registry import clean_registries
from rq.utils import now

from shadowgt.povray import sweep_dead_scratch
from shadowgt.sandbox import WORKER_REGISTRATION_S, check_sandbox, register_worker

log = logging.getLogger("shadowgt.worker")

HEARTBEAT_INTERVAL_S = 5
"""How often a busy worker refreshes its chunk's heartbeat."""
HEARTBEAT_SLACK_S = 10
"""How long past a missed heartbeat a chunk counts as abandoned."""
MAINTENANCE_INTERVAL_S = 15
"""How often each worker looks for abandoned chunks."""
MAINTENANCE_LOCK_S = MAINTENANCE_INTERVAL_S
"""RQ holds its maintenance lock for 899 s; a worker that dies holding it (Redis went
away mid-maintenance, and append-only Redis kept the lock) would stop everyone's
maintenance, abandoned chunks included, for 15 minutes."""
ABANDONED_CHUNK_BOUND_S = HEARTBEAT_INTERVAL_S + HEARTBEAT_SLACK_S + MAINTENANCE_INTERVAL_S
"""Longest wait before a dead worker's chunk is retried (plus the retry interval)."""


class SandboxRefused(SystemExit):
    """The worker will not start: its sandbox cannot run and ``SHADOWGT_SANDBOX=off`` is not set."""


def prepare_host(sandbox: str, out=sys.stderr) -> None:
    """What a worker does once before taking work: sweep dead workers' scratch folders, check its sandbox.

    Raises
    ------
    SandboxRefused
        When ``sandbox`` is ``"bwrap"`` and a trivial sandboxed command fails.
    """
    swept = sweep_dead_scratch()
    if swept:
        print(f"shadowgt worker: removed {len(swept)} scratch folder(s) of dead workers", file=out)
    why = check_sandbox(sandbox)
    if why is not None:
        print(f"shadowgt worker: refusing to start: the POV-Ray sandbox ({sandbox}) cannot run here: {why}. "
              "Fix it, or set SHADOWGT_SANDBOX=off to run POV-Ray unconfined.", file=out)
        raise SandboxRefused(3)
    if sandbox == "off":
        print("shadowgt worker: SHADOWGT_SANDBOX=off: POV-Ray runs WITHOUT a sandbox (only the scene filter "
              "stands between a scene and this machine)", file=out)
    else:
        print(f"shadowgt worker: POV-Ray runs in the {sandbox} sandbox", file=out)
    out.flush()


class ShadowgtWorker(Worker):
    def __init__(self, *args, sandbox: str = "bwrap", **kwargs):
        self.sandbox = sandbox
        kwargs.setdefault("job_monitoring_interval", HEARTBEAT_INTERVAL_S)
        kwargs.setdefault("maintenance_interval", MAINTENANCE_INTERVAL_S)
        # An idle worker blocks on the queue for worker_ttl - 15 s between maintenance checks.
        kwargs.setdefault("worker_ttl", MAINTENANCE_INTERVAL_S + 15)
        super().__init__(*args, **kwargs)

    def heartbeat(self, timeout=None, pipeline=None):
        super().heartbeat(timeout, pipeline)
        # /healthz counts the workers that run POV-Ray without a sandbox.
        register_worker(self.connection, self.name, self.sandbox, max(WORKER_REGISTRATION_S, self.worker_ttl + 60))

    def get_heartbeat_ttl(self, job: Job, working_time: float = 0.0) -> int:
        return self.job_monitoring_interval + HEARTBEAT_SLACK_S

    def clean_registries(self) -> None:
        for queue in self.queues:
            if self.connection.set(queue.registry_cleaning_key, 1, nx=True, ex=MAINTENANCE_LOCK_S):
                try:
                    clean_registries(queue, self._exc_handlers)
                    worker_registration.clean_worker_registry(queue)
                    queue.intermediate_queue.cleanup(self, queue)
                finally:
                    queue.release_maintenance_lock()
        self.last_cleaned_at = now()
