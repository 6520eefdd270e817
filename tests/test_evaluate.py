"""Evaluation of predicted masks: hand-computed numbers on tiny masks, the CLI, and the API on a real job."""

from __future__ import annotations

import base64
import io
import json
import subprocess
import sys
import zipfile

import numpy as np
import pytest
from PIL import Image

from tests.conftest import make_request
from tests.stack import wait_for
from shadowgt.evaluation import Counts, FramePair, confusion, decode_mask, evaluate, precision_recall_plot_png, scores

# Frame A, 2 × 3: TP at (0,0), FN at (0,1), FP at (0,2) and (1,0), TN at (1,1) and (1,2).
TRUTH_A = np.array([[255, 255, 0], [0, 0, 0]], np.uint8)
PRED_A = np.array([[255, 0, 255], [255, 0, 0]], np.uint8)
# Frame B, 2 × 2: no true shadow, one false positive.
TRUTH_B = np.zeros((2, 2), np.uint8)
PRED_B = np.array([[0, 255], [0, 0]], np.uint8)


def png(a: np.ndarray, mode: str | None = None) -> bytes:
    buf = io.BytesIO()
    im = Image.fromarray(a)
    if mode:
        im = im.convert(mode)
    im.save(buf, format="PNG")
    return buf.getvalue()


def test_hand_computed_frame():
    c = confusion(TRUTH_A, PRED_A)
    assert c == Counts(tp=1, fp=2, fn=1, tn=2)
    s = scores(c)
    assert s["precision"] == pytest.approx(1 / 3)
    assert s["recall"] == pytest.approx(1 / 2)
    # F-beta with beta^2 = 0.3: 1.3 * (1/3)(1/2) / (0.3 * 1/3 + 1/2) = 0.21667 / 0.6
    assert s["f_beta"] == pytest.approx(1.3 * (1 / 6) / 0.6) == pytest.approx(0.3611111)
    assert s["iou"] == pytest.approx(0.25)
    assert s["shadow_error"] == pytest.approx(50.0)  # percent: 1 of 2 shadow pixels missed
    assert s["non_shadow_error"] == pytest.approx(50.0)  # 2 of 4 non-shadow pixels marked
    assert s["ber"] == pytest.approx(50.0)
    assert s["accuracy"] == pytest.approx(0.5)


def test_frame_without_true_shadow_has_undefined_recall_and_ber():
    s = scores(confusion(TRUTH_B, PRED_B))
    assert s["precision"] == 0.0 and s["iou"] == 0.0
    assert s["recall"] is None and s["f_beta"] is None and s["ber"] is None and s["shadow_error"] is None
    assert s["non_shadow_error"] == pytest.approx(25.0)
    assert s["accuracy"] == pytest.approx(0.75)
    empty = scores(confusion(TRUTH_B, TRUTH_B))
    assert empty["precision"] is None and empty["iou"] is None and empty["non_shadow_error"] == 0.0
    perfect = scores(confusion(TRUTH_A, TRUTH_A))
    assert perfect["f_beta"] == 1.0 and perfect["ber"] == 0.0 and perfect["iou"] == 1.0
    missed = scores(confusion(TRUTH_A, np.zeros_like(TRUTH_A)))
    assert missed["precision"] is None and missed["recall"] == 0.0 and missed["ber"] == 50.0


def test_threshold_is_127_5_on_both_sides():
    truth = np.array([[128, 127, 255, 0]], np.uint8)
    pred = np.array([[128, 128, 127, 127]], np.uint8)
    # (128,128) TP; (127,128) FP; (255,127) FN; (0,127) TN.
    assert confusion(truth, pred) == Counts(tp=1, fp=1, fn=1, tn=1)


def test_overall_sums_counts_over_the_set():
    pairs = [FramePair("000000.png", 0, lambda: TRUTH_A, lambda size: PRED_A),
             FramePair("000001.png", 1, lambda: TRUTH_B, lambda size: PRED_B)]
    report = evaluate(pairs)
    o = report["overall"]
    assert (o["frames"], o["tp"], o["fp"], o["fn"], o["tn"]) == (2, 1, 3, 1, 5)
    assert o["precision"] == pytest.approx(0.25)
    assert o["recall"] == pytest.approx(0.5)
    assert o["f_beta"] == pytest.approx(1.3 * 0.125 / (0.3 * 0.25 + 0.5))  # 0.282609
    assert o["iou"] == pytest.approx(0.2)
    assert o["shadow_error"] == pytest.approx(50.0)
    assert o["non_shadow_error"] == pytest.approx(37.5)  # 3 of 8 non-shadow pixels marked
    assert o["ber"] == pytest.approx(43.75)
    # Not the mean of the per-frame precisions (1/3 and 0).
    assert o["precision"] != pytest.approx((1 / 3 + 0) / 2)
    assert [f["index"] for f in report["frames"]] == [0, 1]
    assert report["frames"][1]["recall"] is None
    assert report["conventions"]["threshold"] == 127.5 and report["conventions"]["beta_squared"] == 0.3


