"""The load-test script stays runnable: a tiny run, every job complete exactly once."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.timeout(600)  # the script's own bound is 300 s (a 120 s run, then the wait for its jobs)
def test_load_script_small_run(tmp_path):
    out = tmp_path / "load.json"
    r = subprocess.run([sys.executable, str(ROOT / "bench" / "load.py"), "--clients", "4", "--time-limit-s", "120",
                        "--json", str(out)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    res = json.loads(out.read_text())
    assert res["jobs_finished_complete"] == 4 and res["jobs_lost"] == 0 and res["jobs_duplicated"] == 0
    assert res["errors_5xx"] == 0 and res["status_p99_ms"] > 0
