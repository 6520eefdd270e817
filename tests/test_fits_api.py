"""``/v1/fits`` end to end (issue 22): a real Redis and worker fit a request to labelled frames given as
image assets and as polygons; the API only checks and queues (bounded per key); a running fit is
canceled; bad input is a 422 naming the field."""

from __future__ import annotations

import copy
import io
import time

import numpy as np
import pytest
from PIL import Image

from tests.fit_scene import H, SCENE, W, labels_of, polygons_of, render_at
from tests.stack import wait_for

pytestmark = pytest.mark.timeout(420)

TRUE_OFFSET_S = 137.0


def png(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(a).save(buf, format="PNG")
    return buf.getvalue()


def upload(client, a: np.ndarray) -> str:
    r = client.post("/v1/assets", files={"file": ("label.png", png(a))})
    assert r.status_code in (200, 201), r.text
    return r.json()["id"]


@pytest.fixture(scope="module")
def truth() -> list[np.ndarray]:
    return render_at(SCENE, {"time.clock_offset_s": TRUE_OFFSET_S})


def body(client, truth, **extra) -> dict:
    labels = labels_of(SCENE, truth)
    out = [{"time": labels[0]["time"], "mask": upload(client, np.where(truth[0], 255, 0).astype(np.uint8))},
           {"time": labels[2]["time"], "polygons": polygons_of(truth[2])},
           {"footage_frame": 3, "mask": upload(client, np.where(truth[3], 255, 0).astype(np.uint8))}]
    return {"request": SCENE, "labels": out, "free": {"time.clock_offset_s": [-600, 600]}, "holdout": [2], **extra}


def ended(client, url: str, timeout_s: float = 240) -> dict:
    return wait_for(lambda: (lambda s: s if s["status"] in ("finished", "failed", "canceled") else None)(
        client.get(url).json()), timeout_s, what="the fit")


def test_a_fit_runs_in_a_worker_and_answers_the_fitted_request(stack, truth):
    client, worker, data, tmp = stack
    r = client.post("/v1/fits", json=body(client, truth))
    assert r.status_code == 202, r.text
    url = r.json()["status_url"]
    assert r.headers["location"] == url == f"/v1/fits/{r.json()['id']}"
    time.sleep(0.5)
    assert client.get(url).json()["status"] == "queued"  # no worker yet: the API never fits
    worker()
    st = ended(client, url)
    assert st["status"] == "finished", st
    res = st["result"]
    [p] = res["parameters"]
    assert p["name"] == "time.clock_offset_s" and abs(p["fitted"] - TRUE_OFFSET_S) <= 20 and p["identifiable"]
    assert [f["holdout"] for f in res["frames"]] == [False, False, True]
    assert res["overall"]["fitted"]["after"]["iou"] >= 0.97 and res["overall"]["holdout"]["after"]["iou"] >= 0.97
    assert st["progress"]["renders"] == res["renders"] > 0
    plot = client.get(res["plot_url"])
    assert plot.status_code == 200 and plot.headers["content-type"] == "image/png"
    assert Image.open(io.BytesIO(plot.content)).size == (900, 440)
    # The fitted request is a job request.
    job = client.post("/v1/jobs", json=res["request"])
    assert job.status_code == 202, job.text


@pytest.mark.timeout(600)
def test_a_running_fit_is_canceled_and_each_key_is_bounded(stack, truth):
    client, worker, data, tmp = stack
    long = body(client, truth, free={"time.clock_offset_s": [-600, 600], "camera.rotation_deg.yaw": [8, 16],
                                     "camera.rotation_deg.pitch": [-44, -36], "scene.objects[0].height_m": [8, 10]})
    urls = []
    for _ in range(2):
        r = client.post("/v1/fits", json=long)
        assert r.status_code == 202, r.text
        urls.append(r.json()["status_url"])
    r = client.post("/v1/fits", json=long)
    assert r.status_code == 429 and r.json()["detail"][0]["loc"] == ["settings", "max_active_fits_per_key"], r.text
    # A queued fit canceled never runs; a running one stops within seconds.
    assert client.delete(urls[1]).json()["status"] == "canceled"
    worker()
    wait_for(lambda: (client.get(urls[0]).json().get("progress") or {}).get("renders", 0) > 5, 120,
             what="the fit to render")
    t0 = time.monotonic()
    assert client.delete(urls[0]).json()["status"] == "canceled"
    small = client.post("/v1/fits", json=body(client, truth))
    assert small.status_code == 202
    st = ended(client, small.json()["status_url"])
    assert st["status"] == "finished", st
    assert time.monotonic() - t0 < 200
    for u in urls:
        assert client.get(u).json()["status"] == "canceled" and client.get(u).json()["result"] is None
        assert client.get(u + "/plot.png").status_code == 404
    assert client.delete("/v1/fits/" + "0" * 32).status_code == 404


def test_bad_input_is_a_422_naming_the_field(stack, truth):
    client, worker, data, tmp = stack
    good = body(client, truth)

    def err(change) -> dict:
        b = copy.deepcopy(good)
        change(b)
        r = client.post("/v1/fits", json=b)
        assert r.status_code == 422, r.text
        [d] = r.json()["detail"]
        assert "pydantic" not in d["msg"].lower()
        return d

    wrong_size = upload(client, np.zeros((H + 2, W), np.uint8))
    d = err(lambda b: b["labels"][0].update(mask=wrong_size))
    assert d["loc"] == ["body", "labels", 0, "mask"] and f"camera is {W}×{H}" in d["msg"]
    grey = np.where(truth[0], 255, 0).astype(np.uint8)
    grey[0, :10] = 77
    not_binary = upload(client, grey)
    d = err(lambda b: b["labels"][0].update(mask=not_binary))
    assert d["loc"] == ["body", "labels", 0, "mask"] and "not binary" in d["msg"]
    empty = upload(client, np.zeros((H, W), np.uint8))
    d = err(lambda b: b.update(labels=[{"time": "2012-06-23T16:00:00", "mask": empty}], holdout=[]))
    assert d["loc"] == ["body", "labels"] and "no label shows any cast shadow" in d["msg"]
    d = err(lambda b: b["labels"][0].update(mask="a" * 64))
    assert d["loc"] == ["body", "labels", 0, "mask"] and "no such asset" in d["msg"]
    d = err(lambda b: b["labels"][1].update(time="2012-06-23T23:00:00"))
    assert d["loc"] == ["body", "labels", 1, "time"] and "below the horizon" in d["msg"]
    d = err(lambda b: b.update(free={"camera.intrinsics.fx_px": [100, 200]}))
    assert d["loc"] == ["body", "free", "camera.intrinsics.fx_px"] and "no such field" in d["msg"]
    d = err(lambda b: b.update(free={"scene.objects[0].height_m": [10, 12]}))
    assert d["loc"] == ["body", "free", "scene.objects[0].height_m"] and "exclude" in d["msg"]
    d = err(lambda b: b.update(max_renders=10**7))
    assert d["loc"] == ["body", "max_renders"] and "max_fit_renders" in d["msg"]
    d = err(lambda b: b.update(holdout=[7]))
    assert d["loc"] == ["body", "holdout", 0], d
    d = err(lambda b: b["labels"][1].update(polygons=[[1, 2, 3]]))
    assert d["loc"] == ["body", "labels", 1, "polygons", 0]
    d = err(lambda b: b["labels"][0].update(polygons=[[1, 2, 3, 4, 5, 6]]))  # a mask and polygons
    assert d["loc"] == ["body", "labels", 0] and "exactly one of mask, polygons and labelme" in d["msg"]
    assert not list((data / "fits").glob("*")) if (data / "fits").exists() else True
