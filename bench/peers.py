"""Peers, same scene, one run (issue 15, item 5): binary cast-shadow masks of the paper's cylinder
(examples/paper_cylinder.json, 512×384) under about 40 suns of its afternoon, from

- shadowgt, exact masks, images off and on (deferred shading);
- Blender through ``bpy``: Cycles on the CPU, 1 sample a pixel through a 0.01 px box filter (so
  at the pixel centre) with no bounces: direct sun only, which one sample renders without noise;
- Mitsuba 3 (``mitsuba``, LLVM): the ``direct`` integrator, 1 sample a pixel at pixel centres
  (``stratified`` sampler, no jitter), shading normals beside it (``aov``);
- Mitsuba 3 through its own ray-casting API (``Scene.ray_intersect`` for the primary hits, once,
  ``Scene.ray_test`` for the shadow rays of each sun): its fastest mode for a binary mask;
- Embree (``embreex``): a vectorised ray cast, one primary and one shadow ray a pixel (and a
  variant that keeps the primary hits of the first frame: the practical limit).

Each system runs in a process of its own (start-up = spawn to scene ready, counted apart), once a
round, the order rotated each round so that the load of a shared machine hits all alike; frames/s
is the median over rounds of frames ÷ (scene ready → last mask in memory). Masks are compared
with the analytic reference (tests/analytic.py) of every sun: IoU pooled over the frames, and
wrong pixels.

Not part of the test suite. Needs the optional extras (``pip install -e '.[peers]'``, best in a
virtual environment of its own) and, for Mitsuba's LLVM back end, a libLLVM that knows its
instructions (Debian 12: ``apt-get install libllvm19``; found automatically, or set
``DRJIT_LIBLLVM_PATH``).

    python3 bench/peers.py [--rounds 3] [--quick] [--peers-python .venv/bin/python] [--out docs]
"""

from __future__ import annotations

import argparse
import glob
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

BEGIN, END = "<!-- peers:begin -->", "<!-- peers:end -->"
SYSTEMS = ["shadowgt", "shadowgt_16", "shadowgt_images", "blender", "mitsuba", "mitsuba_rays", "embree",
           "embree_cached"]
LABELS = {
    "shadowgt": "**shadowgt, exact mask** (POV-Ray 3.7, 48 suns a frame)",
    "shadowgt_16": "shadowgt, exact mask, 16 suns a POV-Ray frame (the packing before 48)",
    "shadowgt_images": "shadowgt, exact mask + images (deferred shading)",
    "blender": "Blender Cycles (bpy), CPU, 1 spp, direct light only",
    "mitsuba": "Mitsuba 3, LLVM, direct integrator, 1 spp at pixel centres",
    "mitsuba_rays": "Mitsuba 3, LLVM, ray_intersect once + ray_test a sun (visibility rays)",
    "embree": "Embree (embreex), 1 primary + 1 shadow ray a pixel",
    "embree_cached": "Embree, primary hits of frame 1 kept, 1 shadow ray a pixel",
}
CYL_SEGMENTS = 2048
"""Sides of the tessellated cylinder (Blender, Embree): its edge is within 1.8e-7 m of the circle."""


def scene(quick: bool) -> dict:
    req = json.loads((ROOT / "examples" / "paper_cylinder.json").read_text())
    if quick:
        req["camera"].update(width_px=128, height_px=96)
    return req


def suns(req: dict, n: int) -> list[tuple[float, float]]:
    """(scene azimuth, apparent elevation) of ``n`` daylight frames spread over the example's sequence."""
    from shadowgt.request import JobRequest
    from shadowgt.plan import plan_frames

    plan = plan_frames(JobRequest.model_validate(req))
    up = np.flatnonzero(plan.sun_up)
    pick = up[np.linspace(0, len(up) - 1, n).round().astype(int)]
    return [(float(plan.sun_azimuth_scene_deg[i]), float(plan.sun_apparent_elevation_deg[i])) for i in pick]


def sun_vector(az_deg: float, el_deg: float) -> np.ndarray:
    from tests.analytic import sun_vector as sv

    return sv(az_deg, el_deg)


