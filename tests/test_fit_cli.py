"""``shadowgt fit REQUEST.json LABELS/ --free ...`` (issue 22): labels named by their instant, the fitted
request, result, plot and masks written; bad input exits 2 naming the field."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from shadowgt.fit.labels import encode_label_png
from shadowgt.plan import plan_frames
from shadowgt.request import JobRequest
from tests.fit_scene import SCENE, render_at
from tests.stack import ROOT

pytestmark = pytest.mark.timeout(300)


def shadowgt_cli(*args, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "shadowgt.cli", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd or ROOT, timeout=280)


def test_the_command_fits_a_folder_of_labels(tmp_path):
    (tmp_path / "request.json").write_text(json.dumps(SCENE))
    labels = tmp_path / "labels"
    labels.mkdir()
    masks = render_at(SCENE, {"time.clock_offset_s": 137.0})
    times = plan_frames(JobRequest.model_validate(SCENE)).times_local
    # Times with '-' for ':' (and the offset), and a frame of the request's table by its index.
    (labels / (times[0].isoformat().replace(":", "-") + ".png")).write_bytes(encode_label_png(masks[0]))
    (labels / "000002.png").write_bytes(encode_label_png(masks[2]))
    (labels / "000003.png").write_bytes(encode_label_png(masks[3]))
    out = tmp_path / "fit"
    r = shadowgt_cli("fit", tmp_path / "request.json", labels, "--free", "time.clock_offset_s=±600",
                     "--holdout", "1", "--out", out, "--quiet")
    assert r.returncode == 0, r.stderr
    assert "time.clock_offset_s" in r.stdout and "holdout labels" in r.stdout
    result = json.loads((out / "result.json").read_text())
    [p] = result["parameters"]
    assert (p["low"], p["high"]) == (-600.0, 600.0) and abs(p["fitted"] - 137.0) <= 20
    assert [f["name"] for f in result["frames"]] == ["000002.png", "000003.png",
                                                      times[0].isoformat().replace(":", "-") + ".png"]
    assert [f["holdout"] for f in result["frames"]] == [False, True, False]
    fitted = JobRequest.model_validate(json.loads((out / "request.json").read_text()))
    assert fitted.camera == JobRequest.model_validate(SCENE).camera
    assert Image.open(out / "plot.png").size == (900, 440)
    after = np.asarray(Image.open(out / "after" / "001.png")) > 127
    iou = (after & masks[3]).sum() / (after | masks[3]).sum()
    assert iou == pytest.approx(result["frames"][1]["after"]["iou"]) and iou >= 0.97


def test_bad_input_exits_2_naming_the_field(tmp_path):
    (tmp_path / "request.json").write_text(json.dumps(SCENE))
    labels = tmp_path / "labels"
    labels.mkdir()
    (labels / "2012-06-23T16-00-00.png").write_bytes(encode_label_png(np.ones((10, 10), bool)))
    r = shadowgt_cli("fit", tmp_path / "request.json", labels, "--free", "time.clock_offset_s=-60:60")
    assert r.returncode == 2 and "labels.0.mask" in r.stderr and "96×72" in r.stderr, r.stderr
    r = shadowgt_cli("fit", tmp_path / "request.json", labels, "--free", "camera.rotation_deg.yaw")
    assert r.returncode == 2 and "PATH=LOW:HIGH" in r.stderr, r.stderr
