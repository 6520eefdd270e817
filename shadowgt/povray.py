"""Running POV-Ray 3.7: one process renders a batch of frames.

POV-Ray 3.7 spends most of a small render's wall time waiting between its
front end and back end, not tracing, so a batch renders several frames as one
animation (``+KFI0 +KFF{n-1}``, the scene picks its sun by ``frame_number``),
and callers run several batches at once.

Every process runs in a folder of its own, with ``HOME`` pointing there so
that shadowgt's strict ``povray.conf`` (file I/O only in that folder, no
shell-outs) is the user-level policy, and with ``POVINI`` pointing at an empty
INI so no stray ``povray.ini`` is read. Output is 16-bit linear PPM
(``File_Gamma=1.0``), parsed with numpy.

**Sandbox.** POV-Ray 3.7 does not apply ``povray.conf`` to the scene language's
``#fopen``, so with ``sandbox="bwrap"`` (the default, ``SHADOWGT_SANDBOX``) each
process runs under bubblewrap: the system read-only and only what POV-Ray needs
of it (``/usr``, ``/etc/povray``), its own folder the one writable place, no
network, its own PID, IPC and UTS namespaces, a new session, and death with its
parent. :func:`check_sandbox` runs a trivial sandboxed command once (the worker
refuses to start when it fails, unless ``SHADOWGT_SANDBOX=off``).

**Scratch folders** live in ``/dev/shm`` and carry the boot id, pid and start
time of the process that made them (``shadowgt-pov-<boot>-<pid>-<start>-*``), so
:func:`sweep_dead_scratch` can remove what a killed worker left and never touch
a live process's folder.

**Cancel.** A runner given a ``cancel`` event polls it while POV-Ray runs and
kills the process group as soon as it is set (:class:`RenderCanceled`).
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import tempfile
import threading
import time
from contextlib import nullcontext
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

import povtemplates
from shadowgt.errors import (
    PovrayFailed,
    PovrayNotFound,
    PovrayOutputInvalid,
    PovrayTimeout,
    RenderCanceled,
    SandboxUnavailable,
    SceneRejected,
)
from shadowgt.sandbox import SANDBOX_MODES, sandboxed
from shadowgt.settings import CANCEL_POLL_S, POVRAY_FRAME_TIMEOUT_S, POVRAY_OUTPUT_POLL_S, POVRAY_TIMEOUT_S
from shadowgt.region import PixelRegion

_STDERR_TAIL_CHARS = 4000
TEXTURE_FILE_NAME = re.compile(r"tex\d{1,4}\.png")
"""Names of the extra files a scene may read (as ``shadowgt.texture.FILE_NAME``): made by index, never from a request."""
SCRATCH_PREFIX = "shadowgt-pov-"
_SCRATCH_NAME = re.compile(re.escape(SCRATCH_PREFIX) + r"([0-9a-f]{8})-(\d+)-(\d+)-")
"""``shadowgt-pov-<boot id, 8 hex>-<pid>-<process start, clock ticks since boot>-<random>``."""


def _scratch_root() -> str | None:
    shm = Path("/dev/shm")
    return str(shm) if shm.is_dir() and os.access(shm, os.W_OK) else None


def _default_sandbox() -> str:
    from shadowgt.settings import get_settings

    return get_settings().sandbox


def boot_id() -> str:
    """The first 8 hex digits of this boot's id (``/proc/sys/kernel/random/boot_id``), or ``00000000``."""
    try:
        return Path("/proc/sys/kernel/random/boot_id").read_text().strip().replace("-", "")[:8]
    except OSError:
        return "0" * 8


def process_start_ticks(pid: int) -> int | None:
    """When process ``pid`` started (field 22 of ``/proc/<pid>/stat``), or None when there is no such process.

    A pid with the same start time is the same process: pids are reused, start times are not.
    """
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except (OSError, ValueError):
        return None
    # The command name (field 2) is in parentheses and may hold spaces: split after it.
    try:
        return int(stat[stat.rindex(")") + 2:].split()[19])
    except (ValueError, IndexError):
        return None


def scratch_prefix() -> str:
    """This process's scratch-folder prefix (the pid of whoever calls, e.g. RQ's work horse)."""
    pid = os.getpid()
    return f"{SCRATCH_PREFIX}{boot_id()}-{pid}-{process_start_ticks(pid) or 0}-"