# --- the systems, each in a process of its own ----------------------------------------------------


def run_shadowgt(req: dict, sun_list, images: bool, suns_per_frame: int | None = None):
    import shutil

    from shadowgt.request import JobRequest
    from shadowgt.plan import FramePlan
    from shadowgt.pipeline import FrameRenderer
    from shadowgt.store import FileKind, FrameStore
    from shadowgt.mask import read_mask_png

    r = dict(req, output={"mask_method": "exact", "images": images})
    jr = JobRequest.model_validate(r)
    plan = FramePlan.for_known_suns(sun_list)
    d = Path(tempfile.mkdtemp(prefix="shadowgt-peers-"))
    store = FrameStore(d)
    fr = FrameRenderer(jr, plan, store, **({} if suns_per_frame is None else {"suns_per_frame": suns_per_frame}))
    fr.scene  # noqa: B018  (scene ready)
    spans = _time_the_parts()
    yield "ready"
    t0 = time.time()
    fr.render(range(len(plan)))
    _spans_summary(spans, t0, time.time(), out=os.environ.get("PEERS_SPANS_FILE"))
    masks = [read_mask_png(store.frame_path(FileKind.mask, i)) for i in range(len(plan))]
    yield masks
    shutil.rmtree(d)


def _time_the_parts() -> list[tuple[str, float, float, int]]:
    """Wrap the calls a render's time goes to (each POV-Ray process, the unpacking, the PNG encoding,
    the file writes), from any thread: (what, start, end, frames) each."""
    import threading

    import shadowgt.passes as passes
    import shadowgt.povray as povray
    import shadowgt.truth.cast as cast

    spans: list[tuple[str, float, float, int]] = []
    lock = threading.Lock()

    def wrap(owner, name, what, frames=lambda a, k: 1):
        f = getattr(owner, name)

        def timed(*a, **k):
            t = time.time()
            try:
                return f(*a, **k)
            finally:
                with lock:
                    spans.append((what, t, time.time(), frames(a, k)))
        setattr(owner, name, timed)

    wrap(povray.PovrayRunner, "render_batch", "POV-Ray process (spawn to frames read)", lambda a, k: a[2])
    wrap(passes, "unpack_cast_shadow_bits", "unpack a packed frame")
    wrap(passes, "unpack_exact_mask_passes", "unpack a packed frame")
    wrap(cast, "encode_png", "encode a mask PNG")
    import shadowgt.pipeline as pipeline

    wrap(pipeline, "atomic_write", "write a frame file")
    return spans


def _spans_summary(spans, t0: float, t1: float, out: str | None) -> None:
    """Per part: calls, summed wall s, and the POV-Ray critical path: render start to the first
    process's start, the first start to the last end, the last end to the render's end."""
    if not out:
        return
    parts: dict[str, dict] = {}
    for what, a, b, n in spans:
        d = parts.setdefault(what, {"calls": 0, "wall_s": 0.0, "frames": 0})
        d["calls"] += 1
        d["wall_s"] += b - a
        d["frames"] += n
    pov = [(a, b) for what, a, b, _ in spans if what.startswith("POV-Ray")]
    info = {"render_s": t1 - t0, "parts": parts}
    if pov:
        info.update(before_first_povray_s=min(a for a, _ in pov) - t0,
                    povray_span_s=max(b for _, b in pov) - min(a for a, _ in pov),
                    after_last_povray_s=t1 - max(b for _, b in pov),
                    povray_each_s=sorted(b - a for a, b in pov))
    Path(out).write_text(json.dumps(info))