@pytest.mark.parametrize("mode", ["L", "RGB", "RGBA", "P", "1", "I;16"])
def test_mask_formats_decode_to_the_8_bit_scale(mode):
    a = np.array([[0, 255, 0], [255, 255, 0]], np.uint8)
    if mode == "I;16":
        im = Image.fromarray((a.astype(np.uint16) * 257))
        buf = io.BytesIO()
        im.save(buf, format="PNG")
        data = buf.getvalue()
    else:
        data = png(a, mode)
    out = decode_mask(data, "x.png")
    assert out.shape == (2, 3) and ((out > 127.5) == (a > 127)).all()


def test_size_is_checked_before_decoding():
    from shadowgt.evaluation import EvaluationError

    with pytest.raises(EvaluationError, match=r"000003.png: predicted mask is 3×2 px, the truth is 4×4 px"):
        decode_mask(png(TRUTH_A), "000003.png", (4, 4))
    with pytest.raises(EvaluationError, match="not an image"):
        decode_mask(b"not a png", "000004.png")


def test_plot_is_a_png_with_both_curves():
    frames = [{"index": i, "precision": 0.5 + 0.05 * (i % 5), "recall": 0.9 - 0.03 * i} for i in range(12)]
    frames[4]["recall"] = None  # a gap
    im = Image.open(io.BytesIO(precision_recall_plot_png(frames)))
    assert im.format == "PNG" and im.size == (900, 420)
    rgb = np.asarray(im.convert("RGB")).reshape(-1, 3).astype(int)
    blue = ((np.abs(rgb - [31, 119, 180]).sum(axis=1)) < 30).sum()
    orange = ((np.abs(rgb - [255, 127, 14]).sum(axis=1)) < 30).sum()
    assert blue > 200 and orange > 200
    precision_recall_plot_png([])  # no frames: still a picture
    precision_recall_plot_png([{"index": 3, "precision": None, "recall": None}])


# --- the command line --------------------------------------------------------


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "shadowgt.cli", *args], capture_output=True, text=True, timeout=120)


def write_set(folder, masks: dict[str, np.ndarray]):
    folder.mkdir(parents=True, exist_ok=True)
    for name, a in masks.items():
        (folder / name).write_bytes(png(a))


def test_cli_evaluate_prints_and_writes_the_report(tmp_path):
    # The truth as a shadowgt output folder (masks/ inside), the predictions as a plain folder.
    write_set(tmp_path / "truth" / "masks", {"000000.png": TRUTH_A, "000001.png": TRUTH_B})
    write_set(tmp_path / "pred", {"000000.png": PRED_A, "000001.png": PRED_B})
    out = tmp_path / "report.json"
    plot = tmp_path / "pr.png"
    r = run_cli("evaluate", str(tmp_path / "truth"), str(tmp_path / "pred"), "--json", str(out), "--plot", str(plot))
    assert r.returncode == 0, r.stderr
    assert "BER               43.75 %" in r.stdout and "precision         0.2500" in r.stdout
    report = json.loads(out.read_text())
    assert report["overall"]["ber"] == pytest.approx(43.75)
    assert [f["name"] for f in report["frames"]] == ["000000.png", "000001.png"]
    assert Image.open(plot).format == "PNG"
    # --json - : the report on stdout, the summary on stderr.
    r = run_cli("evaluate", str(tmp_path / "truth"), str(tmp_path / "pred"), "--json", "-")
    assert r.returncode == 0 and json.loads(r.stdout)["overall"]["tp"] == 1 and "BER" in r.stderr


def test_cli_evaluate_hand_labelled_names(tmp_path):
    """Hand-labelled real masks need not use frame numbers: same names are paired."""
    write_set(tmp_path / "truth", {"IMG_0001.png": TRUTH_A})
    write_set(tmp_path / "pred", {"IMG_0001.png": PRED_A})
    r = run_cli("evaluate", str(tmp_path / "truth"), str(tmp_path / "pred"), "--json", "-")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["frames"][0] == {**json.loads(r.stdout)["frames"][0], "name": "IMG_0001.png", "tp": 1}


