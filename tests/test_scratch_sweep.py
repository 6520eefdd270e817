"""A SIGKILLed worker leaves its POV-Ray scratch folders in /dev/shm; the next worker to start
sweeps them, and never touches a live process's folder (issue 14, "Also")."""

from __future__ import annotations

import os
import signal
import subprocess
from pathlib import Path

from shadowgt.povray import SCRATCH_PREFIX, boot_id, process_start_ticks, scratch_prefix
from tests.proctree import descendants
from tests.stack import stop_process, wait_for
from tests.test_cancel import LONG_JOB

SHM = Path("/dev/shm")


def folders_of(pids: set[int]) -> list[Path]:
    out = []
    for d in SHM.glob(SCRATCH_PREFIX + "*"):
        parts = d.name[len(SCRATCH_PREFIX):].split("-")
        if len(parts) >= 3 and parts[1].isdigit() and int(parts[1]) in pids:
            out.append(d)
    return out


def dead_pid() -> int:
    p = subprocess.Popen(["true"])
    p.wait()
    return p.pid


def test_a_killed_workers_scratch_is_swept_and_live_folders_are_kept(stack):
    client, worker, data, tmp = stack
    job = client.post("/v1/jobs", json=LONG_JOB).json()
    a = worker(SHADOWGT_RENDER_PROCESSES="2")
    left = wait_for(lambda: folders_of(descendants(a.pid)), 90, interval_s=0.1, what="worker A's scratch folders")
    os.killpg(a.pid, signal.SIGKILL)
    a.wait(timeout=10)
    wait_for(lambda: not descendants(a.pid), 10, what="worker A's processes to be gone")
    assert all(d.is_dir() for d in left), "the folders must outlive a SIGKILLed worker for this test"
    assert client.delete(job["status_url"]).status_code == 200  # nothing left to render

    # Folders of a live process (this test), of a dead pid, of another boot, and one not ours.
    live = SHM / (scratch_prefix() + "live")
    gone_pid = dead_pid()
    dead = SHM / f"{SCRATCH_PREFIX}{boot_id()}-{gone_pid}-{process_start_ticks(os.getpid())}-dead"
    other_boot = SHM / f"{SCRATCH_PREFIX}{'f' * 8 if boot_id() != 'f' * 8 else 'e' * 8}-{os.getpid()}-" \
                       f"{process_start_ticks(os.getpid())}-oldboot"
    foreign = SHM / f"{SCRATCH_PREFIX}not-one-of-ours-{os.getpid()}"
    made = [live, dead, other_boot, foreign]
    try:
        for d in made:
            d.mkdir()
            (d / "scene.pov").write_text("x")
        b = worker()
        wait_for(lambda: not any(d.exists() for d in left + [dead, other_boot]), 60, what="the sweep at worker start")
        assert live.is_dir() and (live / "scene.pov").is_file()
        assert foreign.is_dir()
        stop_process(b)
    finally:
        for d in made:
            if d.exists():
                for f in d.iterdir():
                    f.unlink()
                d.rmdir()
