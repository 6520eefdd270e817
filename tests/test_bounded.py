"""shadowgt.bounded: a child process bounded in CPU, memory and wall-clock time, errors in the shadowgt tree."""

from __future__ import annotations

import os
import signal
import time

import psutil
import pytest

from shadowgt.assets import AssetError
from shadowgt.bounded import run_bounded
from shadowgt.errors import (BoundedCpuExceeded, BoundedMemoryExceeded, BoundedProcessDied, BoundedProcessError,
                             BoundedTimeout)

from tests.bounded_helpers import add, allocate, die, refuse, sleep_then_return, spin, write_file

BOUNDS = {"cpu_s": 10, "memory_bytes": 1 << 30, "timeout_s": 30}


def test_the_result_and_the_function_s_own_errors_come_back():
    total, pid = run_bounded(add, 1, 2, kwargs={"c": 3}, **BOUNDS)
    assert total == 6 and pid != os.getpid()
    with pytest.raises(AssetError) as e:
        run_bounded(refuse, "too big", **BOUNDS)
    assert (e.value.msg, e.value.loc, e.value.status) == ("too big", ("file", "x"), 413)  # it pickles whole


def test_memory_past_the_limit_is_bounded_memory_exceeded():
    assert run_bounded(allocate, 10 << 20, **BOUNDS) == 10 << 20
    with pytest.raises(BoundedMemoryExceeded) as e:
        run_bounded(allocate, 4 << 30, cpu_s=10, memory_bytes=1 << 30, timeout_s=30, what="allocating")
    assert isinstance(e.value, BoundedProcessError) and e.value.limit == 1 << 30
    assert str(e.value).startswith("allocating needed more than its 1073741824 bytes")


def test_cpu_past_the_limit_is_bounded_cpu_exceeded():
    t0 = time.monotonic()
    with pytest.raises(BoundedCpuExceeded):
        run_bounded(spin, cpu_s=1, memory_bytes=1 << 30, timeout_s=60)
    assert time.monotonic() - t0 < 30  # CPU seconds, not wall clock: a loaded machine takes longer


def test_wall_clock_past_the_limit_kills_the_child(tmp_path):
    pid_file = tmp_path / "pid"
    run_bounded(add, 1, 2, **BOUNDS)  # the fork server is up: the limit below is the child's alone
    t0 = time.monotonic()
    with pytest.raises(BoundedTimeout):
        run_bounded(sleep_then_return, 60, str(pid_file), cpu_s=10, memory_bytes=1 << 30, timeout_s=2)
    assert time.monotonic() - t0 < 10
    pid = int(pid_file.read_text())
    assert not psutil.pid_exists(pid) or psutil.Process(pid).status() == psutil.STATUS_ZOMBIE


def test_a_child_killed_by_a_signal_is_bounded_process_died():
    with pytest.raises(BoundedProcessDied, match="exited with status -9"):
        run_bounded(die, **BOUNDS)


def test_file_bytes_bounds_what_the_child_writes(tmp_path):
    run_bounded(write_file, str(tmp_path / "a"), 1000, file_bytes=4096, **BOUNDS)
    with pytest.raises(OSError):
        run_bounded(write_file, str(tmp_path / "b"), 10_000, file_bytes=4096, **BOUNDS)
    assert (tmp_path / "b").stat().st_size <= 4096
