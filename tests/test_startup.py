"""Start-up: what `import shadowgt` and `shadowgt --help` load, the sun without pvlib's package,
and a POV-Ray whose output is whole is not waited for.

Speed itself is measured by bench/latency.py; these tests fail when the cause of a slow start
comes back (an eager import, a wait for POV-Ray's exit), whatever the machine's load.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

HEAVY = ("pydantic", "numpy", "pandas", "pvlib", "scipy", "PIL", "cv2", "trimesh", "shapely", "redis", "rq",
         "timezonefinder", "av", "h5py")
"""Modules of a second or a tenth of one each (on two shared cores) that neither needs."""


def _loaded_after(code: str) -> list[str]:
    probe = code + f"\nimport sys, json\nprint(json.dumps([m for m in {HEAVY!r} if m in sys.modules]))"
    r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_import_shadowgt_loads_no_heavy_module():
    assert _loaded_after("import shadowgt") == []


def test_help_loads_no_heavy_module():
    code = ("import contextlib, io, shadowgt.cli\n"
            "with contextlib.redirect_stdout(io.StringIO()) as out:\n"
            "    try:\n        shadowgt.cli.main(['--help'])\n    except SystemExit:\n        pass\n"
            "assert 'render' in out.getvalue()\n"
            "for sub in ('render', 'sun', 'evaluate', 'up', 'api', 'worker'):\n"
            "    with contextlib.redirect_stdout(io.StringIO()):\n"
            "        try:\n            shadowgt.cli.main([sub, '--help'])\n        except SystemExit:\n            pass")
    assert _loaded_after(code) == []


def test_public_names_resolve_on_first_use():
    code = ("import shadowgt\n"
            "assert set(shadowgt.__all__) <= set(dir(shadowgt))\n"
            "ns = {}\nexec('from shadowgt import *', ns)\n"
            "assert set(shadowgt.__all__) <= set(ns), set(shadowgt.__all__) - set(ns)\n"
            "assert ns['render'] is shadowgt.render and shadowgt.JobRequest.__name__ == 'JobRequest'\n"
            "try:\n    shadowgt.no_such_name\nexcept AttributeError as e:\n    assert 'no_such_name' in str(e)\n"
            "else:\n    raise AssertionError('an unknown name resolved')")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr


def test_planning_a_request_does_not_import_the_pvlib_package():
    # pvlib's __init__ imports all of pvlib and scipy (most of a second); the SPA needs neither.
    code = ("import json, shadowgt\nfrom shadowgt.plan import plan_frames\n"
            "plan = plan_frames(shadowgt.JobRequest.model_validate(json.load(open('examples/paper_cylinder.json'))))\n"
            "assert len(plan) == 301")
    loaded = _loaded_after(code)
    assert "pvlib" not in loaded and "scipy" not in loaded, loaded


@pytest.mark.parametrize("place", [(20.57, -100.37, 1857.0), (-33.9, 151.2, 0.0), (78.2, 15.6, 30.0)])
def test_sun_positions_are_pvlib_spa_python_bit_for_bit(place):
    import pvlib

    from shadowgt.sun import spa_sun_position

    lat, lon, elev = place
    times = pd.date_range("2012-06-23T00:00Z", periods=500, freq="1037s").append(
        pd.date_range("1999-12-31T12:00Z", periods=50, freq="7D"))
    ours = spa_sun_position(times, lat, lon, elev, temperature_c=25.0)
    df = pvlib.solarposition.spa_python(
        times, lat, lon, altitude=elev, pressure=float(pvlib.atmosphere.alt2pres(elev)), temperature=25.0,
        delta_t=pvlib.spa.calculate_deltat(times.year.to_numpy(), times.month.to_numpy()), how="numpy")
    assert np.array_equal(ours.azimuth_deg, df["azimuth"].to_numpy())
    assert np.array_equal(ours.elevation_deg, df["elevation"].to_numpy())
    assert np.array_equal(ours.apparent_elevation_deg, df["apparent_elevation"].to_numpy())


# --- POV-Ray is not waited for once its output is whole ----------------------------------------

def _fake_povray(tmp_path, body: str):
    path = tmp_path / "povray-fake"
    path.write_text("#!/bin/sh\n" + body)
    path.chmod(0o755)
    return str(path)


def _linger(tmp_path) -> str:
    """A ``sleep`` command line no other process has: the fake's lingering process, found by pgrep."""
    return f"sleep 300.{abs(hash(str(tmp_path))) % 10**9:09d}"


def _running(command: str) -> list[str]:
    return subprocess.run(["pgrep", "-f", command], capture_output=True, text=True).stdout.split()


@pytest.mark.timeout(60)
def test_a_povray_that_lingers_after_writing_its_frame_is_not_waited_for(tmp_path):
    from shadowgt.povray import PovrayRunner

    # Like POV-Ray 3.7: the frame is written front to back, then the process goes on polling.
    linger = _linger(tmp_path)
    fake = _fake_povray(tmp_path, "printf 'P6\\n2 1\\n255\\n' > frame.ppm\nsleep 0.2\n"
                                  f"printf 'abcdef' >> frame.ppm\nexec {linger}\n")
    runner = PovrayRunner(povray=fake, sandbox="off", timeout_s=120)
    [img] = runner.run_unfiltered("// a scene", 1, 2, 1, bits=8, raw=True)  # not after 300 s: the timeout fails first
    assert img.tolist() == [[[97, 98, 99], [100, 101, 102]]]
    assert _running(linger) == []  # its process group was killed, not left behind


@pytest.mark.timeout(60)
def test_a_half_written_frame_is_waited_for_until_the_timeout(tmp_path):
    from shadowgt.errors import PovrayTimeout
    from shadowgt.povray import PovrayRunner

    linger = _linger(tmp_path)
    fake = _fake_povray(tmp_path, f"printf 'P6\\n2 1\\n255\\nabc' > frame.ppm\nexec {linger}\n")
    runner = PovrayRunner(povray=fake, sandbox="off", timeout_s=1.5, per_frame_timeout_s=0)
    with pytest.raises(PovrayTimeout):
        runner.run_unfiltered("// a scene", 1, 2, 1, bits=8, raw=True)
    assert _running(linger) == []


@pytest.mark.timeout(120)
def test_every_frame_of_a_batch_must_be_whole_before_povray_is_left(tmp_path):
    from shadowgt.povray import PovrayRunner

    # Three frames, the last written after a pause: returning at the first whole file would
    # hand back too few frames (PovrayOutputInvalid) or read the last one half written.
    body = "".join(f"printf 'P6\\n1 1\\n255\\n{c}{c}{c}' > frame{i}.ppm\nsleep 0.3\n" for i, c in enumerate("xyz"))
    fake = _fake_povray(tmp_path, body + f"exec {_linger(tmp_path)}\n")
    runner = PovrayRunner(povray=fake, sandbox="off", timeout_s=60)
    imgs = runner.run_unfiltered("// a scene", 3, 1, 1, bits=8, raw=True)
    assert [chr(int(im[0, 0, 0])) for im in imgs] == ["x", "y", "z"]