def _cylinder_mesh(base, radius, height, segments=CYL_SEGMENTS):
    """Side and top cap of a vertical cylinder as triangles (vertices (n, 3), faces (m, 3))."""
    a = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    ring = np.stack([radius * np.cos(a), radius * np.sin(a)], axis=1)
    bottom = np.column_stack([ring + base[:2], np.full(segments, base[2] - 0.01)])
    top = np.column_stack([ring + base[:2], np.full(segments, base[2] + height)])
    centre = np.array([[base[0], base[1], base[2] + height]])
    v = np.vstack([bottom, top, centre])
    k = np.arange(segments)
    k1 = (k + 1) % segments
    side = np.vstack([np.column_stack([k, k1, segments + k1]), np.column_stack([k, segments + k1, segments + k])])
    cap = np.column_stack([segments + k, segments + k1, np.full(segments, 2 * segments)])
    return v, np.vstack([side, cap])


def run_embree(req: dict, sun_list, cached: bool):
    from embreex import rtcore_scene as rtcs
    from embreex.mesh_construction import TriangleMesh

    from tests.analytic import camera_rays

    cam, cyl = req["camera"], req["scene"]["objects"][0]
    w, h = cam["width_px"], cam["height_px"]
    origin, dirs = camera_rays(cam["position_m"], cam["look_at_m"], cam["hfov_deg"], w, h)
    dirs = dirs.reshape(-1, 3).astype(np.float32)
    origins = np.broadcast_to(np.asarray(origin, np.float32), dirs.shape).copy()
    v, f = _cylinder_mesh(np.asarray(cyl["base_m"], float), cyl["radius_m"], cyl["height_m"])
    ground_v = np.array([[-1e3, -1e3, 0], [1e3, -1e3, 0], [1e3, 1e3, 0], [-1e3, 1e3, 0]])
    verts = np.vstack([v, ground_v]).astype(np.float32)
    faces = np.vstack([f, np.array([[0, 1, 2], [0, 2, 3]]) + len(v)]).astype(np.int32)
    sc = rtcs.EmbreeScene()
    TriangleMesh(sc, verts, faces)
    yield "ready"

    def primary():
        hit = sc.run(origins, dirs, output=1)
        t = hit["tfar"]
        ok = hit["geomID"] >= 0
        n = hit["Ng"].astype(np.float64)
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30)
        n *= -np.sign(np.einsum("ij,ij->i", n, dirs))[:, None]  # towards the camera
        p = origins + np.where(ok, t, 0.0)[:, None] * dirs
        return ok, n, p

    masks, prim = [], None
    for az, el in sun_list:
        if prim is None or not cached:
            prim = primary()
        ok, n, p = prim
        s = sun_vector(az, el)
        facing = ok & (n @ s > 0)
        o2 = (p + 1e-5 * n).astype(np.float32)
        d2 = np.broadcast_to(s.astype(np.float32), o2.shape).copy()
        occluded = np.zeros(len(o2), bool)
        idx = np.flatnonzero(facing)
        occluded[idx] = sc.run(o2[idx], d2[idx], query="OCCLUDED") >= 0
        masks.append((facing & occluded).reshape(h, w))
    yield masks


def _llvm_path() -> str | None:
    found = sorted(glob.glob("/usr/lib/x86_64-linux-gnu/libLLVM*.so*") + glob.glob("/usr/lib/llvm-*/lib/libLLVM*.so*"),
                   key=lambda p: [int(x) for x in __import__("re").findall(r"\d+", Path(p).name)[:1]] or [0])
    return found[-1] if found else None


