"""Footage (issue 21): probing an hour of 1080p H.264, decoding a frame every 10 s, writing overlay.mp4.

The hour is made here, really: 1920×1080 at 30 frames/s, 108,000 frames, H.264 (libx264, a
keyframe every 5 s, closed GOPs, about 2 Mbit/s with moving content and sensor-like noise). x264
makes ~15 frames/s of 1080p on this machine, so encoding the hour would take two hours: one 10-s
unit (300 frames) is encoded and its packets are muxed 360 times with shifted timestamps. The file
is a valid hour of H.264 (every unit starts on an IDR frame) that demuxes and decodes as a camera's
would; its content repeats every 10 s, which changes neither what a probe reads (every packet) nor
what a sampled frame costs to decode (its keyframe and the frames between).

Measured, each in a process of its own (peak RSS from /proc/self/status VmHWM):

- probe: ``shadowgt.footage.probe`` of the hour (demux of 108,000 packets; the file was just written,
  so it is read from the page cache);
- sampled decode: ``iter_frames``'s decoder for a frame every 10 s (360 frames), twice: on the
  keyframes (phase 0 s: one picture decoded a sample, the best case) and mid-GOP (phase 2.5 s: 76
  pictures a sample, what samples at phases spread over the GOP cost on average; a GOP's last frame
  costs twice that);
- overlay: ``write_mp4`` of 360 1080p frames (the defaults: libx264 veryfast, crf 20): frames of the
  hour with a tinted region, as the worker's overlays are.

Writes docs/footage_bench.json and a section between markers into docs/BENCHMARKS.md.

    python3 bench/footage.py [--minutes 60] [--out docs] [--keep DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from fractions import Fraction
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from bench.common import log, machine_info, md_table, write_section  # noqa: E402

BEGIN, END = "<!-- footage:begin -->", "<!-- footage:end -->"
W, H, FPS, UNIT_S, GOP_S, BITRATE = 1920, 1080, 30, 10, 5, 2_000_000
SAMPLE_EVERY_S = 10


def make_unit(path: Path) -> dict:
    """UNIT_S seconds of 1080p: a gradient, a block crossing it, noise; x264 at BITRATE, keyframe every GOP_S."""
    import av

    n, gop = UNIT_S * FPS, GOP_S * FPS
    rng = np.random.default_rng(21)
    yy, xx = np.mgrid[0:H, 0:W]
    luma = (40 + 150 * xx / W + 30 * yy / H).astype(np.int16)
    chroma = np.full((H // 2, W // 2), 128, np.uint8)
    t0 = time.perf_counter()
    with av.open(str(path), "w") as out:
        s = out.add_stream("libx264", rate=FPS, options={
            "preset": "ultrafast", "keyint": str(gop), "min-keyint": str(gop), "scenecut": "0"})
        s.width, s.height, s.pix_fmt, s.bit_rate = W, H, "yuv420p", BITRATE
        for i in range(n):
            y = luma + rng.integers(-4, 5, (H, W), dtype=np.int16)
            x = (i * 11) % (W - 240)
            y[420:660, x:x + 240] = 230
            planes = np.concatenate([y.clip(0, 255).astype(np.uint8), chroma.reshape(H // 4, W), chroma.reshape(H // 4, W)])
            frame = av.VideoFrame.from_ndarray(planes, format="yuv420p")
            frame.pts = i
            for p in s.encode(frame):
                out.mux(p)
        for p in s.encode():
            out.mux(p)
    return {"frames": n, "encode_s": time.perf_counter() - t0, "bytes": path.stat().st_size}


def repeat_unit(unit: Path, path: Path, repeats: int) -> dict:
    """Mux the unit's packets ``repeats`` times, each copy UNIT_S later: a valid H.264 MP4 of repeats × UNIT_S."""
    import av

    t0 = time.perf_counter()
    with av.open(str(unit)) as src:
        s = src.streams.video[0]
        packets = [(bytes(p), p.pts, p.dts, p.is_keyframe, p.duration) for p in src.demux(s) if p.size]
        shift = int(Fraction(UNIT_S) / s.time_base)
        with av.open(str(path), "w") as out:
            out.metadata["creation_time"] = "2012-06-23T20:00:00.000000Z"
            o = out.add_stream_from_template(s)
            for r in range(repeats):
                for data, pts, dts, key, dur in packets:
                    pkt = av.Packet(data)
                    pkt.stream, pkt.time_base = o, s.time_base
                    pkt.pts, pkt.dts, pkt.is_keyframe, pkt.duration = pts + r * shift, dts + r * shift, key, dur
                    out.mux(pkt)
    return {"frames": len(packets) * repeats, "mux_s": time.perf_counter() - t0, "bytes": path.stat().st_size}


