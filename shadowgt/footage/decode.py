"""Decode footage frames by index, one at a time: seek by pts to the keyframe before a wanted frame.

For each wanted frame the decoder continues from where it is when no keyframe lies between there and
the frame, and otherwise seeks to the last keyframe at or before it (by the probe's index), so the
frames skipped between two samples are never decoded when the codec allows. A seek that lands past
the frame (a demuxer whose index is coarse) steps back a keyframe at a time, then starts over from
the first. Only the frame being handed out and the decoder's own references are held: memory does
not grow with the footage's length or the number of frames asked for.
"""

from __future__ import annotations

import io
import os
from collections import deque
from collections.abc import Iterable, Iterator
from os import PathLike
from pathlib import Path

import numpy as np

from shadowgt import settings as cfg
from shadowgt.errors import FootageError
from shadowgt.footage.info import FootageInfo, FootageKind, StillsIndex, VideoIndex


def iter_frames(path: str | PathLike, indices: Iterable[int], *, info: FootageInfo | None = None
                ) -> Iterator[tuple[int, np.ndarray]]:
    """Decode the given frames of a video or of stills, streaming, in ascending frame order.

    Parameters
    ----------
    path : str or path-like
        The footage :func:`shadowgt.footage.probe` was given.
    indices : iterable of int
        Frame numbers (0-based, in the probe's frame order); duplicates are decoded once.
    info : FootageInfo, optional
        The probe's answer. Required for stills (their order comes from their times); for a video
        the frame index is read again (a demux, no decoding) when it is missing.

    Yields
    ------
    (int, ndarray)
        The frame number and its pixels, (height_px, width_px, 3) uint8 RGB, the display rotation
        (stills: the EXIF orientation) applied.

    Raises
    ------
    IndexError
        A frame number outside ``[0, frames)``.
    shadowgt.errors.FootageError
        Naming ``file`` when a frame cannot be decoded (the file changed since the probe, or is
        corrupt past its headers).
    """
    wanted = sorted({int(i) for i in indices})
    if info is None:
        from shadowgt.footage.probe import scan_video, sniff

        if sniff(Path(path)) != "video":
            raise ValueError("decoding stills needs the probe's FootageInfo (info=): their order comes from their times")
        index, frames = scan_video(path)[0], None
    else:
        index, frames = info.index, info.frames
    frames = len(index.pts) if isinstance(index, VideoIndex) else (frames if frames is not None else len(index.names))
    if wanted and not 0 <= wanted[0] <= wanted[-1] < frames:
        bad = wanted[0] if wanted[0] < 0 else wanted[-1]
        raise IndexError(f"frame {bad} is not in the footage (frames 0 to {frames - 1})")
    if isinstance(index, StillsIndex):
        yield from _iter_stills(Path(path), index, wanted, info)
    else:
        yield from _VideoDecoder(Path(path), index).frames(wanted)


def frame_png(path: str | PathLike, n: int, *, info: FootageInfo | None = None) -> bytes:
    """Frame ``n`` of the footage as PNG bytes (RGB, the rotation applied): a backdrop for previews and poses."""
    from PIL import Image

    _, rgb = next(iter_frames(path, [n], info=info))
    buf = io.BytesIO()
    Image.fromarray(rgb).save(buf, format="PNG", compress_level=3)
    return buf.getvalue()


def _iter_stills(path: Path, index: StillsIndex, wanted: list[int], info: FootageInfo
                 ) -> Iterator[tuple[int, np.ndarray]]:
    from shadowgt.footage.stills import StillsSource, decode_still

    with StillsSource(path) as src:
        present = set(src.names)
        for i in wanted:
            name = index.names[i]
            if name not in present:
                raise FootageError("file", f"{name} is no longer in the {src.container}")
            rgb = decode_still(src.read(name), name)
            if rgb.shape[:2] != (info.height_px, info.width_px):
                raise FootageError("file", f"{name} is {rgb.shape[1]}×{rgb.shape[0]} px, not the probed "
                                           f"{info.width_px}×{info.height_px}")
            yield i, rgb


