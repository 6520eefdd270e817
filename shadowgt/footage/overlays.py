"""Truth over a footage-timed job's own footage: an overlay for every frame, and a video of them.

A job timed by footage (``time: {"footage": ...}``) renders its masks at the footage's frames'
instants, in the footage's pixel grid. For each rendered frame the worker (and
:func:`shadowgt.render`) decodes that footage frame, one chunk of frames at a time in frame order
(:func:`shadowgt.footage.iter_frames`, seeking by pts), and writes, in the job's folder::

    footage/000000.jpg     the footage frame (JPEG, quality FOOTAGE_JPEG_QUALITY): the archive's footage/
    overlays/000000.png    today's overlay (shadowgt.overlay.footage_overlay): cast shadows tinted and
                           outlined, the objects outlined, every other pixel the footage's own
    objects.png            255 where an object is seen (one render of the scene in flat red, once a job)

Once the job's frames are done, :func:`write_overlay_video` encodes the overlays into
``overlay.mp4`` (H.264 through :func:`shadowgt.footage.write_mp4`), one video frame a job frame, at
:func:`default_fps`.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from shadowgt.footage.decode import iter_frames
from shadowgt.footage.reference import FootageRef
from shadowgt.mask import encode_png, read_mask_png
from shadowgt.overlay import OBJECTS_FILE, footage_overlay, footage_path, objects_request, objects_silhouette, overlay_path
from shadowgt.store import FileKind, FrameStore, atomic_write

FOOTAGE_JPEG_QUALITY = 92
"""JPEG quality of the footage frames kept with a footage-timed job (the source is lossy video anyway)."""
VIDEO_FILE = "overlay.mp4"
"""The job's overlay video, in its folder."""
MAX_DEFAULT_FPS = 30.0
MIN_DEFAULT_FPS = 1.0
OBJECTS_SUN = (180.0, 45.0)
"""(scene azimuth, elevation) of the sun in the silhouette render: any sun above the horizon would do."""


def video_key(job_id: str) -> str:
    """The Redis hash of a footage-timed job's overlay video: ``status`` (queued, running, finished,
    failed), ``fps``, ``frames``, ``error``, ``finished_at`` (written by the worker)."""
    return f"shadowgt:job:{job_id}:video"


def default_fps(pts_s: np.ndarray) -> float:
    """The overlay video's playback rate by default: the sampled frames' mean rate in video time.

    Parameters
    ----------
    pts_s : numpy.ndarray
        The job's frames' footage ``pts_s`` (video seconds from the footage's first frame;
        stills: real seconds), ascending.

    Returns
    -------
    float
        (frames − 1) over their pts span, capped at 30 and raised to at least 1 frame/s (a
        time-lapse sampled every minute would play a frame a minute); 30 for one frame or no span.
    """
    pts = np.asarray(pts_s, dtype=np.float64)
    if len(pts) < 2 or not pts[-1] > pts[0]:
        return MAX_DEFAULT_FPS
    rate = (len(pts) - 1) / float(pts[-1] - pts[0])
    return float(min(MAX_DEFAULT_FPS, max(MIN_DEFAULT_FPS, rate)))


def objects_mask(request, work_dir: Path | str, runner) -> np.ndarray:
    """Where the request's objects are seen: ``(H, W)`` bool, from one render of
    :func:`shadowgt.overlay.objects_request` (ground black, objects red) with ``runner`` (a PovrayRunner)."""
    from PIL import Image

    from shadowgt.models import JobRequest
    from shadowgt.pipeline import FrameRenderer, FrameStatus
    from shadowgt.plan import FramePlan

    red = JobRequest.model_validate(objects_request(request.model_dump(mode="json")))
    store = FrameStore(work_dir)
    [result] = FrameRenderer(red, FramePlan.for_known_suns([OBJECTS_SUN]), store, runner=runner,
                             processes=1).render([0])
    if result.status is not FrameStatus.done:
        raise RuntimeError(f"the objects' silhouette could not be rendered: {result.error}")
    with Image.open(store.frame_path(FileKind.image, 0)) as im:
        return objects_silhouette(np.asarray(im.convert("RGB")))