def child(args: list[str]) -> dict:
    """Run this file's ``--child`` mode in a fresh process; its JSON answer."""
    r = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--child", *args], capture_output=True, text=True,
                       check=False)
    if r.returncode != 0:
        raise RuntimeError(f"child {args[0]} failed: {r.stderr[-2000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def _hwm_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def _rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def run_child(mode: str, path: str, extra: list[str]) -> dict:
    from shadowgt.footage import probe, write_mp4
    from shadowgt.footage.decode import _VideoDecoder

    base_mb = _rss_mb()
    if mode == "probe":
        t0 = time.perf_counter()
        info = probe(path)
        return {"s": time.perf_counter() - t0, "frames": info.frames, "fps": info.fps, "base_rss_mb": base_mb,
                "peak_rss_mb": _hwm_mb(), "end_utc": info.document()["end_utc"]}
    if mode == "decode":
        phase = int(extra[0])
        info = probe(path)
        wanted = list(range(phase, info.frames, SAMPLE_EVERY_S * FPS))
        base_mb = _rss_mb()
        dec = _VideoDecoder(Path(path), info.index)
        times, t_prev = [], time.perf_counter()
        checksum = 0
        for i, rgb in dec.frames(wanted):
            checksum += int(rgb[540, 960, 0])
            now = time.perf_counter()
            times.append(now - t_prev)
            t_prev = now
        return {"samples": len(wanted), "phase_frame": phase, "s": sum(times), "per_sample_s": times,
                "pictures": dec.pictures, "base_rss_mb": base_mb, "peak_rss_mb": _hwm_mb(), "shape": list(rgb.shape)}
    if mode == "encode":
        # Overlay frames as the worker makes them: footage frames (from the hour) with a tinted region.
        from shadowgt.footage import iter_frames

        n, video = int(extra[0]), extra[1]
        info = probe(video)
        frames = [rgb for _, rgb in iter_frames(video, range(0, 8 * GOP_S * FPS, GOP_S * FPS), info=info)]
        for k, rgb in enumerate(frames):
            region = rgb[300 + 20 * k:700 + 20 * k, 200:900]
            region[:] = (0.55 * region + 0.45 * np.array([255, 40, 40])).astype(np.uint8)
        base_mb = _rss_mb()
        t0 = time.perf_counter()
        written = write_mp4(path, (frames[i % len(frames)] for i in range(n)), fps=10)
        return {"frames": written, "s": time.perf_counter() - t0, "bytes": os.path.getsize(path),
                "base_rss_mb": base_mb, "peak_rss_mb": _hwm_mb()}
    raise SystemExit(f"unknown child mode {mode}")


def main() -> int:
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        print(json.dumps(run_child(sys.argv[2], sys.argv[3], sys.argv[4:])))
        return 0
    ap = argparse.ArgumentParser()
    ap.add_argument("--minutes", type=int, default=60, help="length of the generated video")
    ap.add_argument("--out", default="docs")
    ap.add_argument("--keep", help="write the videos here and keep them (default: a scratch folder, removed)")
    a = ap.parse_args()
    load0, t_start, uptime0 = os.getloadavg(), time.time(), _uptime()
    work = Path(a.keep) if a.keep else Path(tempfile.mkdtemp(prefix="shadowgt-bench-footage-"))
    work.mkdir(parents=True, exist_ok=True)
    try:
        log("footage: encoding a 10-s 1080p unit")
        unit = make_unit(work / "unit.mp4")
        log(f"footage: muxing {a.minutes} min")
        hour = repeat_unit(work / "unit.mp4", work / "hour.mp4", a.minutes * 60 // UNIT_S)
        log("footage: probe")
        probes = [child(["probe", str(work / "hour.mp4")]) for _ in range(3)]
        log("footage: sampled decode on keyframes")
        on_key = child(["decode", str(work / "hour.mp4"), "0"])
        log("footage: sampled decode mid-GOP")
        mid = child(["decode", str(work / "hour.mp4"), str(GOP_S * FPS // 2)])
        log("footage: overlay encode")
        enc = child(["encode", str(work / "overlay.mp4"), "360", str(work / "hour.mp4")])
    finally:
        if not a.keep:
            shutil.rmtree(work, ignore_errors=True)
    res = {"date_utc": time.strftime("%Y-%m-%d %H:%M", time.gmtime(t_start)), "git": machine_info()["git"],
           "uptime_start": uptime0, "uptime_end": _uptime(), "load_start": load0, "load_end": os.getloadavg(),
           "minutes": (time.time() - t_start) / 60, "video": {"width": W, "height": H, "fps": FPS, "gop_s": GOP_S,
           "bitrate": BITRATE, "minutes": a.minutes, **hour}, "unit": unit, "probe": probes,
           "decode_on_keyframes": on_key, "decode_mid_gop": mid, "overlay_encode": enc}
    out = ROOT / a.out
    out.mkdir(parents=True, exist_ok=True)
    (out / "footage_bench.json").write_text(json.dumps(res, indent=2))
    md = markdown(res)
    write_section(out / "BENCHMARKS.md", BEGIN, END, md)
    print(md)
    return 0


def _uptime() -> str:
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True, check=False).stdout.strip()
    except OSError:
        return ""


def markdown(res: dict) -> str:
    v, probes = res["video"], res["probe"]
    probe_s = sorted(p["s"] for p in probes)[len(probes) // 2]
    each = ", ".join(f"{p['s']:.2f}" for p in probes)
    rows = []
    for label, d in (("on keyframes (phase 0 s)", res["decode_on_keyframes"]),
                     (f"mid-GOP (phase {GOP_S * FPS // 2 / FPS:g} s)", res["decode_mid_gop"])):
        per = np.asarray(d["per_sample_s"])
        rows.append([label, d["samples"], d["pictures"], f"{d['s']:.1f}", f"{1000 * np.median(per):.0f}",
                     f"{1000 * np.percentile(per, 95):.0f}", f"{d['peak_rss_mb']:.0f}", f"{d['base_rss_mb']:.0f}"])
    table = md_table(["sampled frames (every 10 s)", "samples", "pictures decoded", "total s", "ms a sample (median)",
                      "p95 ms", "peak RSS MB", "RSS before MB"], rows, "lrrrrrrr")
    enc = res["overlay_encode"]
    return "\n".join([
        BEGIN, "## L. Footage: an hour of 1080p H.264 (issue 21)", "",
        f"Written by `python3 bench/footage.py` on {res['date_utc']} UTC in {res['minutes']:.1f} min, code at "
        f"{res['git']}; load average {res['load_start'][0]:.2f} at start, {res['load_end'][0]:.2f} at end "
        f"(`uptime` at start: {res['uptime_start']}). The video: {v['minutes']} min of {v['width']}×{v['height']} at "
        f"{v['fps']} frames/s ({v['frames']:,} frames, {v['bytes'] / 1e9:.2f} GB, {v['bytes'] * 8 / (v['minutes'] * 60) / 1e6:.1f} "
        f"Mbit/s), H.264, a keyframe every {v['gop_s']} s; one 10-s unit encoded ({res['unit']['encode_s']:.0f} s) and "
        f"muxed {v['minutes'] * 6} times ({v['mux_s']:.0f} s), so the hour exists on disk as a camera's would. Each "
        "measure runs in a process of its own; RSS is that process's (VmHWM), imports included.", "",
        f"- Probe (demux every packet, decode the first frame): **{probe_s:.2f} s** for the hour (median of "
        f"{len(probes)}: {each} s; page cache warm), "
        f"{1e6 * probe_s / v['frames']:.1f} µs a frame, peak RSS {max(p['peak_rss_mb'] for p in probes):.0f} MB.",
        f"- Overlay video: `write_mp4` of {enc['frames']} frames at 1080p (libx264 veryfast, crf 20): "
        f"**{1000 * enc['s'] / enc['frames']:.0f} ms a frame** ({enc['frames'] / enc['s']:.1f} frames/s), peak RSS "
        f"{enc['peak_rss_mb']:.0f} MB.", "",
        "Sampled decode (the worker's path: `iter_frames` seeks to the keyframe before each sample, by pts, and "
        "decodes from there):", "",
        table, "",
        f"A sample costs its keyframe plus the pictures between: on a keyframe one picture, mid-GOP "
        f"{GOP_S * FPS // 2 + 1} (the average over phases), at a GOP's end {GOP_S * FPS}; of the "
        f"{SAMPLE_EVERY_S * FPS - 1} frames between two samples, those before the later sample's keyframe are never "
        "decoded. Memory stays flat over the samples (one frame handed out at a time, at most "
        "FOOTAGE_DECODE_THREADS decoder threads): the worker's bound is 600 MB.", "", END])


if __name__ == "__main__":
    sys.exit(main())