def sweep_dead_scratch(root: str | Path | None = None) -> list[Path]:
    """Remove scratch folders whose process is dead (a SIGKILLed worker leaves them); the ones removed.

    A folder is dead when it names another boot, or a pid that is not running
    with the start time in its name. Folders without the name pattern (an older
    version's, or someone else's) are left alone, as are live processes' folders.
    """
    root = Path(root or _scratch_root() or tempfile.gettempdir())
    removed: list[Path] = []
    if not root.is_dir():
        return removed
    me = boot_id()
    for d in root.glob(SCRATCH_PREFIX + "*"):
        m = _SCRATCH_NAME.match(d.name)
        if m is None or not d.is_dir() or d.is_symlink():
            continue
        boot, pid, start = m.group(1), int(m.group(2)), int(m.group(3))
        if boot == me and process_start_ticks(pid) == start:
            continue
        shutil.rmtree(d, ignore_errors=True)
        removed.append(d)
    return removed


@dataclass
class PovrayRunner:
    """How to run POV-Ray: the binary, limits, and where to work."""

    povray: str = "povray"
    timeout_s: float = POVRAY_TIMEOUT_S
    per_frame_timeout_s: float = POVRAY_FRAME_TIMEOUT_S
    scratch_dir: str | None = field(default_factory=_scratch_root)
    sandbox: str = field(default_factory=_default_sandbox)
    """``"bwrap"`` (run POV-Ray under bubblewrap) or ``"off"``."""
    cancel: threading.Event | None = None
    """When set, running POV-Ray processes are killed within ``CANCEL_POLL_S`` and
    :class:`RenderCanceled` is raised; no new process starts."""

    def binary(self) -> str:
        path = shutil.which(self.povray)
        if path is None:
            raise PovrayNotFound(f"POV-Ray binary {self.povray!r} not found (install Debian's povray package)")
        return path

    def render_batch(
        self,
        scene_text: str,
        frame_count: int,
        width_px: int,
        height_px: int,
        *,
        antialias: bool = False,
        region: PixelRegion | None = None,
        bits: int = 16,
        extra_files: dict[str, bytes] | None = None,
        raw: bool = False,
    ) -> list[np.ndarray]:
        """Render ``frame_count`` animation frames of ``scene_text``.

        Parameters
        ----------
        region : PixelRegion, optional
            Trace only these rows and columns; the rest of each returned
            image is zero.
        bits : {16, 8}
            Bits a channel of POV-Ray's output. 8 is exact for the binary passes (every channel
            0 or 1) and halves what POV-Ray writes byte by byte and what is read back.
        extra_files : dict of str to bytes, optional
            Files written into POV-Ray's work folder first: the texture images, under the names
            :mod:`shadowgt.texture` makes (``tex0.png`` …). The scene filter accepts exactly these
            names as string literals (after ``png``), and no other literal.

        raw : bool
            Hand back POV-Ray's output values unscaled (uint8 or uint16, by ``bits``): the packed
            mask passes are integers (:func:`shadowgt.mask.unpack_exact_mask_passes`).

        Returns
        -------
        list of ndarray
            One float32 array a frame, shape ``(height_px, width_px, 3)``, linear light in [0, 1].
        """
        # run_unfiltered refuses any other file name before it writes a file or starts POV-Ray.
        files = dict(extra_files or {})
        foreign = povtemplates.foreign_words(scene_text, allowed_files=frozenset(files))
        if foreign:
            raise SceneRejected(f"scene text uses words no template has: {', '.join(foreign[:10])}")
        return self.run_unfiltered(scene_text, frame_count, width_px, height_px, antialias=antialias, region=region,
                                   bits=bits, extra_files=files, raw=raw)

    def run_unfiltered(self, scene_text: str, frame_count: int, width_px: int, height_px: int, *,
                       antialias: bool = False, region: PixelRegion | None = None,
                       bits: int = 16, extra_files: dict[str, bytes] | None = None,
                       raw: bool = False) -> list[np.ndarray]:
        """:meth:`render_batch` without the scene filter: the sandbox alone stands between the
        scene and the machine. For tests of the sandbox; everything else goes through the filter."""
        if bits not in (8, 16):
            raise ValueError("bits must be 8 or 16")
        if self.sandbox not in SANDBOX_MODES:
            raise SandboxUnavailable(f"unknown sandbox {self.sandbox!r}; use one of {', '.join(SANDBOX_MODES)}")
        self._raise_if_canceled()
        binary = self.binary()
        with tempfile.TemporaryDirectory(prefix=scratch_prefix(), dir=self.scratch_dir) as work:
            work_dir = Path(work)
            conf_dir = work_dir / ".povray" / "3.7"
            conf_dir.mkdir(parents=True)
            conf_text = resources.files("povtemplates").joinpath("povray.conf").read_text(encoding="utf-8")
            (conf_dir / "povray.conf").write_text(conf_text, encoding="utf-8")
            (work_dir / "empty.ini").write_text("", encoding="utf-8")
            (work_dir / "scene.pov").write_text(scene_text, encoding="utf-8")
            for name, data in (extra_files or {}).items():
                if not TEXTURE_FILE_NAME.fullmatch(name):
                    raise SceneRejected(f"extra files must be named tex<N>.png, not {name!r}")
                (work_dir / name).write_bytes(data)
            args = [
                binary,
                "+Iscene.pov",
                "+Oframe.ppm",
                f"+FP{bits}",
                f"+W{width_px}",
                f"+H{height_px}",
                "-D",
                "-P",
                "-V",
                "-GA",
                "+Q4",
                "File_Gamma=1.0",
                "+WT1",
                f"+KFI0",
                f"+KFF{frame_count - 1}",
                "+KI0",
                f"+KF{max(frame_count - 1, 1)}",
            ]
            if antialias:
                args += ["+A0.05", "+AM2", "+R2"]
            else:
                args += ["-A"]
            if region is not None:
                # POV-Ray's rows and columns are 1-based and inclusive.
                args += [f"+SR{region.row0 + 1}", f"+ER{region.row1 + 1}",
                         f"+SC{region.col0 + 1}", f"+EC{region.col1 + 1}"]
            env = {
                "HOME": str(work_dir),
                "POVINI": str(work_dir / "empty.ini"),
                "PATH": os.environ.get("PATH", "/usr/bin:/bin"),
                "LANG": "C",
            }
            timeout = self.timeout_s + self.per_frame_timeout_s * frame_count
            # Death with the starting thread comes from an exec'd program (bubblewrap's --die-with-parent,
            # else setpriv's --pdeathsig), never a preexec_fn: Python run in a child forked from a
            # threaded process (the decoder's, the pipeline's) can deadlock there before exec.
            sandbox = sandboxed(args, work_dir, binary) if self.sandbox == "bwrap" else nullcontext((_dying_with_parent(args), ()))
            with sandbox as (args, fds):
                proc = subprocess.Popen(
                    args,
                    cwd=work_dir,
                    env=env,
                    stdin=subprocess.DEVNULL,
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.PIPE,
                    start_new_session=True,
                    pass_fds=fds,  # the seccomp filter, read by bubblewrap
                )
            pixel_bytes = width_px * height_px * 3 * (bits // 8)
            stderr, written = self._wait(proc, timeout, lambda: _frames_written(work_dir, frame_count, pixel_bytes))
            err_text = stderr.decode("utf-8", "replace")[-_STDERR_TAIL_CHARS:]
            if proc.returncode != 0 and not written:
                raise PovrayFailed(proc.returncode, _useful_stderr(err_text))
            files = _frame_files(work_dir, frame_count)
            return [_read_frame(p, width_px, height_px, region, raw) for p in files]

    def _raise_if_canceled(self) -> None:
        if self.cancel is not None and self.cancel.is_set():
            raise RenderCanceled("canceled")

    def _wait(self, proc: subprocess.Popen, timeout_s: float, written=None) -> tuple[bytes, bool]:
        """POV-Ray's stderr once it exits, and whether ``written()`` said every output was in place first.

        When ``written()`` is true POV-Ray's process group is killed: its output is whole, and
        POV-Ray 3.7 would spend about 0.3 s more polling between its own threads before exiting.
        On timeout or cancel the group is killed too, and the error raised.
        """
        deadline = time.monotonic() + timeout_s
        # Without a cancel event or outputs to look at, one wait suffices; else wake up to look.
        step = CANCEL_POLL_S if self.cancel is not None else timeout_s
        if written is not None:
            step = min(step, POVRAY_OUTPUT_POLL_S)
        while True:
            try:
                _, stderr = proc.communicate(timeout=max(0.005, min(step, deadline - time.monotonic())))
                return stderr or b"", False
            except subprocess.TimeoutExpired:
                if written is not None and written():
                    return _kill_group(proc), True
                canceled = self.cancel is not None and self.cancel.is_set()
                if canceled or time.monotonic() >= deadline:
                    _kill_group(proc)
                    if canceled:
                        raise RenderCanceled("canceled while POV-Ray ran") from None
                    raise PovrayTimeout(timeout_s) from None


def _kill_group(proc: subprocess.Popen) -> bytes:
    """SIGKILL the process group POV-Ray (or bubblewrap) leads, then reap it; what it wrote on stderr.

    Under bubblewrap POV-Ray sits in its own session inside a PID namespace whose
    init is bubblewrap's child: killing bubblewrap kills the namespace's init, and
    the kernel then kills every process in the namespace."""
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    _, stderr = proc.communicate()
    return stderr or b""


def _dying_with_parent(args: list[str]) -> list[str]:
    """``args`` run so they get SIGKILL when the thread that started them dies, so a killed worker
    leaves no POV-Ray running on (util-linux's setpriv; as they are where it is missing)."""
    setpriv = shutil.which("setpriv")
    return [setpriv, "--pdeathsig", "KILL", "--", *args] if setpriv else args


def _useful_stderr(text: str) -> str:
    # Drop the banner and progress lines; keep what says why.
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.startswith("Rendered ")]
    return "\n".join(lines[-25:])


