"""Cancel while POV-Ray runs: a chunk watches its job's status and stops its processes.

``DELETE /v1/jobs/{id}`` only sets the job's status in Redis. A chunk running
under :class:`CancelWatch` reads that status every ``CANCEL_POLL_S`` seconds in a
thread of its own; once the job is canceled (or failed) it sets an event that the
chunk's :class:`~shadowgt.povray.PovrayRunner` polls while POV-Ray runs, so every
running POV-Ray process is killed with its process group within about twice
``CANCEL_POLL_S`` and no new one starts. Frames that end after the cancel are not
recorded (the frame-recording script refuses a canceled job).
"""

from __future__ import annotations

import logging
import threading

import redis

from shadowgt.queue import JobStatus, job_key
from shadowgt.settings import CANCEL_POLL_S

log = logging.getLogger("shadowgt.worker")

STOPPING = {JobStatus.canceled.value.encode(), JobStatus.failed.value.encode()}


class CancelWatch:
    """Context manager: ``event`` is set once job ``job_id`` is canceled or failed.

    ``key`` and ``stopping`` watch another hash's ``status`` (a fit's task state) for other values.
    """

    def __init__(self, connection: redis.Redis, job_id: str, poll_s: float = CANCEL_POLL_S, *,
                 key: str | None = None, stopping: set[bytes] | None = None):
        self.connection = connection
        self.job_id = job_id
        self.poll_s = poll_s
        self.key = key or job_key(job_id)
        self.stopping = STOPPING if stopping is None else stopping
        self.event = threading.Event()
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"cancel-watch-{job_id[:8]}", daemon=True)

    def _run(self) -> None:
        while not self._done.wait(self.poll_s):
            try:
                status = self.connection.hget(self.key, "status")
            except redis.RedisError:
                continue  # Redis away for a moment: the chunk's own calls will notice too
            if status in self.stopping:
                log.warning("job %s is %s: stopping its POV-Ray processes", self.job_id, status.decode())
                self.event.set()
                return

    def __enter__(self) -> "CancelWatch":
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._done.set()
        self._thread.join(timeout=5)
