"""Functions tests/test_bounded.py runs in bounded children: a module that imports next to nothing,
so each child starts in milliseconds."""

from __future__ import annotations

import os
import signal
import time


def add(a, b, *, c=0):
    return a + b + c, os.getpid()


def refuse(msg):
    from shadowgt.assets import AssetError

    raise AssetError(msg, loc=("file", "x"), status=413)


def allocate(n_bytes):
    import numpy as np

    return int(np.zeros(n_bytes, np.uint8).size)  # calloc: no page is touched, whatever the size


def spin():
    while True:
        pass


def sleep_then_return(s, pid_file):
    with open(pid_file, "w") as f:
        f.write(str(os.getpid()))
    time.sleep(s)
    return "late"


def die():
    os.kill(os.getpid(), signal.SIGKILL)


def write_file(path, n):
    with open(path, "wb") as f:
        f.write(b"x" * n)