def _frames_written(work_dir: Path, frame_count: int, pixel_bytes: int) -> bool:
    """Whether ``frame_count`` PPM files are in ``work_dir``, each its header and ``pixel_bytes`` long.

    POV-Ray writes a frame's file once the frame is traced, front to back in one pass, so a file
    of its full length is whole; animation frames come in order, so the last is looked at first."""
    try:
        names = [e.name for e in os.scandir(work_dir) if e.name.startswith("frame") and e.name.endswith(".ppm")]
    except OSError:
        return False
    if len(names) != frame_count:
        return False
    names.sort(key=lambda n: (len(n), n), reverse=True)  # frame10.ppm after frame9.ppm
    return all(_ppm_whole(work_dir / n, pixel_bytes) for n in names)


def _ppm_whole(path: Path, pixel_bytes: int) -> bool:
    try:
        size = path.stat().st_size
        if size <= pixel_bytes:
            return False
        with open(path, "rb") as fh:
            header = _ppm_header_bytes(fh.read(64))
    except OSError:
        return False
    return header is not None and size == header + pixel_bytes


def _ppm_header_bytes(head: bytes) -> int | None:
    """Length of a binary PPM's header (magic, width, height, maxval and one whitespace byte), or None."""
    m = re.match(rb"P6\s+\d+\s+\d+\s+\d+\s", head)
    return m.end() if m else None