def run_mitsuba(req: dict, sun_list):
    if "DRJIT_LIBLLVM_PATH" not in os.environ and _llvm_path():
        os.environ["DRJIT_LIBLLVM_PATH"] = _llvm_path()
    import mitsuba as mi

    mi.set_variant("llvm_ad_rgb")
    cam, cyl = req["camera"], req["scene"]["objects"][0]
    w, h = cam["width_px"], cam["height_px"]
    T = mi.ScalarTransform4f
    b = cyl["base_m"]

    def scene_dict(s):
        return {
            "type": "scene",
            "integrator": {"type": "aov", "aovs": "nn:sh_normal",
                           "direct": {"type": "direct", "emitter_samples": 1, "bsdf_samples": 0}},
            "sensor": {"type": "perspective", "fov": cam["hfov_deg"], "fov_axis": "x",
                       "to_world": T().look_at(origin=cam["position_m"], target=cam["look_at_m"], up=[0, 0, 1]),
                       "film": {"type": "hdrfilm", "width": w, "height": h, "rfilter": {"type": "box"},
                                "pixel_format": "rgb"},
                       "sampler": {"type": "stratified", "sample_count": 1, "jitter": False}},
            "ground": {"type": "rectangle", "to_world": T().scale([1e3, 1e3, 1.0]),
                       "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": [1, 1, 1]}}},
            "cyl": {"type": "cylinder", "p0": [b[0], b[1], b[2] - 0.01], "p1": [b[0], b[1], b[2] + cyl["height_m"]],
                    "radius": cyl["radius_m"],
                    "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": [1, 1, 1]}}},
            "cap": {"type": "disk", "to_world": T().translate([b[0], b[1], b[2] + cyl["height_m"]]).scale(cyl["radius_m"]),
                    "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": [1, 1, 1]}}},
            "sun": {"type": "directional", "direction": [float(-x) for x in s], "irradiance": {"type": "rgb", "value": 1.0}},
        }

    scn = mi.load_dict(scene_dict(sun_vector(*sun_list[0])))
    params = mi.traverse(scn)
    key = next(k for k in params.keys() if k.startswith("sun.") and "to_world" in k)
    yield "ready"
    masks = []
    for az, el in sun_list:
        s = sun_vector(az, el)
        params[key] = T().look_at(origin=[0, 0, 0], target=[float(-x) for x in s], up=_any_up(s))
        params.update()
        img = np.asarray(mi.render(scn, spp=1))
        lit, n = img[..., :3].max(axis=-1), img[..., -3:]
        hit = np.linalg.norm(n, axis=-1) > 0.5
        masks.append(hit & (n @ s > 0) & (lit <= 0))
    yield masks


def run_mitsuba_rays(req: dict, sun_list):
    """Mitsuba's own ray casting: the primary hits once (the camera and scene are static), then one
    occlusion ray (``ray_test``) a pixel that faces the sun, a frame a sun."""
    if "DRJIT_LIBLLVM_PATH" not in os.environ and _llvm_path():
        os.environ["DRJIT_LIBLLVM_PATH"] = _llvm_path()
    import drjit as dr
    import mitsuba as mi

    from tests.analytic import camera_rays

    mi.set_variant("llvm_ad_rgb")
    cam, cyl = req["camera"], req["scene"]["objects"][0]
    w, h = cam["width_px"], cam["height_px"]
    T = mi.ScalarTransform4f
    b = cyl["base_m"]
    scn = mi.load_dict({
        "type": "scene",
        "ground": {"type": "rectangle", "to_world": T().scale([1e3, 1e3, 1.0])},
        "cyl": {"type": "cylinder", "p0": [b[0], b[1], b[2] - 0.01], "p1": [b[0], b[1], b[2] + cyl["height_m"]],
                "radius": cyl["radius_m"]},
        "cap": {"type": "disk", "to_world": T().translate([b[0], b[1], b[2] + cyl["height_m"]]).scale(cyl["radius_m"])},
    })
    origin, dirs = camera_rays(cam["position_m"], cam["look_at_m"], cam["hfov_deg"], w, h)
    dirs = dirs.reshape(-1, 3)
    o = np.broadcast_to(np.asarray(origin, float), dirs.shape)
    rays = mi.Ray3f(o=mi.Point3f(*(o[:, k].astype(np.float32) for k in range(3))),
                    d=mi.Vector3f(*(dirs[:, k].astype(np.float32) for k in range(3))))
    si = scn.ray_intersect(rays)
    valid = si.is_valid()
    n = dr.select(dr.dot(si.n, rays.d) < 0, si.n, -si.n)  # towards the camera
    dr.eval(si, valid, n)
    yield "ready"
    masks = []
    for az, el in sun_list:
        s = sun_vector(az, el)
        # Opaque: the sun is a kernel argument, so one compiled kernel serves every frame.
        d = mi.Vector3f(*(dr.opaque(mi.Float, float(x)) for x in s))
        facing = valid & (dr.dot(n, d) > 0)
        occluded = scn.ray_test(si.spawn_ray(d), active=facing)
        masks.append(np.array(facing & occluded).reshape(h, w))
    yield masks


