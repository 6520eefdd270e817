"""Real footage for the footage tests, made with PyAV (videos) and Pillow (stills with EXIF).

Every frame carries its own number, drawn as eight black-or-white blocks (bit ``b`` of the number is
block ``b``, left to right) over a background that changes with it, so a decoded frame tells which
frame it is whatever the codec did to its pixels (``frame_number``).
"""

from __future__ import annotations

import io
import zipfile
from fractions import Fraction
from pathlib import Path

import av
import numpy as np
from PIL import ExifTags, Image

W, H = 64, 48
BLOCK = 8


def pattern(i: int, w: int = W, h: int = H) -> np.ndarray:
    """Frame ``i``: its number in binary in the top 16 rows, smooth waves below that move with ``i``."""
    a = np.zeros((h, w, 3), np.uint8)
    yy, xx = np.mgrid[0:h, 0:w]
    a[..., 0] = 128 + 90 * np.sin(2 * np.pi * (xx / w + i / 40))
    a[..., 1] = 128 + 90 * np.cos(2 * np.pi * (yy / h + i / 25))
    a[..., 2] = 64 + (i * 5) % 128
    a[:16, : 8 * BLOCK] = 0
    for b in range(8):
        if (i >> b) & 1:
            a[:16, b * BLOCK:(b + 1) * BLOCK] = 255
    return a


def frame_number(rgb: np.ndarray) -> int:
    """The number :func:`pattern` drew into a (decoded) frame."""
    return sum(1 << b for b in range(8) if rgb[4:12, b * BLOCK + 2:b * BLOCK + 6].mean() > 127)


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)
    return float("inf") if mse == 0 else 10 * np.log10(255.0**2 / mse)


def write_video(path: Path, frames: int, *, codec: str = "libx264", fmt: str | None = None,
                pix_fmt: str = "yuv420p", rate: int = 25, creation_time: str | None = "2012-06-23T20:00:03Z",
                pts: list[int] | None = None, time_base: Fraction | None = None, rotation: float | None = None,
                hflip: bool = False, audio: bool = False, options: dict | None = None, size=(W, H),
                packet_pts=None, container_options: dict | None = None) -> Path:
    """Encode ``frames`` pattern frames into ``path``.

    ``pts``/``time_base`` give each frame's presentation time (a variable rate); ``rotation``
    (counter-clockwise degrees) writes a display matrix; ``audio`` adds a sine on a second stream;
    ``packet_pts`` rewrites the muxed packets' pts (``packet_pts(i, packet)`` → pts); ``options`` go to
    the encoder, ``container_options`` to the muxer (``{"movflags": "+faststart"}``).
    """
    out = av.open(str(path), "w", format=fmt, options=container_options or {})
    if creation_time:
        out.metadata["creation_time"] = creation_time
    stream = out.add_stream(codec, rate=rate, options=options or {})
    stream.width, stream.height = size
    stream.pix_fmt = pix_fmt
    if time_base is not None:
        stream.codec_context.time_base = time_base
    if rotation is not None:
        stream.set_display_rotation(rotation, hflip=hflip)
    sound = out.add_stream("aac", rate=8000) if audio else None
    muxed = 0

    def mux(packets):
        nonlocal muxed
        for p in packets:
            if packet_pts is not None and p.pts is not None:
                p.pts = packet_pts(muxed, p)
            muxed += 1
            out.mux(p)

    for i in range(frames):
        f = av.VideoFrame.from_ndarray(pattern(i, *size), format="rgb24")
        if pts is not None:
            f.pts, f.time_base = pts[i], time_base
        mux(stream.encode(f))
        if sound is not None:
            _audio(out, sound, i, rate)
    mux(stream.encode())
    if sound is not None:
        for p in sound.encode():
            out.mux(p)
    out.close()
    return path


def _audio(out, sound, i: int, rate: int) -> None:
    n = 8000 // rate
    t = (np.arange(n) + i * n) / 8000.0
    samples = (0.3 * np.sin(2 * np.pi * 440 * t)).astype(np.float32)[None, :]
    frame = av.AudioFrame.from_ndarray(samples, format="fltp", layout="mono")
    frame.sample_rate, frame.pts = 8000, i * n
    for p in sound.encode(frame):
        out.mux(p)


def exif_bytes(date_time: str | None = None, subsec: str | None = None, offset: str | None = None,
               orientation: int | None = None) -> Image.Exif:
    exif = Image.Exif()
    exif[ExifTags.Base.Model] = "shadowgt test camera"
    if orientation is not None:
        exif[ExifTags.Base.Orientation] = orientation
    ifd = exif.get_ifd(ExifTags.IFD.Exif)
    if date_time is not None:
        ifd[ExifTags.Base.DateTimeOriginal] = date_time
    if subsec is not None:
        ifd[ExifTags.Base.SubsecTimeOriginal] = subsec
    if offset is not None:
        ifd[ExifTags.Base.OffsetTimeOriginal] = offset
    return exif


def still(i: int, fmt: str = "JPEG", *, size=(W, H), **exif) -> bytes:
    """Still ``i`` (the pattern, noise-free) as JPEG, PNG or TIFF bytes, with the EXIF tags given."""
    buf = io.BytesIO()
    kw = {"quality": 95} if fmt == "JPEG" else {}
    tags = {k: v for k, v in exif.items() if v is not None}
    if tags and fmt != "TIFF":
        kw["exif"] = exif_bytes(**tags)
    Image.fromarray(pattern(i, *size)).save(buf, format=fmt, **kw)
    return buf.getvalue()


def zip_of(path: Path, files: dict[str, bytes], compression=zipfile.ZIP_STORED) -> Path:
    with zipfile.ZipFile(path, "w", compression=compression) as zf:
        for name, data in files.items():
            zf.writestr(name, data)
    return path
