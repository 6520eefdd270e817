"""The RQ worker shadowgt runs: RQ's, with abandoned chunks found quickly, while busy too, and said so.

RQ notices a chunk whose worker died (SIGKILL, a lost host) only when the chunk's heartbeat
has expired *and* a live worker runs its maintenance. RQ's defaults (heartbeat every 30 s plus
60 s of slack, maintenance every 10 min, and only between jobs or when an idle worker's
blocking dequeue times out) would leave such a chunk waiting up to ~12 minutes, or for as long
as the finding worker's own chunk runs. Here a worker runs maintenance every
``MAINTENANCE_INTERVAL_S`` whether idle (its dequeue times out every ``POLL_S``) or busy (from
the loop that watches its work horse, every ``HEARTBEAT_INTERVAL_S``), so a dead worker's chunk
is retried within ``ABANDONED_CHUNK_BOUND_S``; each abandoned chunk found is logged (which
worker had it, which job and frames, what became of it).
"""

from __future__ import annotations

import logging
import os
import sys

from rq import Worker, worker_registration
from rq.exceptions import NoSuchJobError
from rq.job import Job, JobStatus
from rq.registry import StartedJobRegistry, clean_registries
from rq.utils import current_timestamp, now

from shadowgt.povray import sweep_dead_scratch
from shadowgt.sandbox import WORKER_REGISTRATION_S, check_sandbox, register_worker
from shadowgt.stack import die_with_parent

log = logging.getLogger("shadowgt.worker")

HEARTBEAT_INTERVAL_S = 5
"""How often a busy worker refreshes its chunk's heartbeat (and checks whether maintenance is due)."""
HEARTBEAT_SLACK_S = 10
"""How long past a missed heartbeat a chunk counts as abandoned."""
MAINTENANCE_INTERVAL_S = 15
"""How often each worker looks for abandoned chunks."""
POLL_S = HEARTBEAT_INTERVAL_S
"""An idle worker's blocking dequeue times out this often to see whether maintenance is due (RQ's
default, ``worker_ttl`` − 15 s, would add 15 s to the bound)."""
MAINTENANCE_LOCK_S = MAINTENANCE_INTERVAL_S
"""RQ holds its maintenance lock for 899 s and the started registry's cleanup lock for 300 s; a
worker that dies holding either (killed, or Redis went away mid-maintenance and append-only Redis
kept the lock) would stop everyone's maintenance, abandoned chunks included, that long."""
ABANDONED_CHUNK_BOUND_S = HEARTBEAT_INTERVAL_S + HEARTBEAT_SLACK_S + MAINTENANCE_INTERVAL_S + POLL_S + 1
"""Longest wait from a worker's death to its chunk back on the queue, while any live worker runs, busy
or idle: the last heartbeat is at most ``HEARTBEAT_INTERVAL_S`` old and lasts ``HEARTBEAT_SLACK_S`` more;
every live worker cleans at least every ``MAINTENANCE_INTERVAL_S + POLL_S``; RQ's registry scores are
whole seconds (+1). A worker that starts after the death cleans at once, then on the same clock."""
INTERMEDIATE_GRACE_S = HEARTBEAT_SLACK_S
"""A chunk a worker took off the queue but never started (it died within those milliseconds) is
retried once two cleanings this far apart found it so (RQ waits 60 s)."""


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


def describe(job: Job) -> str:
    """What an RQ job is, in the words of the log: a chunk's job and frames, or the task."""
    if job.func_name == "worker.jobs.render_chunk" and len(job.args) == 3:
        job_id, first, stop = job.args
        return f"chunk {job.id} (job {job_id}, frames {first}-{stop - 1})"
    return f"{job.func_name.rsplit('.', 1)[-1]} {job.id}"