def _any_up(s):
    return [0.0, 0.0, 1.0] if abs(s[2]) < 0.99 else [0.0, 1.0, 0.0]


def run_blender(req: dict, sun_list):
    import bpy
    from mathutils import Vector
    from PIL import Image

    cam_d, cyl = req["camera"], req["scene"]["objects"][0]
    w, h = cam_d["width_px"], cam_d["height_px"]
    bpy.ops.wm.read_factory_settings(use_empty=True)
    sc = bpy.context.scene
    sc.render.engine = "CYCLES"
    sc.cycles.device = "CPU"
    sc.cycles.samples = 1
    sc.cycles.use_adaptive_sampling = False
    sc.cycles.use_denoising = False
    sc.cycles.max_bounces = 0  # direct light only: one sample is exact for a sun of angle 0
    sc.cycles.pixel_filter_type = "BOX"
    sc.cycles.filter_width = 0.01  # the one sample a pixel falls at its centre
    sc.render.threads_mode = "FIXED"
    sc.render.threads = os.cpu_count() or 2
    sc.render.resolution_x, sc.render.resolution_y, sc.render.resolution_percentage = w, h, 100
    sc.view_settings.view_transform = "Standard"
    sc.render.dither_intensity = 0.0  # no noise added to the 8-bit output
    sc.render.image_settings.file_format = "PNG"
    sc.render.image_settings.color_mode = "RGB"
    world = bpy.data.worlds.new("black")
    world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Strength"].default_value = 0.0
    sc.world = world

    cam_data = bpy.data.cameras.new("cam")
    cam_data.sensor_fit = "HORIZONTAL"
    cam_data.angle = math.radians(cam_d["hfov_deg"])
    cam = bpy.data.objects.new("cam", cam_data)
    sc.collection.objects.link(cam)
    cam.location = Vector(cam_d["position_m"])
    cam.rotation_mode = "QUATERNION"
    cam.rotation_quaternion = (Vector(cam_d["look_at_m"]) - cam.location).to_track_quat("-Z", "Y")
    sc.camera = cam

    def material(name, rgb, emit):
        m = bpy.data.materials.new(name)
        m.use_nodes = True
        nt = m.node_tree
        nt.nodes.clear()
        out = nt.nodes.new("ShaderNodeOutputMaterial")
        if emit:
            sh = nt.nodes.new("ShaderNodeEmission")
            sh.inputs["Strength"].default_value = 1.0
            if hasattr(m, "emission_sampling"):
                m.emission_sampling = "NONE"  # seen, but lights nothing
        else:
            sh = nt.nodes.new("ShaderNodeBsdfDiffuse")
        sh.inputs["Color"].default_value = (*rgb, 1.0)
        nt.links.new(sh.outputs[0], out.inputs["Surface"])
        return m

    # Red: the ground, lit by the sun; blue: the cylinder, emissive (it receives no cast shadow of its own).
    bpy.ops.mesh.primitive_plane_add(size=2000.0, location=(0, 0, 0))
    bpy.context.object.data.materials.append(material("ground", (1, 0, 0), False))
    bpy.ops.mesh.primitive_cylinder_add(vertices=CYL_SEGMENTS, radius=cyl["radius_m"], depth=cyl["height_m"] + 0.01,
                                        location=(cyl["base_m"][0], cyl["base_m"][1],
                                                  cyl["base_m"][2] + (cyl["height_m"] - 0.01) / 2))
    bpy.context.object.data.materials.append(material("cyl", (0, 0, 1), True))
    sun_data = bpy.data.lights.new("sun", type="SUN")
    sun_data.angle = 0.0
    sun_data.energy = 1000.0  # saturates every lit pixel: lit or not is all the mask reads
    sun = bpy.data.objects.new("sun", sun_data)
    sun.rotation_mode = "QUATERNION"
    sc.collection.objects.link(sun)
    out_png = Path(tempfile.mkdtemp(prefix="shadowgt-peers-bpy-")) / "frame.png"
    sc.render.filepath = str(out_png)
    yield "ready"
    masks = []
    for az, el in sun_list:
        s = sun_vector(az, el)
        sun.rotation_quaternion = Vector([float(-x) for x in s]).to_track_quat("-Z", "Y")
        bpy.ops.render.render(write_still=True)
        with Image.open(out_png) as im:
            px = np.asarray(im.convert("RGB"))
        masks.append((px[..., 2] < 128) & (px[..., 0] < 128))
    yield masks