@pytest.mark.parametrize(
    "pred, words",
    [
        ({"000000.png": PRED_A}, ["000001.png", "no predicted mask"]),
        ({"000000.png": PRED_A, "000001.png": PRED_B, "000002.png": PRED_B}, ["000002.png", "no truth frame"]),
        ({"000000.png": PRED_A, "000001.png": np.zeros((3, 3), np.uint8)}, ["000001.png", "3×3", "2×2"]),
    ],
    ids=["missing", "extra", "size"],
)
def test_cli_evaluate_errors_name_the_frame(tmp_path, pred, words):
    write_set(tmp_path / "truth", {"000000.png": TRUTH_A, "000001.png": TRUTH_B})
    write_set(tmp_path / "pred", pred)
    r = run_cli("evaluate", str(tmp_path / "truth"), str(tmp_path / "pred"))
    assert r.returncode == 2
    assert all(w in r.stderr for w in words), r.stderr


# --- the API, on a real job ------------------------------------------------------


SMALL_JOB = make_request(
    time={"start": "2012-06-23T15:00:00", "end": "2012-06-23T15:20:00", "step_s": 600},
    camera={"position_m": [2.0, -3.0, 1.6], "look_at_m": [0.0, 0.0, 0.3], "hfov_deg": 50, "width_px": 64,
            "height_px": 48},
    output={"mask_method": "exact", "images": False},
)


