"""Real scenes: what a 200,000-triangle mesh and the campus example cost a frame.

Run once from the checkout root (about two minutes on 2 cores)::

    python3 bench/scenes_real.py

It writes section F of ``docs/BENCHMARKS.md`` (between its markers; the other
sections are left as they are) and ``docs/scenes_real.json``. Frames are
rendered in-process by ``FrameRenderer`` with its default processes, like
section A's in-process rows: wall time of ``render`` (POV-Ray, masks, PNG,
writes) divided by the frames.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench.common import f, known_sun_plan, log, machine_info, md_table, publish, scratch  # noqa: E402

DOC = ROOT / "docs" / "BENCHMARKS.md"
JSON_OUT = ROOT / "docs" / "scenes_real.json"
BEGIN, END = "<!-- scenes_real: begin -->", "<!-- scenes_real: end -->"
SUNS = [(60.0 + 13.0 * k, 15.0 + 4.0 * k) for k in range(16)]
CAMERA = {"position_m": [2.0, -3.0, 1.6], "look_at_m": [0.0, 0.0, 0.3], "hfov_deg": 50, "width_px": 512,
          "height_px": 384}


def _render(req, plan) -> dict:
    from shadowgt.pipeline import FrameRenderer, FrameStatus
    from shadowgt.store import FrameStore

    with scratch() as d:
        fr = FrameRenderer(req, plan, FrameStore(d))
        t0 = time.perf_counter()
        results = fr.render(range(len(plan)))
        wall = time.perf_counter() - t0
    bad = [r for r in results if r.status is not FrameStatus.done]
    if bad:
        raise RuntimeError(bad[0].error)
    return {"frames": len(plan), "wall_s": wall, "s_per_frame": wall / len(plan), "processes": fr.processes,
            "shadow_pixels": sum(r.shadow_pixels for r in results)}


def big_mesh() -> dict:
    import trimesh

    from shadowgt.assets import parse_asset
    from shadowgt.request import JobRequest
    from shadowgt.scene import prepare_scene

    sphere = trimesh.creation.uv_sphere(radius=1.0, count=[225, 225])
    data = sphere.export(file_type="ply")
    t0 = time.perf_counter()
    parsed = parse_asset(data, "sphere.ply")
    parse_s = time.perf_counter() - t0
    base = {"location": {"latitude_deg": 20.57, "longitude_deg": -100.37, "elevation_m": 1857,
                         "timezone": "America/Mexico_City"},
            "time": {"start": "2012-06-23T15:00:00", "end": "2012-06-23T15:00:00", "step_s": 60},
            "camera": CAMERA}
    out = {"triangles": int(parsed.info.triangles), "vertices": int(parsed.info.vertices), "file_bytes": len(data),
           "parse_s": parse_s, "rows": []}
    plan = known_sun_plan(SUNS)
    mesh_obj = {"type": "mesh", "asset": "0" * 64, "position_m": [0.0, 0.0, 0.35], "scale": 0.35}
    prim_obj = {"type": "sphere", "center_m": [0.0, 0.0, 0.35], "radius_m": 0.35}
    for name, obj in (("sphere mesh", mesh_obj), ("sphere primitive", prim_obj)):
        for images in (False, True):
            req = JobRequest.model_validate({**base, "scene": {"objects": [obj]},
                                             "output": {"mask_method": "exact", "images": images}})
            if obj is mesh_obj:
                req.scene.objects[0].attach_geometry(parsed.vertices, parsed.triangles)
            t0 = time.perf_counter()
            text = prepare_scene(req).objects_text
            prep_s = time.perf_counter() - t0
            log(f"{name}, images {images}: rendering {len(plan)} frames")
            r = _render(req, plan)
            out["rows"].append({"scene": name, "images": images, "prepare_s": prep_s, "scene_text_bytes": len(text), **r})
    return out


def campus() -> dict:
    from shadowgt.api import as_request
    from shadowgt.plan import plan_frames

    rows = []
    for images in (False, True):
        req = as_request(ROOT / "examples" / "campus.json")
        req = req.model_copy(update={"output": req.output.model_copy(update={"images": images})})
        plan = plan_frames(req)
        log(f"campus, images {images}: rendering {len(plan)} frames")
        rows.append({"scene": "examples/campus.json", "images": images, **_render(req, plan)})
    return {"rows": rows, "size": f"{req.camera.width_px}×{req.camera.height_px}"}


def write(result: dict) -> None:
    m, c = result["mesh"], result["campus"]
    rows = [[r["scene"] + (" (images)" if r["images"] else " (mask only)"), r["frames"], f(r["wall_s"], 1),
             f(r["s_per_frame"], 3), f(r["prepare_s"], 2), f(r["scene_text_bytes"] / 1e6, 1)] for r in m["rows"]]
    crow = [[r["scene"] + (" (images)" if r["images"] else " (mask only)"), r["frames"], f(r["wall_s"], 1),
             f(r["s_per_frame"], 3)] for r in c["rows"]]
    info = result["machine"]
    text = "\n".join([
        BEGIN,
        "## F. Real scenes: a 200,000-triangle mesh, the campus example",
        "",
        f"Written by `python3 bench/scenes_real.py` on {info['date_utc']} (git {info['git']}); "
        f"{info['nproc']} CPUs, {info['povray']}. FrameRenderer in-process with its default processes "
        f"({m['rows'][0]['processes']}); wall time of `render` over the frames. One run each, on a shared machine.",
        "",
        f"**Mesh**: a UV sphere of {m['triangles']:,} triangles ({m['vertices']:,} vertices, {m['file_bytes'] / 1e6:.1f} MB "
        f"binary PLY; `parse_asset` read and checked it in {m['parse_s']:.2f} s), 0.35 m radius, seen by the paper's "
        f"camera at {CAMERA['width_px']}×{CAMERA['height_px']}, under {len(SUNS)} suns; against the `sphere` primitive.",
        "",
        md_table(["scene", "frames", "wall s", "s/frame", "prepare_scene s", "scene text MB"], rows),
        "",
        f"**Campus** (`examples/campus.json`: 3 GeoJSON buildings in 4 polygons, one with a courtyard; the 64-triangle "
        f"pavilion mesh; a 13 × 13 terrain patch; 2 trees, a pole), {c['size']}, its 21 frames:",
        "",
        md_table(["scene", "frames", "wall s", "s/frame"], crow),
        "",
        "Each POV-Ray process parses the whole scene text once for its batch of frames, so a big mesh costs "
        "its parse per batch (8 frames) and a little per frame to trace (POV-Ray builds a bounding hierarchy over "
        "the triangles).",
        END,
    ])
    # The section is logged, not printed (main says where it went).
    publish(result, text, json_path=JSON_OUT, page=DOC, markers=(BEGIN, END), printed="", indent=1, newline=True)


def main() -> int:
    t0 = time.perf_counter()
    result = {"machine": machine_info(), "mesh": big_mesh(), "campus": campus()}
    result["run_s"] = time.perf_counter() - t0
    write(result)
    log(f"done in {result['run_s']:.0f} s: {DOC} section F, {JSON_OUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
