"""The runner reads POV-Ray's frames once every frame file is whole, and does not wait for POV-Ray's
shutdown (about 0.3 s of its threads polling each other): it kills the process instead
(shadowgt.povray.PovrayRunner._wait; tests/test_startup.py checks the same without the sandbox). A
stand-in POV-Ray under the real sandbox writes its frames the way POV-Ray does and then sleeps, as
POV-Ray's shutdown does, only far longer."""

from __future__ import annotations

import os
import time
import uuid
from pathlib import Path

import numpy as np
import pytest

from shadowgt.errors import PovrayFailed
from shadowgt.povray import PovrayRunner
from tests.proctree import with_argument
from tests.stack import wait_for

W, H = 4, 3


def stand_in(tmp_path: Path, body: str) -> Path:
    fake = tmp_path / "povray-writes-then-sleeps"
    fake.write_text("#!/bin/sh\n" + body)
    fake.chmod(0o755)
    return fake


def ppm(name: str, value: int) -> str:
    """Shell lines writing a W×H 8-bit PPM of one value: its header first, closed, then its pixels
    appended (a close that leaves the file short must not count as the frame)."""
    pixels = "\\" + format(value, "03o")
    return (f"printf 'P6\\n{W} {H}\\n255\\n' > {name}\n"
            f"printf '{pixels * (W * H * 3)}' >> {name}\n")


@pytest.mark.timeout(60)
def test_frames_come_back_when_the_last_is_written_and_povray_is_killed(tmp_path):
    marker = f"{700 + uuid.uuid4().int % 1000}.{os.getpid() % 89}"
    fake = stand_in(tmp_path, ppm("frame0.ppm", 10) + "sleep 1\n" + ppm("frame1.ppm", 20) + f"sleep {marker}\n")
    runner = PovrayRunner(povray=str(fake), sandbox="bwrap", timeout_s=15, per_frame_timeout_s=0)
    t0 = time.monotonic()
    frames = runner.run_unfiltered("camera { location <0,0,-3> look_at 0 }\n", 2, W, H, bits=8, raw=True)
    took = time.monotonic() - t0
    assert [f.shape for f in frames] == [(H, W, 3)] * 2
    assert np.all(frames[0] == 10) and np.all(frames[1] == 20)
    # Not before the second frame was there (1 s after the first), long before the stand-in's sleep ends.
    assert 1.0 <= took < 12, took
    wait_for(lambda: not with_argument(marker), 5, interval_s=0.05, what="the stand-in to be killed")


@pytest.mark.timeout(60)
def test_a_frame_left_short_is_povray_failing_not_a_frame(tmp_path):
    fake = stand_in(tmp_path, f"printf 'P6\\n{W} {H}\\n255\\n' > frame.ppm\necho 'Parse Error: out of memory' >&2\nexit 1\n")
    with pytest.raises(PovrayFailed, match="out of memory"):
        PovrayRunner(povray=str(fake), sandbox="bwrap", timeout_s=40).run_unfiltered("camera {}\n", 1, W, H, bits=8)