def zip_of(members: dict[str, bytes]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    return buf.getvalue()


def post_eval(client, job_id, data: bytes):
    return client.post(f"/v1/jobs/{job_id}/evaluate", files={"predictions": ("pred.zip", data, "application/zip")})


def evaluation(client, job_id, data: bytes) -> dict:
    """POST, expect 202 and a status URL, wait for the worker: the evaluation's final state."""
    r = post_eval(client, job_id, data)
    assert r.status_code == 202, r.text
    url = r.json()["status_url"]
    assert url == f"/v1/jobs/{job_id}/evaluations/{r.json()['id']}" == r.headers["location"]
    return wait_for(lambda: (lambda st: st if st["status"] in ("finished", "failed") else None)(client.get(url).json()),
                    120, what="the evaluation")


def report_of(client, job_id, data: bytes) -> dict:
    st = evaluation(client, job_id, data)
    assert st["status"] == "finished", st
    return st["result"]


@pytest.fixture()
def finished_job(stack):
    """A finished 3-frame job, its truth masks, and the stack (its worker stopped)."""
    from tests.stack import stop_process

    client, worker, data, tmp = stack
    job = client.post("/v1/jobs", json=SMALL_JOB).json()
    w = worker()
    wait_for(lambda: client.get(job["status_url"]).json()["status"] == "finished", 120, what="the job")
    stop_process(w)
    frames = client.get(f"{job['status_url']}/frames").json()
    truth = {f["index"]: np.asarray(Image.open(io.BytesIO(client.get(f["mask_url"]).content))) for f in frames}
    return client, worker, job, truth


def test_api_evaluate_a_job(stack):
    client, worker, data, tmp = stack
    job = client.post("/v1/jobs", json=SMALL_JOB).json()
    # Still queued: nothing to evaluate against yet.
    r = post_eval(client, job["id"], zip_of({}))
    assert r.status_code == 409 and "queued" in r.json()["detail"]
    worker()
    wait_for(lambda: client.get(job["status_url"]).json()["status"] == "finished", 120, what="the job")
    frames = client.get(f"{job['status_url']}/frames").json()
    assert len(frames) == 3
    truth = {f["index"]: np.asarray(Image.open(io.BytesIO(client.get(f["mask_url"]).content))) for f in frames}
    assert all(t.any() for t in truth.values())

    # The truth itself: a perfect score. Either naming is accepted, hidden files are skipped.
    perfect = {f"masks/{i:06d}.png": png(t) for i, t in truth.items()}
    perfect[".DS_Store"] = b"junk"
    rep = report_of(client, job["id"], zip_of(perfect))
    assert rep["overall"]["precision"] == 1.0 and rep["overall"]["recall"] == 1.0 and rep["overall"]["ber"] == 0.0
    assert rep["overall"]["frames"] == 3 and [f["index"] for f in rep["frames"]] == [0, 1, 2]
    assert rep["job_id"] == job["id"]
    assert Image.open(io.BytesIO(base64.b64decode(rep["plot_png_base64"]))).format == "PNG"

    # A detector that finds frame 0's shadow only, and marks one false pixel in frame 1's.
    pred = {0: truth[0].copy(), 1: np.zeros_like(truth[1]), 2: np.zeros_like(truth[2])}
    ys, xs = np.nonzero(truth[1] == 0)
    pred[1][ys[0], xs[0]] = 255
    rep = report_of(client, job["id"], zip_of({f"{i:06d}.png": png(p) for i, p in pred.items()}))
    t = {i: int((m > 127).sum()) for i, m in truth.items()}
    n = truth[0].size
    o = rep["overall"]
    assert (o["tp"], o["fp"], o["fn"], o["tn"]) == (t[0], 1, t[1] + t[2], 3 * n - t[0] - t[1] - t[2] - 1)
    assert o["precision"] == pytest.approx(t[0] / (t[0] + 1))
    assert o["recall"] == pytest.approx(t[0] / (t[0] + t[1] + t[2]))
    f0, f1, f2 = rep["frames"]
    assert f0["recall"] == 1.0 and f1["precision"] == 0.0 and f2["precision"] is None and f2["recall"] == 0.0
    assert f1["non_shadow_error"] == pytest.approx(100.0 / (n - t[1]))

    # Clear errors, each naming the frame or the file: at once from the zip's directory (422) ...
    def err(members):
        r = post_eval(client, job["id"], zip_of(members))
        assert r.status_code == 422, r.text
        return r.json()["detail"][0]

    d = err({"000000.png": png(truth[0]), "000002.png": png(truth[2])})
    assert d["loc"] == ["body", "predictions", "000001.png"] and "frame 1" in d["msg"]
    d = err({**{f"{i:06d}.png": png(t) for i, t in truth.items()}, "000003.png": png(truth[0])})
    assert "frame 3" in d["msg"] and "no rendered ground truth" in d["msg"]
    d = err({**{f"{i:06d}.png": png(t) for i, t in truth.items()}, "frame1.png": png(truth[1])})
    assert "frame1.png" in d["msg"] and "masks/000000.png" in d["msg"]
    d = err({"000000.png": png(truth[0]), "masks/000000.png": png(truth[0])})
    assert "twice" in d["msg"]
    r = post_eval(client, job["id"], b"this is not a zip")
    assert r.status_code == 422 and "zip" in r.json()["detail"][0]["msg"]
    assert client.post(f"/v1/jobs/{job['id']}/evaluate").status_code == 422  # no file at all
    assert post_eval(client, "0" * 32, zip_of({})).status_code == 404
    # ... or from the pixels, by the worker: the evaluation fails, naming the frame.
    st = evaluation(client, job["id"], zip_of({**{f"{i:06d}.png": png(t) for i, t in truth.items()},
                                                "000001.png": png(np.zeros((48, 60), np.uint8))}))
    assert st["status"] == "failed" and st["result"] is None
    d = st["errors"][0]
    assert d["loc"][-1] == "000001.png" and "60×48" in d["msg"] and "64×48" in d["msg"]
    assert client.get(f"/v1/jobs/{job['id']}/evaluations/{'0' * 32}").status_code == 404


def test_evaluations_are_queued_and_bounded_per_key(finished_job):
    client, worker, job, truth = finished_job
    members = zip_of({f"{i:06d}.png": png(t) for i, t in truth.items()})
    urls = []
    for _ in range(client.app.state.settings.max_active_evaluations_per_key):
        r = post_eval(client, job["id"], members)
        assert r.status_code == 202, r.text
        urls.append(r.json()["status_url"])
    r = post_eval(client, job["id"], members)
    assert r.status_code == 429, r.text
    assert r.json()["detail"][0]["loc"] == ["settings", "max_active_evaluations_per_key"]
    # No worker runs: the API did not score them itself.
    assert [client.get(u).json()["status"] for u in urls] == ["queued", "queued"]
    worker()
    for u in urls:
        wait_for(lambda: client.get(u).json()["status"] == "finished", 120, what="the evaluation")
        assert client.get(u).json()["result"]["overall"]["iou"] == 1.0
    assert post_eval(client, job["id"], members).status_code == 202


def _cd_entry(b: bytes, name: str) -> int:
    """Offset of ``name``'s central-directory entry (signature PK\\x01\\x02, name at +46)."""
    at = bytes(b).find(b"PK\x01\x02")
    while at >= 0:
        if bytes(b[at + 46: at + 46 + len(name)]) == name.encode():
            return at
        at = bytes(b).find(b"PK\x01\x02", at + 1)
    raise AssertionError(f"no central-directory entry for {name}")


def _patch_method(data: bytes, name: str, method: int) -> bytes:
    """Set a member's compression method in its local header and its central-directory entry."""
    b = bytearray(data)
    with zipfile.ZipFile(io.BytesIO(data)) as zf:
        info = zf.getinfo(name)
    b[info.header_offset + 8: info.header_offset + 10] = method.to_bytes(2, "little")
    cd = _cd_entry(b, name)
    b[cd + 10: cd + 12] = method.to_bytes(2, "little")
    return bytes(b)


def _corrupt_data(data: bytes, name: str, first_byte: int | None = None) -> bytes:
    """Overwrite the middle of a member's compressed data (headers and sizes untouched), or its first byte."""
    b = bytearray(data)
    with zipfile.ZipFile(io.BytesIO(data)) as zf:
        info = zf.getinfo(name)
    start = info.header_offset + 30 + len(name.encode()) + len(info.extra)
    if first_byte is not None:
        b[start] = first_byte
        return bytes(b)
    mid = start + info.compress_size // 3
    b[mid: mid + 16] = b"\xff\x00\xa5\x5a" * 4
    return bytes(b)


def zip_with(members: dict[str, bytes], compression=zipfile.ZIP_STORED) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=compression) as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    return buf.getvalue()