class ShadowgtWorker(Worker):
    def __init__(self, *args, sandbox: str = "bwrap", **kwargs):
        self.sandbox = sandbox
        kwargs.setdefault("job_monitoring_interval", HEARTBEAT_INTERVAL_S)
        kwargs.setdefault("maintenance_interval", MAINTENANCE_INTERVAL_S)
        kwargs.setdefault("worker_ttl", MAINTENANCE_INTERVAL_S + 15)
        self._worker_pid = os.getpid()
        super().__init__(*args, **kwargs)

    @property
    def dequeue_timeout(self) -> int:
        return POLL_S

    @property
    def connection_timeout(self) -> int:
        # RQ derives the socket timeout from the dequeue timeout; keep the one it had (25 s).
        return self.worker_ttl - 5

    def heartbeat(self, timeout=None, pipeline=None):
        super().heartbeat(timeout, pipeline)
        # /healthz counts the workers that run POV-Ray without a sandbox.
        register_worker(self.connection, self.name, self.sandbox, max(WORKER_REGISTRATION_S, self.worker_ttl + 60))

    def get_heartbeat_ttl(self, job: Job, working_time: float = 0.0) -> int:
        return self.job_monitoring_interval + HEARTBEAT_SLACK_S

    def maintain_heartbeats(self, job, execution):
        super().maintain_heartbeats(job, execution)
        # Busy with a chunk of its own, a worker still looks for others' abandoned ones: the only
        # live worker may be busy for minutes.
        if self.should_run_maintenance_tasks:
            self.run_maintenance_tasks()

    def setup_work_horse_signals(self):
        super().setup_work_horse_signals()
        # The horse dies with its worker: a SIGKILLed worker leaves no horse finishing its chunk
        # unseen (the chunk is found abandoned and retried), and `shadowgt up` leaves none behind.
        die_with_parent()
        if os.getppid() != self._worker_pid:
            os._exit(1)

    def clean_registries(self) -> None:
        for queue in self.queues:
            if self.connection.set(queue.registry_cleaning_key, 1, nx=True, ex=MAINTENANCE_LOCK_S):
                try:
                    self._clean_queue(queue)
                finally:
                    queue.release_maintenance_lock()
        self.last_cleaned_at = now()

    def _clean_queue(self, queue) -> None:
        registry = StartedJobRegistry(queue=queue)
        # A cleanup lock left by a worker that died mid-cleanup must not outlive the bound.
        if self.connection.ttl(registry.cleanup_lock_key) > MAINTENANCE_LOCK_S:
            self.connection.expire(registry.cleanup_lock_key, MAINTENANCE_LOCK_S)
        found = self._abandoned(registry)
        clean_registries(queue, self._exc_handlers)
        worker_registration.clean_worker_registry(queue)
        for job, late_s in found:
            self._report(job, f"its worker {job.worker_name or '?'} missed its heartbeat ({late_s:.0f} s late)")
        self._clean_intermediate(queue, registry)

    def _abandoned(self, registry: StartedJobRegistry) -> list[tuple[Job, float]]:
        """Started jobs whose heartbeat has expired (what RQ's cleanup is about to retry), with how late."""
        stamp = current_timestamp()
        out = []
        for entry, score in self.connection.zrangebyscore(registry.key, 0, stamp, withscores=True):
            try:
                job = Job.fetch(registry.parse_job_id(entry), connection=self.connection)
            except NoSuchJobError:
                continue
            if job.get_status(refresh=False) == JobStatus.STARTED:
                out.append((job, stamp - score))
        return out

    def _clean_intermediate(self, queue, registry: StartedJobRegistry) -> None:
        """RQ's intermediate-queue cleanup, sooner: a job taken off the queue but never started."""
        iq = queue.intermediate_queue
        started = set(registry.get_job_ids(cleanup=False))
        for job_id in iq.get_job_ids():
            if job_id in started:
                continue
            job = queue.fetch_job(job_id)
            if job is None:
                iq.remove(job_id)
                continue
            if iq.set_first_seen(job_id):
                continue  # seen for the first time: a live worker may be starting it this very moment
            first_seen = iq.get_first_seen(job_id)
            if first_seen is not None and (now() - first_seen).total_seconds() >= INTERMEDIATE_GRACE_S:
                self.handle_job_failure(job, queue, exc_string="Job was taken off the queue but never started.")
                iq.remove(job_id)
                self._report(job, "taken off the queue by a worker that never started it")

    def _report(self, job: Job, why: str) -> None:
        job.refresh()
        status = job.get_status()
        fate = (f"re-queued ({job.retries_left} retries left)" if status == JobStatus.QUEUED
                else "failed: no retries left" if status == JobStatus.FAILED else f"now {status}")
        log.warning("worker %s: %s found abandoned: %s; %s", self.name, describe(job), why, fate)
