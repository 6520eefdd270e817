"""Shared helpers: paths, timing, machine description, Markdown tables, known-sun plans."""

from __future__ import annotations

import atexit
import copy
import json
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from datetime import datetime, timezone
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

EXAMPLES = ROOT / "examples"


def log(msg: str) -> None:
    print(f"[bench {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def load_example(name: str) -> dict:
    return json.loads((EXAMPLES / name).read_text(encoding="utf-8"))


def with_output(request: dict, **output) -> dict:
    r = copy.deepcopy(request)
    r["output"] = dict(output)
    return r


def with_camera(request: dict, **camera) -> dict:
    r = copy.deepcopy(request)
    r["camera"].update(camera)
    return r


@contextmanager
def scratch(prefix: str = "shadowgt-bench-"):
    """A temporary folder on the ordinary disk (where a job's files would go), removed afterwards."""
    d = tempfile.mkdtemp(prefix=prefix)
    try:
        yield Path(d)
    finally:
        shutil.rmtree(d, ignore_errors=True)


class TreeCpu:
    """CPU seconds used by this process and everything it starts, sandboxed POV-Ray included.

    ``os.times``' children fields miss POV-Ray under bubblewrap (bubblewrap's outer process learns
    its child's exit through a pipe and never waits for it, so the kernel charges that CPU to no
    one we wait for). A cgroup counts every task in it whatever the waits: this process joins a
    cgroup v1 ``cpuacct`` group of its own when it can make one (root), and ``seconds()`` reads it;
    elsewhere ``seconds()`` is None.
    """

    ROOT = "/sys/fs/cgroup/cpuacct"

    def __init__(self):
        self.path = None
        try:
            path = os.path.join(self.ROOT, f"shadowgt-bench-{os.getpid()}")
            os.makedirs(path, exist_ok=True)
            with open(os.path.join(path, "cgroup.procs"), "w") as fh:
                fh.write(str(os.getpid()))
            self.path = path
            atexit.register(self._leave)
        except OSError:
            self.path = None

    def _leave(self) -> None:
        try:
            with open(os.path.join(self.ROOT, "cgroup.procs"), "w") as fh:
                fh.write(str(os.getpid()))
            os.rmdir(self.path)
        except OSError:
            pass

    def seconds(self) -> float | None:
        if self.path is None:
            return None
        try:
            with open(os.path.join(self.path, "cpuacct.usage")) as fh:
                return int(fh.read()) / 1e9
        except (OSError, ValueError):
            return None


def write_section(page: Path, begin: str, end: str, md: str) -> None:
    """Put ``md`` (which starts with ``begin`` and ends with ``end``) into ``page`` in place of the
    section between those markers, or at its end; a missing page starts as "# Benchmarks"."""
    text = page.read_text() if page.exists() else "# Benchmarks\n"
    if begin in text and end in text:
        text = text[: text.index(begin)] + md + text[text.index(end) + len(end):]
    else:
        text = text.rstrip() + "\n\n" + md + "\n"
    page.write_text(text)


def publish(results: dict, section: str | None = None, *, json_path: Path | str | None = None,
            page: Path | str | None = None, markers: tuple[str, str] | None = None, printed: str | None = None,
            indent: int = 2, default=None, newline: bool = False) -> None:
    """The ending every benchmark shares: its figures as JSON, its section of the page, what it found on stdout.

    Parameters
    ----------
    results : dict
        The figures, written to ``json_path`` (``json.dumps(results, indent=indent, default=default)``,
        with a final newline when ``newline``); nothing is written without a path.
    section : str, optional
        The benchmark's Markdown, from its begin marker to its end marker (``markers``), put into
        ``page`` in place of the section between them (:func:`write_section`: the rest of the
        page stays as it is).
    printed : str, optional
        What to print instead of ``section``; ``""`` prints nothing.
    """
    if json_path is not None:
        Path(json_path).write_text(json.dumps(results, indent=indent, default=default) + ("\n" if newline else ""),
                                   encoding="utf-8")
    if section is not None and page is not None:
        if markers is None:
            raise ValueError("a section needs its (begin, end) markers")
        write_section(Path(page), *markers, section)
    text = section if printed is None else printed
    if text:
        print(text)


class Timer:
    def __enter__(self):
        self.t0 = time.perf_counter()
        return self

    def __exit__(self, *exc):
        self.s = time.perf_counter() - self.t0


def known_sun_plan(suns: list[tuple[float, float]]):
    """A FramePlan whose frames have the given (scene azimuth, apparent elevation) suns, degrees."""
    from shadowgt.plan import FramePlan

    return FramePlan.for_known_suns(suns)


def render_sequence(request_dict: dict, plan, indices=None, *, processes: int | None = None,
                    read_masks: bool = False) -> dict:
    """Render ``indices`` of ``plan`` with FrameRenderer (default processes) into a scratch store.

    Returns wall seconds (FrameRenderer.render: render, masks, PNG encoding, atomic writes),
    the results, and the masks read back afterwards when asked (not timed)."""
    from shadowgt.request import JobRequest
    from shadowgt.store import FileKind, FrameStore
    from shadowgt.mask import read_mask_png
    from shadowgt.pipeline import FrameRenderer, FrameStatus

    req = JobRequest.model_validate(request_dict)
    indices = list(range(len(plan))) if indices is None else [int(i) for i in indices]
    with scratch() as d:
        store = FrameStore(d)
        fr = FrameRenderer(req, plan, store, processes=processes)
        t0 = time.perf_counter()
        results = fr.render(indices)
        wall = time.perf_counter() - t0
        failed = [r for r in results if r.status is not FrameStatus.done]
        if failed:
            raise RuntimeError(f"{len(failed)} frames failed, first: {failed[0].error}")
        masks = [read_mask_png(store.frame_path(FileKind.mask, i)) for i in indices] if read_masks else None
    return {"wall_s": wall, "frames": len(indices), "processes": fr.processes, "results": results, "masks": masks}


# ---------------------------------------------------------------------------
# machine description


def _run(cmd: list[str]) -> str:
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=20)
        return (p.stdout + p.stderr).strip()
    except (OSError, subprocess.TimeoutExpired) as e:
        return f"({cmd[0]}: {e})"