def test_a_corrupt_or_hostile_zip_is_a_422_naming_the_member(finished_job):
    client, worker, job, truth = finished_job
    masks = {f"{i:06d}.png": png(t) for i, t in truth.items()}
    # Bigger, noisier PNGs so the compressed data has a middle to corrupt.
    rng = np.random.default_rng(1)
    noisy = {**masks, "000001.png": png((rng.random((48, 64)) > 0.5).astype(np.uint8) * 255)}
    bomb = {**masks, "000001.png": b"\0" * (20 * 1024 * 1024)}
    cases = {
        "method 7": (_patch_method(zip_with(masks), "000001.png", 7), "000001.png", "compression method 7"),
        # A final block of type 3, which deflate does not have: zlib.error.
        "corrupt deflate": (_corrupt_data(zip_with(noisy, zipfile.ZIP_DEFLATED), "000001.png", 0x07), "000001.png",
                            "corrupt deflate"),
        # Garbage in mid-stream: a CRC mismatch or an error, depending on where it lands.
        "deflate garbage": (_corrupt_data(zip_with(noisy, zipfile.ZIP_DEFLATED), "000001.png"), "000001.png", ""),
        "corrupt LZMA": (_corrupt_data(zip_with(noisy, zipfile.ZIP_LZMA), "000001.png"), "000001.png", "corrupt LZMA"),
        "corrupt bzip2": (_corrupt_data(zip_with(noisy, zipfile.ZIP_BZIP2), "000001.png"), "000001.png", ""),
        "bad CRC": (_corrupt_data(zip_with(noisy), "000001.png"), "000001.png", "CRC"),
        "zip bomb": (zip_with(bomb, zipfile.ZIP_DEFLATED), "000001.png", "zip bomb"),
    }
    for label, (data, member, words) in cases.items():
        r = post_eval(client, job["id"], data)
        assert r.status_code == 422, (label, r.status_code, r.text)
        d = r.json()["detail"][0]
        assert d["loc"] == ["body", "predictions", member] and member in d["msg"] and words in d["msg"], (label, d)
    # Truncated: the central directory (at the end) is gone; the upload is named.
    whole = zip_with(masks, zipfile.ZIP_DEFLATED)
    for cut in (len(whole) // 2, len(whole) - 10):
        r = post_eval(client, job["id"], whole[:cut])
        assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "predictions"], r.text
        assert "truncated" in r.json()["detail"][0]["msg"]
    # A directory that says a member runs past the end of the file.
    b = bytearray(whole)
    with zipfile.ZipFile(io.BytesIO(whole)) as zf:
        info = zf.getinfo("000002.png")
    cd = _cd_entry(b, "000002.png")
    b[cd + 20: cd + 24] = (info.compress_size + 10_000).to_bytes(4, "little")
    r = post_eval(client, job["id"], bytes(b))
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "predictions", "000002.png"], r.text
    # None of them was queued.
    assert not (client.app.state.data_dir.root / "evaluations").exists() or \
        not any((client.app.state.data_dir.root / "evaluations").iterdir())


