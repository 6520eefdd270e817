"""One instrumented POV-Ray render: the same command line as shadowgt/povray.py's PovrayRunner,
with the statistics stream on (``+GS`` instead of ``-GA``), so that POV-Ray's own "Parse Time",
"Bounding Time" and "Trace Time" can be set against the process's wall and CPU time."""

from __future__ import annotations

import os
import re
import resource
import subprocess
import tempfile
import time
from importlib import resources as ires
from pathlib import Path

_TIME = r"{}:\s+\d+ hours\s+\d+ minutes\s+\d+ seconds \(([\d.]+) seconds\)"


def _seconds(name: str, text: str) -> float:
    return sum(float(x) for x in re.findall(_TIME.format(name), text))


def instrumented_render(scene_text: str, width: int, height: int, *, region=None, antialias: bool = False) -> dict:
    """Render a one-frame scene; wall, parse, bounding, trace and child CPU seconds, and the PPM read time."""
    from shadowgt.povray import read_ppm

    with tempfile.TemporaryDirectory(prefix="shadowgt-bench-pov-", dir="/dev/shm" if os.access("/dev/shm", os.W_OK) else None) as work:
        wd = Path(work)
        (wd / ".povray" / "3.7").mkdir(parents=True)
        (wd / ".povray" / "3.7" / "povray.conf").write_text(
            ires.files("povtemplates").joinpath("povray.conf").read_text(encoding="utf-8"), encoding="utf-8")
        (wd / "empty.ini").write_text("", encoding="utf-8")
        (wd / "scene.pov").write_text(scene_text, encoding="utf-8")
        args = ["povray", "+Iscene.pov", "+Oframe.ppm", "+FP16", f"+W{width}", f"+H{height}", "-D", "-P", "-V", "+GS",
                "+Q4", "File_Gamma=1.0", "+WT1"]
        args += ["+A0.05", "+AM2", "+R2"] if antialias else ["-A"]
        if region is not None:
            args += [f"+SR{region.row0 + 1}", f"+ER{region.row1 + 1}", f"+SC{region.col0 + 1}", f"+EC{region.col1 + 1}"]
        env = {"HOME": str(wd), "POVINI": str(wd / "empty.ini"), "PATH": os.environ.get("PATH", "/usr/bin:/bin"),
               "LANG": "C"}
        ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        p = subprocess.run(args, cwd=wd, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                           stderr=subprocess.PIPE, timeout=600)
        wall = time.perf_counter() - t0
        ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        err = p.stderr.decode("utf-8", "replace")
        if p.returncode != 0:
            raise RuntimeError(f"povray failed ({p.returncode}): {err[-1500:]}")
        t1 = time.perf_counter()
        img = read_ppm(wd / "frame.ppm")
        read_s = time.perf_counter() - t1
    parse = _seconds("Parse Time", err)
    bounding = _seconds("Bounding Time", err)
    trace = _seconds("Trace Time", err)
    cpu = (ru1.ru_utime - ru0.ru_utime) + (ru1.ru_stime - ru0.ru_stime)
    return {"wall_s": wall, "parse_s": parse, "bounding_s": bounding, "trace_s": trace,
            "startup_s": max(wall - parse - bounding - trace, 0.0), "cpu_s": cpu, "read_ppm_s": read_s,
            "image": img, "stats_found": "Trace Time" in err}