def worker(name: str, req: dict, sun_list, out: Path, spawned_at: float) -> None:
    t_start = time.time()
    os.environ["PEERS_SPANS_FILE"] = str(out.with_suffix(".spans.json"))
    gen = {"shadowgt": lambda: run_shadowgt(req, sun_list, False),
           "shadowgt_16": lambda: run_shadowgt(req, sun_list, False, 16),
           "shadowgt_images": lambda: run_shadowgt(req, sun_list, True),
           "blender": lambda: run_blender(req, sun_list),
           "mitsuba": lambda: run_mitsuba(req, sun_list),
           "mitsuba_rays": lambda: run_mitsuba_rays(req, sun_list),
           "embree": lambda: run_embree(req, sun_list, False),
           "embree_cached": lambda: run_embree(req, sun_list, True)}[name]()
    assert next(gen) == "ready"
    t_ready = time.time()
    masks = next(gen)
    t_end = time.time()
    np.savez_compressed(out, masks=np.stack(masks))
    spans_path = out.with_suffix(".spans.json")
    info = {"startup_s": t_ready - spawned_at, "python_start_s": t_start - spawned_at, "render_s": t_end - t_ready,
            "frames": len(masks), "fps": len(masks) / (t_end - t_ready)}
    if spans_path.exists():
        info["spans"] = json.loads(spans_path.read_text())
    (out.with_suffix(".json")).write_text(json.dumps(info))
    gen.close()