def job_objects(store: FrameStore, request, runner) -> np.ndarray:
    """The job's objects' silhouette, rendered once and kept as ``objects.png`` (racing chunks may
    both render it: the same picture)."""
    import shutil
    import tempfile

    path = store.root / OBJECTS_FILE
    if path.is_file():
        return read_mask_png(path)
    work = Path(tempfile.mkdtemp(prefix=".objects-", dir=store.root))
    try:
        mask = objects_mask(request, work, runner)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    atomic_write(path, encode_png(mask.astype(np.uint8) * 255))
    return mask


def jpeg(rgb: np.ndarray) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(rgb).save(buf, format="JPEG", quality=FOOTAGE_JPEG_QUALITY)
    return buf.getvalue()


def write_overlays(store: FrameStore, ref: FootageRef, frames: dict[int, int], objects: np.ndarray | None, *,
                   should_stop: Callable[[], bool] = lambda: False) -> dict[int, int]:
    """Decode the footage frames of job frames ``frames`` (job index → footage frame) and write each one's
    footage JPEG and overlay; the bytes written for each job frame.

    A job frame without its mask (not rendered) gets neither. Footage frames are decoded in ascending
    order, one at a time (memory holds one frame and the decoder's references).
    """
    by_footage: dict[int, list[int]] = {}
    for i, n in frames.items():
        if store.frame_path(FileKind.mask, i).is_file():
            by_footage.setdefault(int(n), []).append(int(i))
    written: dict[int, int] = {}
    for n, rgb in iter_frames(ref.source, sorted(by_footage), info=ref.info):
        for i in by_footage[n]:
            mask = read_mask_png(store.frame_path(FileKind.mask, i))
            photo, over = jpeg(rgb), encode_png(footage_overlay(rgb, mask, objects))
            atomic_write(footage_path(store.root, i, "jpg"), photo)
            atomic_write(overlay_path(store.root, i), over)
            written[i] = len(photo) + len(over)
        if should_stop():
            break
    return written


def overlay_frames(job_root: Path | str, count: int, size: tuple[int, int]) -> Iterable[np.ndarray]:
    """The job's overlays in frame order as RGB arrays; a frame without one (it failed) is black."""
    from PIL import Image

    w, h = size
    for i in range(count):
        path = overlay_path(job_root, i)
        if path.is_file():
            with Image.open(path) as im:
                yield np.asarray(im.convert("RGB"))
        else:
            yield np.zeros((h, w, 3), np.uint8)


def write_overlay_video(job_root: Path | str, count: int, size: tuple[int, int], fps: float,
                        out: Path | str | None = None) -> Path:
    """Encode the job's ``count`` overlays (``size`` = (width, height)) into an H.264 MP4 at ``fps``;
    written to a temporary name, then renamed (``overlay.mp4`` by default)."""
    import os

    from shadowgt.footage.video import write_mp4

    out = Path(job_root) / VIDEO_FILE if out is None else Path(out)
    tmp = out.with_name(f".{out.name}.part")
    write_mp4(tmp, overlay_frames(job_root, count, size), fps)
    os.replace(tmp, out)
    return out


def remux_fps(src: Path | str, dst: Path | str, fps: float) -> int:
    """Copy an MP4's video to ``dst`` playing at ``fps`` frames a second: its packets re-timed, not
    re-encoded (a demux and a mux, no decoding); packets copied.

    Raises
    ------
    ValueError
        ``fps`` out of (0, 240].
    """
    import math
    from fractions import Fraction

    import av

    from shadowgt.footage.video import MAX_FPS

    if not (isinstance(fps, (int, float)) and math.isfinite(fps) and 0 < fps <= MAX_FPS):
        raise ValueError(f"fps: must be a number in (0, {MAX_FPS:g}], got {fps!r}")
    n = 0
    with av.open(str(src)) as inp:
        s_in = inp.streams.video[0]
        scale = Fraction(s_in.average_rate) / Fraction(fps).limit_denominator(1001)
        with av.open(str(dst), "w", format="mp4", options={"movflags": "+faststart"}) as out:
            s_out = out.add_stream_from_template(s_in)
            for packet in inp.demux(s_in):
                if packet.dts is None:  # the demuxer's flush packet
                    continue
                packet.pts = None if packet.pts is None else round(packet.pts * scale)
                packet.dts = round(packet.dts * scale)
                packet.duration = round((packet.duration or 0) * scale)
                packet.stream = s_out
                out.mux(packet)
                n += 1
    return n