# --- ignore_penumbra through HTTP ------------------------------------------------------


def _tiny_job(penumbra: bool) -> dict:
    return make_request(time={"start": "2012-06-23T15:00:00", "end": "2012-06-23T15:00:00", "step_s": 60},
                        camera={"position_m": [2.0, -3.0, 1.6], "look_at_m": [0.0, 0.0, 0.3], "hfov_deg": 50,
                                "width_px": 4, "height_px": 4},
                        output={"mask_method": "exact", "images": False, "penumbra": penumbra,
                                **({"penumbra_samples": 8} if penumbra else {})})


def test_api_ignore_penumbra_gives_the_python_api_s_counts(stack, tmp_path):
    """The hand-made 4 × 4 frame as a job's truth: the queued evaluation with ignore_penumbra counts what
    shadowgt.evaluate counts on the job's folder; a job without output.penumbra is a 422 naming the flag."""
    import shadowgt
    from shadowgt.truth.penumbra import penumbra_path
    from shadowgt.store import DataDir, FileKind
    from tests.test_penumbra import PENUMBRA_4X4, PRED_4X4, TRUTH_4X4

    client, worker, data, _ = stack
    job = client.post("/v1/jobs", json=_tiny_job(penumbra=True)).json()
    plain = client.post("/v1/jobs", json=_tiny_job(penumbra=False)).json()
    worker()
    for j in (job, plain):
        wait_for(lambda: client.get(j["status_url"]).json()["status"] == "finished", 120, what="the job")
    # The rendered truth replaced by the hand-made one (same size, same files).
    truth = DataDir(data).job_store(job["id"])
    Image.fromarray(TRUTH_4X4).save(truth.frame_path(FileKind.mask, 0))
    Image.fromarray(PENUMBRA_4X4).save(penumbra_path(truth, 0))
    (tmp_path / "pred").mkdir()
    Image.fromarray(PRED_4X4).save(tmp_path / "pred" / "000000.png")
    python = shadowgt.evaluate(truth.root, tmp_path / "pred", ignore_penumbra=True)
    keys = ("tp", "fp", "fn", "tn", "ignored_pixels")
    assert tuple(python.overall[k] for k in keys) == (3, 1, 0, 9, 3)

    members = zip_of({"000000.png": png(PRED_4X4)})

    def evaluate_http(**form):
        r = client.post(f"/v1/jobs/{job['id']}/evaluate", files={"predictions": ("p.zip", members, "application/zip")},
                        data=form)
        assert r.status_code == 202, r.text
        return wait_for(lambda: (lambda st: st if st["status"] in ("finished", "failed") else None)(
            client.get(r.json()["status_url"]).json()), 120, what="the evaluation")

    rep = evaluate_http(ignore_penumbra="true")["result"]
    assert tuple(rep["overall"][k] for k in keys) == tuple(python.overall[k] for k in keys)
    assert rep["frames"][0]["ignored_pixels"] == int(python.frames.loc["000000.png", "ignored_pixels"]) == 3
    assert rep["overall"]["iou"] == python.overall["iou"] == 0.75
    assert "ignore_penumbra" in rep["conventions"]
    # Without the flag (the default) nothing is left out: the plain counts.
    rep = evaluate_http()["result"]
    assert (rep["overall"]["tp"], rep["overall"]["fp"], rep["overall"]["fn"], rep["overall"]["tn"]) == (3, 3, 1, 9)
    assert rep["overall"]["ignored_pixels"] is None
    assert evaluate_http(ignore_penumbra="false")["result"]["overall"]["fp"] == 3

    def refused(job_id, **form):
        r = client.post(f"/v1/jobs/{job_id}/evaluate", files={"predictions": ("p.zip", members, "application/zip")},
                        data=form)
        assert r.status_code == 422, r.text
        return r.json()["detail"][0]

    d = refused(plain["id"], ignore_penumbra="true")
    assert d["loc"] == ["body", "ignore_penumbra"] and "output.penumbra" in d["msg"]
    assert refused(job["id"], ignore_penumbra="maybe")["loc"] == ["body", "ignore_penumbra"]
    # Known only to the worker: the job asked for a penumbra, but its file is gone. A 4xx-style task error.
    penumbra_path(truth, 0).unlink()
    st = evaluate_http(ignore_penumbra="true")
    assert st["status"] == "failed" and st["result"] is None
    assert st["errors"][0]["loc"] == ["body", "ignore_penumbra"] and "penumbra/000000.png" in st["errors"][0]["msg"]