# --- the run ------------------------------------------------------------------------------------


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--suns", type=int, default=40)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", default="docs")
    ap.add_argument("--peers-python", default=sys.executable, help="a Python with the [peers] extras")
    ap.add_argument("--systems", default=",".join(SYSTEMS))
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    ap.add_argument("--job", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.worker:
        job = json.loads(Path(a.job).read_text())
        worker(a.worker, job["request"], [tuple(s) for s in job["suns"]], Path(job["out"]), job["spawned_at"])
        return 0

    from bench.common import log, machine_info, md_table, publish, reference_shadows
    from bench.metrics import frame_error, pooled

    req = scene(a.quick)
    n_suns = 8 if a.quick else a.suns
    rounds = 1 if a.quick else a.rounds
    sun_list = suns(req, n_suns)
    systems = a.systems.split(",")
    log(f"peers: the analytic reference for {n_suns} suns (untimed)")
    refs = reference_shadows(req["camera"], req["scene"]["objects"], sun_list)
    load0, t0 = os.getloadavg(), time.time()
    work = Path(tempfile.mkdtemp(prefix="shadowgt-peers-run-"))
    runs: dict[str, list[dict]] = {s: [] for s in systems}
    errors: dict[str, dict] = {}
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    for r in range(rounds):
        order = systems[r % len(systems):] + systems[: r % len(systems)]
        for name in order:
            out = work / f"{name}-{r}.npz"
            job = work / f"{name}-{r}.job.json"
            job.write_text(json.dumps({"request": req, "suns": sun_list, "out": str(out), "spawned_at": time.time()}))
            py = sys.executable if name.startswith("shadowgt") else a.peers_python
            log(f"peers round {r + 1}/{rounds}: {name}")
            p = subprocess.run([py, str(Path(__file__).resolve()), "--worker", name, "--job", str(job)], env=env,
                               capture_output=True, text=True, timeout=1800)
            if p.returncode != 0:
                log(f"peers: {name} failed:\n{p.stderr[-3000:]}")
                runs[name].append({"failed": p.stderr[-500:]})
                continue
            info = json.loads(out.with_suffix(".json").read_text())
            runs[name].append(info)
            if r == 0:
                masks = np.load(out)["masks"]
                errors[name] = pooled([frame_error(m, ref) for m, ref in zip(masks, refs)])
    result = {"date_utc": time.strftime("%Y-%m-%d %H:%M", time.gmtime()), "machine": machine_info(),
              "load_start": load0, "load_end": os.getloadavg(), "minutes": (time.time() - t0) / 60,
              "rounds": rounds, "suns": sun_list, "size": f"{req['camera']['width_px']}×{req['camera']['height_px']}",
              "runs": runs, "errors": errors, "quick": a.quick}
    out_dir = ROOT / a.out
    # 40 suns (the default) is section I; another count gets a section of its own beside it.
    tag = "peers" if n_suns == 40 or a.quick else f"peers-{n_suns}"
    result["tag"] = tag
    plot(result, out_dir / f"{tag}.png")
    publish(result, markdown(result), json_path=out_dir / f"{tag}.json", page=out_dir / "BENCHMARKS.md",
            markers=_markers(tag), default=float)
    return 0


def summary(res: dict) -> list[dict]:
    rows = []
    for name, rs in res["runs"].items():
        ok = [x for x in rs if "fps" in x]
        if not ok:
            rows.append({"name": name, "failed": True})
            continue
        e = res["errors"].get(name, {})
        rows.append({"name": name, "fps": statistics.median(x["fps"] for x in ok), "fps_all": [x["fps"] for x in ok],
                     "startup_s": statistics.median(x["startup_s"] for x in ok), "iou": e.get("iou"),
                     "wrong_px": e.get("wrong_px"), "wrong_off_band_px": e.get("wrong_off_band_px"),
                     "frames": ok[0]["frames"]})
    return sorted(rows, key=lambda r: -r.get("fps", 0))


def _markers(tag: str) -> tuple[str, str]:
    return f"<!-- {tag}:begin -->", f"<!-- {tag}:end -->"


def markdown(res: dict) -> str:
    from bench.common import md_table

    tag = res.get("tag", "peers")
    begin, end = _markers(tag)
    title = "## I. Peers, same scene, one run" if tag == "peers" else f"### I, {len(res['suns'])} frames"

    rows = summary(res)
    base = next((r for r in rows if r["name"] == "shadowgt" and not r.get("failed")), None)
    table = []
    for r in rows:
        if r.get("failed"):
            table.append([LABELS[r["name"]], "failed", "", "", "", "", ""])
            continue
        table.append([LABELS[r["name"]], f"{r['fps']:.1f}", " / ".join(f"{x:.1f}" for x in r["fps_all"]),
                      f"{r['fps'] / base['fps']:.2f}×" if base else "—", f"{r['startup_s']:.2f}",
                      f"{r['iou']:.4f}" if r["iou"] is not None else "—",
                      f"{r['wrong_px']:,} ({r['wrong_off_band_px']:,})" if r["wrong_px"] is not None else "—"])
    m = res["machine"]
    split = time_split(res)
    lines = [
        begin, title, "",
        f"Written by `python3 bench/peers.py` on {res['date_utc']} UTC in {res['minutes']:.1f} min, code at {m['git']} "
        f"(load average {res['load_start'][0]:.2f} at start, {res['load_end'][0]:.2f} at end). "
        f"The paper's cylinder at {res['size']}, {len(res['suns'])} suns of its afternoon "
        f"(elevation {min(e for _, e in res['suns']):.1f}°–{max(e for _, e in res['suns']):.1f}°); {res['rounds']} "
        "interleaved rounds, each system in a process of its own once a round (order rotated); frames/s = frames ÷ "
        "(scene ready → last mask in memory), median of the rounds; start-up = process spawn → scene ready (imports, "
        "scene, BVH), median; IoU pooled over the frames against the analytic reference (tests/analytic.py), wrong "
        "pixels in all frames (in brackets: those off the one-pixel band along reference edges).", "",
        md_table(["system", "frames/s", "each round", "vs shadowgt exact", "start-up s", "IoU", "wrong px (off edge)"],
                 table, "lrrrrrr"),
        "",
        "- Blender and Embree see the cylinder as a 2048-sided prism (its edge within 2e-7 m of the circle); Mitsuba "
        "and POV-Ray intersect the cylinder itself. Blender's cylinder is emissive (it lights nothing) and the mask is "
        "the ground that the sun does not reach; the others test “faces the sun and the sun does not reach it” like "
        "the exact mask. Every mask is sampled at the pixel centres (Blender: one sample through a 0.01 px box filter).",
        "- Embree is embreex's `run` on one thread (it has no threading of its own); shadowgt runs its default POV-Ray "
        "processes at once; Cycles and Mitsuba use both cores.",
        "",
        *split,
        f"![frames/s and IoU of the peers]({tag}.png)",
        "", end]
    return "\n".join(lines)


def time_split(res: dict) -> list[str]:
    """Where shadowgt's render time goes, per shadowgt system: medians over the rounds of the wrapped
    calls (bench/peers.py, _time_the_parts); the calls run side by side, so their sums exceed the wall."""
    from bench.common import md_table

    rows = []
    for name, rs in res["runs"].items():
        sp = [x["spans"] for x in rs if "spans" in x]
        if not sp:
            continue

        def med(f):
            vals = [f(x) for x in sp]
            vals = [v for v in vals if v is not None]
            return statistics.median(vals) if vals else None

        def part(key, field="wall_s"):
            return lambda x: sum(v[field] for k, v in x["parts"].items() if k.startswith(key)) if x["parts"] else 0.0

        pov_n = med(part("POV-Ray", "calls"))
        rows.append([LABELS[name].replace("**", ""), f"{med(lambda x: x['render_s']):.3f}",
                     f"{med(lambda x: x.get('before_first_povray_s')):.3f}", f"{med(lambda x: x.get('povray_span_s')):.3f}",
                     f"{med(lambda x: x.get('after_last_povray_s')):.3f}", f"{pov_n:.0f}",
                     f"{med(lambda x: statistics.median(x['povray_each_s'])):.3f}",
                     f"{med(part('unpack')):.3f}", f"{med(part('encode')):.3f}", f"{med(part('write')):.3f}"])
    if not rows:
        return []
    return ["Where shadowgt's render time goes (medians over the rounds; calls from several threads overlap, so the "
            "sums of the last three columns are CPU-ish work, not wall):", "",
            md_table(["system", "render s", "plan → 1st POV-Ray s", "POV-Ray span s", "last POV-Ray → done s",
                      "POV-Ray processes", "each process s (median)", "unpack Σ s", "PNG encode Σ s", "file writes Σ s"],
                     rows, "lrrrrrrrrr"), ""]


def plot(res: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for r in summary(res) if not r.get("failed")]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    names = [LABELS[r["name"]].replace("**", "").split(" (")[0].split(",")[0] + (" +img" if r["name"] == "shadowgt_images" else "")
             + {"embree_cached": " cached", "shadowgt_16": " 16 a frame", "mitsuba_rays": " rays"}.get(r["name"], "")
             for r in rows]
    ax1.barh(names, [r["fps"] for r in rows], color=["tab:orange" if r["name"].startswith("shadowgt") else "tab:grey" for r in rows])
    ax1.set_xlabel("frames/s (median of rounds)")
    ax1.invert_yaxis()
    ax2.barh(names, [max(r["wrong_px"], 0.5) for r in rows], color=["tab:orange" if r["name"].startswith("shadowgt") else "tab:grey" for r in rows])
    ax2.set_xscale("log")
    ax2.set_xlabel(f"wrong pixels in {rows[0]['frames']} frames (log; 0 drawn at 0.5)")
    ax2.invert_yaxis()
    ax2.set_yticklabels([])
    fig.suptitle(f"The paper's cylinder, {res['size']}, {len(res['suns'])} suns")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
