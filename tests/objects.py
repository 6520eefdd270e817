"""One of each of the API's objects, made for real through the API by one key (a worker must run):
a rendered job with every kind of frame file, its footage and overlays, an evaluation, a preview
with a backdrop, a calibration, a fit, an image (and a label mask) and a mesh asset, footage uploaded
as an input and a job timed by it (with its overlays and overlay video). The walks over the OpenAPI document
(tests/test_key_isolation.py, tests/test_schemathesis.py) call every route with them.
"""

from __future__ import annotations

import io
import zipfile

import numpy as np
from PIL import Image

from tests.conftest import make_request
from tests.stack import wait_for

W, H = 32, 24


def png(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(a).save(buf, format="PNG")
    return buf.getvalue()


def zip_of(members: dict[str, bytes]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    return buf.getvalue()


BOX_OBJ = b"v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nv 1 0 1\nv 1 1 1\nv 0 1 1\n" \
          b"f 1 3 2\nf 1 4 3\nf 5 6 7\nf 5 7 8\nf 1 2 6\nf 1 6 5\nf 2 3 7\nf 2 7 6\nf 3 4 8\nf 3 8 7\nf 4 1 5\nf 4 5 8\n"


def small_request(**output) -> dict:
    return make_request(time={"start": "2012-06-23T15:00:00", "end": "2012-06-23T15:01:00", "step_s": 60},
                        camera={"width_px": W, "height_px": H},
                        output={"mask_method": "exact", "images": True, **output})


def label_mask() -> np.ndarray:
    """A binary label of the small request's camera: a block of cast shadow, rows 8 to 15, columns 4 to 11."""
    m = np.zeros((H, W), np.uint8)
    m[8:16, 4:12] = 255
    return m


LABEL_POLYGON = [16.0, 8.0, 28.0, 8.0, 28.0, 16.0, 16.0, 16.0]
"""A labelled shadow as a COCO polygon, beside the label mask's."""


def fit_body(label_id: str, request: dict | None = None, **label) -> dict:
    """A small fit of ``small_request`` (or ``request``) to one label (``label_id``'s mask unless ``label`` says)."""
    return {"request": request or small_request(), "labels": [label or {"footage_frame": 0, "mask": label_id}],
            "free": {"scene.objects[0].height_m": [0.5, 1.5]}, "max_renders": 200}


def multipart_bodies() -> dict[tuple[str, str], dict]:
    """(method, path) → a valid multipart body for each operation that takes one (for the objects below)."""
    frames = zip_of({f"{i:06d}.png": png(np.full((H, W, 3), 90 + i, np.uint8)) for i in range(2)})
    predictions = zip_of({f"masks/{i:06d}.png": png(np.zeros((H, W), np.uint8)) for i in range(2)})
    return {("post", "/v1/jobs/{job_id}/footage"): {"files": {"frames": ("f.zip", frames, "application/zip")}},
            ("post", "/v1/jobs/{job_id}/evaluate"): {"files": {"predictions": ("p.zip", predictions, "application/zip")}}}


def small_video() -> bytes:
    """A 3-frame H.264 MP4 of the small requests' camera size, with a creation time."""
    import tempfile
    from pathlib import Path

    from tests.footage_media import write_video

    with tempfile.TemporaryDirectory() as d:
        return write_video(Path(d) / "v.mp4", 3, size=(W, H), creation_time="2012-06-23T20:00:00Z").read_bytes()


def footage_timed_request(footage_id: str) -> dict:
    req = small_request()
    req["time"] = {"footage": footage_id}
    return req


def ended(client, url: str, what: str, done=("finished",), headers=None) -> dict:
    st = wait_for(lambda: (lambda s: s if s["status"] in (*done, "failed", "canceled") else None)(
        client.get(url, headers=headers).json()), 240, what=what)
    assert st["status"] in done, (what, st)
    return st


def make_objects(client, headers: dict) -> dict[str, str]:
    """One of each object, made with ``headers`` (the key), each ended; their ids (``frame``: a frame index)."""
    ids = {"frame": "0"}
    for kind, (name, blob) in {"image": ("b.png", png(np.full((H, W, 3), 120, np.uint8))),
                               "label": ("label.png", png(label_mask())),
                               "mesh": ("box.obj", BOX_OBJ)}.items():
        r = client.post("/v1/assets", files={"file": (name, blob)}, headers=headers)
        assert r.status_code == 201, r.text
        ids[kind] = r.json()["id"]
    r = client.post("/v1/jobs", json=small_request(attached_shadow_mask=True, penumbra=True, penumbra_samples=8,
                                                   instances=True), headers=headers)
    assert r.status_code == 202, r.text
    ids["job"] = r.json()["id"]
    r = client.post("/v1/footage", files={"file": ("v.mp4", small_video())}, headers=headers)
    assert r.status_code == 201, r.text
    ids["footage"] = r.json()["id"]
    r = client.post("/v1/jobs", json=footage_timed_request(ids["footage"]), headers=headers)
    assert r.status_code == 202, r.text
    ids["footage_job"] = r.json()["id"]
    r = client.post("/v1/previews", json={"request": small_request(), "frame_index": 0, "backdrop": ids["image"]},
                    headers=headers)
    assert r.status_code == 202, r.text
    ids["preview"] = r.json()["id"]
    views = [("files", (f"v{k}.png", png(np.full((48, 64), 40 * k, np.uint8)))) for k in range(3)]
    r = client.post("/v1/calibrations", files=views, headers=headers,
                    data={"pattern_cols": "7", "pattern_rows": "5", "square_size_m": "0.03"})
    assert r.status_code == 202, r.text
    ids["calibration"] = r.json()["id"]
    r = client.post("/v1/fits", json=fit_body(ids["label"]), headers=headers)
    assert r.status_code == 202, r.text
    ids["fit"] = r.json()["id"]
    ended(client, f"/v1/jobs/{ids['job']}", "the job", headers=headers)
    bodies = multipart_bodies()
    r = client.post(f"/v1/jobs/{ids['job']}/footage", headers=headers, **bodies[("post", "/v1/jobs/{job_id}/footage")])
    assert r.status_code == 202, r.text
    r = client.post(f"/v1/jobs/{ids['job']}/evaluate", headers=headers, **bodies[("post", "/v1/jobs/{job_id}/evaluate")])
    assert r.status_code == 202, r.text
    ids["evaluation"] = r.json()["id"]
    ended(client, f"/v1/jobs/{ids['job']}/footage", "the overlays", headers=headers)
    ended(client, f"/v1/jobs/{ids['job']}/evaluations/{ids['evaluation']}", "the evaluation", headers=headers)
    ended(client, f"/v1/previews/{ids['preview']}", "the preview", headers=headers)
    ended(client, f"/v1/calibrations/{ids['calibration']}", "the calibration", done=("finished", "failed"),
          headers=headers)
    ended(client, f"/v1/jobs/{ids['footage_job']}", "the footage-timed job", headers=headers)
    wait_for(lambda: client.get(f"/v1/jobs/{ids['footage_job']}/overlay.mp4", headers=headers).status_code == 200,
             240, what="the overlay video")
    ended(client, f"/v1/fits/{ids['fit']}", "the fit", headers=headers)
    return ids