def _frame_files(work_dir: Path, frame_count: int) -> list[Path]:
    found = {}
    for p in work_dir.glob("frame*.ppm"):
        m = re.fullmatch(r"frame(\d*)\.ppm", p.name)
        if m:
            found[int(m.group(1) or 0)] = p
    if sorted(found) != list(range(frame_count)):
        raise PovrayOutputInvalid(f"POV-Ray wrote frames {sorted(found)} where {frame_count} were expected")
    return [found[i] for i in range(frame_count)]


def read_ppm(path: Path, *, raw: bool = False) -> np.ndarray:
    """A binary PPM (P6, 8 or 16 bit) as float32 in [0, 1], shape ``(H, W, 3)``; with ``raw``, its
    values unscaled (uint8 or uint16)."""
    data = path.read_bytes()
    tokens: list[bytes] = []
    i = 0
    while len(tokens) < 4:
        while i < len(data) and data[i : i + 1].isspace():
            i += 1
        if data[i : i + 1] == b"#":
            while i < len(data) and data[i : i + 1] != b"\n":
                i += 1
            continue
        j = i
        while j < len(data) and not data[j : j + 1].isspace():
            j += 1
        if j == i:
            raise PovrayOutputInvalid(f"{path.name}: truncated PPM header")
        tokens.append(data[i:j])
        i = j
    i += 1  # the single whitespace byte after maxval
    if tokens[0] != b"P6":
        raise PovrayOutputInvalid(f"{path.name}: not a binary PPM")
    try:
        w, h, maxval = int(tokens[1]), int(tokens[2]), int(tokens[3])
    except ValueError:
        raise PovrayOutputInvalid(f"{path.name}: malformed PPM header") from None
    dtype = np.dtype(">u2") if maxval > 255 else np.dtype("u1")
    need = w * h * 3 * dtype.itemsize
    if len(data) - i < need:
        raise PovrayOutputInvalid(f"{path.name}: PPM holds {len(data) - i} bytes of pixels, needs {need}")
    arr = np.frombuffer(data, dtype=dtype, count=w * h * 3, offset=i).reshape(h, w, 3)
    if raw:
        return arr.astype(dtype.newbyteorder("="))  # native order, and a writable copy
    return arr.astype(np.float32) * np.float32(1.0 / maxval)


def _read_frame(path: Path, width_px: int, height_px: int, region: PixelRegion | None, raw: bool = False) -> np.ndarray:
    img = read_ppm(path, raw=raw)
    if img.shape != (height_px, width_px, 3):
        raise PovrayOutputInvalid(f"{path.name}: {img.shape[1]}×{img.shape[0]}, expected {width_px}×{height_px}")
    if region is not None:
        # POV-Ray writes the whole frame; what it did not trace must read as nothing.
        img = img * region.mask(height_px, width_px)[..., None].astype(img.dtype)
    return img