class _VideoDecoder:
    """One open video, decoded forward from its last seek; knows which frame each decoded picture is."""

    def __init__(self, path: Path, index: VideoIndex):
        self.path, self.index = path, index
        self.keyframes = np.flatnonzero(index.keyframe)
        if self.keyframes.size == 0 or self.keyframes[0] != 0:
            self.keyframes = np.concatenate([[0], self.keyframes])  # frame 0: "from the start"
        self.container = self.stream = self._packets = None
        self._pending: deque = deque()
        self.packet_pos = -1  # decode position of the last packet fed to the decoder
        self.last = -1  # frame number of the last picture out of the decoder
        self.pictures = 0  # pictures decoded in all (what seeking saves)
        self._reformatter = None

    def frames(self, wanted: list[int]) -> Iterator[tuple[int, np.ndarray]]:
        try:
            for w in wanted:
                picture = self._in_order(w) if self.index.reordered else self._frame(w)
                yield w, self._to_rgb(picture)
        finally:
            self._reformatter = None  # freed here, while its threads run (see _to_rgb)
            if self.container is not None:
                self.container.close()

    def _frame(self, w: int):
        """The decoded picture of frame ``w``: continue, or seek to its keyframe, stepping back on overshoot."""
        k = max(int(np.searchsorted(self.keyframes, w, side="right")) - 1, 0)
        seek = self._packets is None or self.last >= w or self.index.decode_pos[self.keyframes[k]] > self.packet_pos
        for attempt in range(cfg.FOOTAGE_MAX_SEEK_RETRIES + 2):
            if seek:
                self._seek(self.keyframes[k] if attempt <= cfg.FOOTAGE_MAX_SEEK_RETRIES else 0)
            while (got := self._next_picture()) is not None and got[0] < w:
                pass
            if got is None:
                raise FootageError("file", f"frame {w} did not come out of the decoder: the video ends early "
                                           "(changed since it was probed?)")
            if got[0] == w:
                return got[1]
            seek, k = True, max(k - 1, 0)  # past it: the seek landed after w, or w's picture never came out
        raise FootageError("file", f"frame {w} cannot be decoded: decoding from the start did not reach it")

    def _in_order(self, w: int):
        """Frame ``w`` of a video whose pts are out of order: decode forward (from the start when w's packet
        has passed) until it comes out; pictures come in an order the index cannot predict."""
        if self._packets is None or self.index.decode_pos[w] <= self.packet_pos:
            self._seek(0)
        while (got := self._next_picture()) is not None:
            if got[0] == w:
                return got[1]
        raise FootageError("file", f"frame {w} did not come out of the decoder (changed since it was probed?)")

    def _seek(self, target: int) -> None:
        if target == 0 or self.container is None:
            # From the very start, reopening is the one seek every demuxer gets right.
            from shadowgt.footage.probe import _open

            if self.container is not None:
                self.container.close()
            self.container = _open(self.path)
            self.stream = self.container.streams[self.index.stream_index]
            self.stream.thread_type = "AUTO"
            self.stream.codec_context.thread_count = min(cfg.FOOTAGE_DECODE_THREADS, os.cpu_count() or 1)
        if target != 0:
            # By pts: MP4 (ctts applied) and Matroska (cues) seek by presentation time; a demuxer that
            # lands past the frame anyway is caught by the caller, which steps back a keyframe.
            self.container.seek(int(self.index.pts[target]), stream=self.stream, backward=True, any_frame=False)
        self._packets = self.container.demux(self.stream)
        self._pending.clear()
        self.packet_pos, self.last = -1, -1

    def _next_picture(self):
        """The next (frame number, picture) out of the decoder, None at the end. Pictures are numbered by
        their pts in the probe's index (frames sharing a pts by their order)."""
        import av

        pts = self.index.pts
        while True:
            while not self._pending:
                packet = next(self._packets, None)
                if packet is None:
                    return None
                if packet.pts is not None:
                    i = min(int(np.searchsorted(pts, packet.pts)), len(pts) - 1)
                    self.packet_pos = int(self.index.decode_pos[i])
                try:
                    self._pending.extend(self.stream.decode(packet))
                except av.FFmpegError as e:
                    raise FootageError("file", f"the video cannot be decoded near frame {self.last + 1} "
                                               f"({str(e)[:160]})") from None
            picture = self._pending.popleft()
            self.pictures += 1
            n = self._number(picture)
            if n is not None:
                self.last = n
                return n, picture

    def _number(self, picture) -> int | None:
        t = picture.pts if picture.pts is not None else picture.best_effort_timestamp
        if t is None:
            return None
        pts = self.index.pts
        n = int(np.searchsorted(pts, t))
        if n >= len(pts) or pts[n] != t:
            return None  # not a frame of the probe's table
        if n <= self.last < len(pts) - 1 and pts[self.last + 1] == t:
            n = self.last + 1  # a pts shared with the frame before
        return n

    def _to_rgb(self, picture) -> np.ndarray:
        # The decoder's own reformatter, not PyAV's per-thread one (frame.to_ndarray(format=...)): that
        # one outlives the decode, and a child forked later by another thread that runs Python before
        # exec (subprocess's preexec_fn: POV-Ray's) frees it there, where swscale's slice threads are
        # gone, and hangs in pthread_cond_destroy.
        from av.video.reformatter import VideoReformatter

        if self._reformatter is None:
            self._reformatter = VideoReformatter()
        rgb = self._reformatter.reformat(picture, format="rgb24").to_ndarray()
        quarter = self.index.rotation_deg // 90
        return np.ascontiguousarray(np.rot90(rgb, k=quarter)) if quarter else rgb
