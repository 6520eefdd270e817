"""Remake the guide's pictures (``docs/img/``) from the campus example: ``python3 scripts/docs_pictures.py``.

Each picture is what shadowgt itself makes, through the same functions a worker
calls for a job's footage overlays (:func:`shadowgt.overlay.footage_overlay`):

- ``mask-over-frame.png``: a rendered frame (images on, clear-sky daylight) with its own
  cast-shadow mask tinted and outlined and the objects outlined (the README's picture);
- ``footage-frame.jpg``: the stand-in for a camera's frame (the same render with
  clear-sky daylight and sensor noise: shadowgt has no real footage of this place);
- ``footage-objects.png``: where the objects are (``GET /v1/jobs/{id}/objects.png``);
- ``footage-overlay.jpg``: that frame's overlay with the job's mask at the same time;
- ``footage-overlay-wrong-clock.jpg``: the same frame with the mask of 40 minutes later,
  what a camera clock that is off looks like.

Renders four frames at 640 × 480 (the example's camera, larger) with POV-Ray (a few seconds).
"""

from __future__ import annotations

import copy
import json
import sys
import tempfile
from pathlib import Path

import numpy as np
from PIL import Image

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import shadowgt  # noqa: E402
from shadowgt.overlay import footage_overlay, objects_request, objects_silhouette  # noqa: E402

OUT = ROOT / "docs" / "img"
AT = "2012-06-23T18:00:00"
LATER = "2012-06-23T18:40:00"


def campus(at: str, end: str | None = None, step_s: float = 2400) -> dict:
    req = json.loads((ROOT / "examples" / "campus.json").read_text(encoding="utf-8"))
    for obj in req["scene"]["objects"]:
        if obj.get("type") == "mesh":
            obj["asset"] = str(ROOT / "examples" / obj["asset"])
    req["time"] = {"start": at, "end": end or at, "step_s": step_s}
    req["camera"].update(width_px=640, height_px=480)
    req["output"] = {"mask_method": "exact", "images": True}
    return req


def red_objects(req: dict) -> dict:
    """:func:`objects_request`, which validates as the API does (asset ids only), with the mesh's file put back."""
    paths = {i: o["asset"] for i, o in enumerate(req["scene"]["objects"]) if o.get("type") == "mesh"}
    for i in paths:
        req["scene"]["objects"][i]["asset"] = "0" * 64
    red = objects_request(req)
    for i, path in paths.items():
        red["scene"]["objects"][i]["asset"] = path
    return red


def read(path: Path) -> np.ndarray:
    with Image.open(path) as im:
        return np.asarray(im.convert("RGB") if im.mode != "L" else im)


def render(req: dict, out: Path) -> Path:
    result = shadowgt.render(req, out)
    failed = result.frames[result.frames["status"] != "done"]
    if len(failed):
        raise SystemExit(f"frames failed: {failed.to_dict('records')}")
    return out


def save(rgb: np.ndarray, name: str) -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    # The noisy stand-ins for footage are JPEG, as a camera's frames often are (PNG would be 0.5 MB each).
    Image.fromarray(rgb).save(OUT / name, **({"quality": 88} if name.endswith(".jpg") else {"optimize": True}))
    print(OUT / name)


def main() -> int:
    with tempfile.TemporaryDirectory(prefix="shadowgt-docs-") as d:
        d = Path(d)
        plain = render(campus(AT, LATER), d / "plain")
        objects_req = red_objects(campus(AT))
        silhouette = objects_silhouette(read(render(objects_req, d / "objects") / "images" / "000000.png"))
        daylight = copy.deepcopy(campus(AT))
        daylight["scene"]["lighting"] = {"model": "clear_sky"}
        frame = read(render(daylight, d / "daylight") / "images" / "000000.png").astype(np.float64)

        mask_now = read(plain / "masks" / "000000.png")
        mask_later = read(plain / "masks" / "000001.png")
        save(footage_overlay(frame.astype(np.uint8), mask_now, silhouette), "mask-over-frame.png")

        rng = np.random.default_rng(20)
        footage = np.clip(np.round(frame * 0.97 + 6 + rng.normal(0, 4.0, frame.shape)), 0, 255).astype(np.uint8)
        save(footage, "footage-frame.jpg")
        save(np.where(silhouette, 255, 0).astype(np.uint8), "footage-objects.png")
        save(footage_overlay(footage, mask_now, silhouette), "footage-overlay.jpg")
        save(footage_overlay(footage, mask_later, silhouette), "footage-overlay-wrong-clock.jpg")
    return 0


if __name__ == "__main__":
    sys.exit(main())