def machine_info() -> dict:
    cpu_model, flags_mhz = "unknown", ""
    try:
        text = Path("/proc/cpuinfo").read_text()
        m = re.search(r"^model name\s*:\s*(.+)$", text, re.M)
        cpu_model = m.group(1).strip() if m else cpu_model
        m = re.search(r"^cpu MHz\s*:\s*(.+)$", text, re.M)
        flags_mhz = m.group(1).strip() if m else ""
        logical = len(re.findall(r"^processor\s*:", text, re.M))
    except OSError:
        logical = os.cpu_count() or 0
    pov = _run(["povray", "--version"])
    pov_line = next((ln for ln in pov.splitlines() if ln.startswith("POV-Ray")), pov.splitlines()[0] if pov else "?")
    head = _run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"])
    dirty = [ln for ln in _run(["git", "-C", str(ROOT), "status", "--porcelain"]).splitlines() if ln.strip()]
    return {
        "git": f"{head}" + (f" + {len(dirty)} uncommitted paths in the working tree" if dirty else " (clean)"),
        "date_utc": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "cpu_model": cpu_model,
        "cpu_mhz": flags_mhz,
        "cpuinfo_processors": logical,
        "nproc": _run(["nproc"]),
        "free_g": _run(["free", "-g"]),
        "povray": pov_line,
        "python": f"{platform.python_implementation()} {platform.python_version()}",
        "platform": platform.platform(),
        "redis": _run(["redis-server", "--version"]).split(" sha=")[0],
    }


# ---------------------------------------------------------------------------
# Markdown


def md_table(headers: list[str], rows: list[list], align: str | None = None) -> str:
    align = align or ("l" + "r" * (len(headers) - 1))
    sep = ["---:" if a == "r" else ":---" for a in align]
    out = ["| " + " | ".join(headers) + " |", "| " + " | ".join(sep) + " |"]
    for r in rows:
        out.append("| " + " | ".join(str(c) for c in r) + " |")
    return "\n".join(out)


def f(x: float, digits: int = 2) -> str:
    if x is None:
        return "—"
    if isinstance(x, float) and not np.isfinite(x):
        return "∞"
    return f"{x:,.{digits}f}"


def hms(seconds: float) -> str:
    if seconds >= 3600:
        return f"{seconds / 3600:.2f} h"
    if seconds >= 60:
        return f"{seconds / 60:.1f} min"
    return f"{seconds:.1f} s"


# ---------------------------------------------------------------------------
# the analytic reference (tests/analytic.py), computed on both cores, untimed


def _ref_one(args):
    from tests.analytic import reference_masks

    camera, objects, az, el, ground_z = args
    shadow, _ = reference_masks(camera, objects, az, el, ground_z)
    return np.packbits(shadow), shadow.shape


def reference_shadows(camera: dict, objects: list[dict], suns: list[tuple[float, float]], ground_z: float = 0.0,
                      processes: int | None = None) -> list[np.ndarray]:
    """Analytic cast-shadow masks, one per (azimuth, elevation) sun, (H, W) bool each."""
    import multiprocessing as mp

    jobs = [(camera, objects, float(az), float(el), ground_z) for az, el in suns]
    procs = processes or min(len(jobs), os.cpu_count() or 1, 4)
    if procs > 1 and len(jobs) > 1:
        with mp.get_context("fork").Pool(procs) as pool:
            out = pool.map(_ref_one, jobs, chunksize=1)
    else:
        out = [_ref_one(j) for j in jobs]
    return [np.unpackbits(bits)[: shape[0] * shape[1]].reshape(shape).astype(bool) for bits, shape in out]
