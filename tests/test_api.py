"""The public Python API (``import shadowgt``): its surface, and the paper's cylinder through it."""

from __future__ import annotations

import doctest
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from PIL import Image

import shadowgt
from tests.analytic import reference_masks
from tests.conftest import make_request

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
PUBLIC = {
    "JobRequest", "RequestFieldError", "sun_table", "render", "RenderResult", "evaluate", "Evaluation",
    "EvaluationError", "ShadowgtError", "RenderError", "PovrayNotFound", "PovrayFailed", "PovrayTimeout",
    "PovrayOutputInvalid", "SceneRejected", "StorageError", "JobNotFound", "footage_times", "FootageError",
    "fit", "FitResult", "FitError",
}


def test_the_public_surface_is_what_all_names():
    assert set(shadowgt.__all__) == PUBLIC
    for name in shadowgt.__all__:
        assert getattr(shadowgt, name).__doc__, f"shadowgt.{name} has no docstring"
    # The functions are functions, not the submodules of the same stem.
    assert callable(shadowgt.render) and callable(shadowgt.evaluate)
    import shadowgt.evaluation as ev_module

    assert shadowgt.evaluate is not ev_module and callable(shadowgt.evaluate)
    # shadowgt.fit is the fit's package and callable as its function, its modules at hand either way.
    import shadowgt.fit.labels as labels_module

    assert callable(shadowgt.fit) and shadowgt.fit.labels is labels_module and shadowgt.fit.FitResult is shadowgt.FitResult


def test_exception_tree():
    assert issubclass(shadowgt.PovrayTimeout, shadowgt.RenderError)
    assert issubclass(shadowgt.RenderError, shadowgt.ShadowgtError)
    assert issubclass(shadowgt.StorageError, shadowgt.ShadowgtError)


def test_paper_cylinder_through_the_python_api_matches_the_analytic_shadow(tmp_path):
    req = json.loads((EXAMPLES / "paper_cylinder.json").read_text())
    req["time"] = {"start": "2012-06-23T15:00:00", "end": "2012-06-23T18:00:00", "step_s": 3600}
    req["camera"].update(width_px=160, height_px=120)
    request = shadowgt.JobRequest.model_validate(req)

    table = shadowgt.sun_table(request)
    assert isinstance(table, pd.DataFrame) and list(table.index) == [0, 1, 2, 3]
    assert {"time_utc", "sun_azimuth_deg", "sun_apparent_elevation_deg", "magnetic_declination_deg"} <= set(table.columns)

    result = shadowgt.render(request, tmp_path / "out")
    assert isinstance(result, shadowgt.RenderResult) and result.out_dir == tmp_path / "out"
    assert list(result.frames.index) == [0, 1, 2, 3] and (result.frames["status"] == "done").all()
    assert result.failed.empty
    for sub in ("masks", "images", "shadowless"):
        assert sorted(p.name for p in (tmp_path / "out" / sub).iterdir()) == [f"{i:06d}.png" for i in range(4)]
    assert json.loads((tmp_path / "out" / "request.json").read_text()) == request.model_dump(mode="json")
    csv = pd.read_csv(tmp_path / "out" / "frames.csv", index_col="index")
    assert list(csv["shadow_pixels"]) == list(result.frames["shadow_pixels"])

    wrong_total = 0
    for i, row in table.iterrows():
        mask = np.asarray(Image.open(result.mask_path(i))) > 127
        ref, _ = reference_masks(req["camera"], req["scene"]["objects"], row["sun_azimuth_scene_deg"],
                                 row["sun_apparent_elevation_deg"])
        assert ref.sum() > 30
        wrong_total += int((mask != ref).sum())
        assert (mask != ref).sum() <= 3, f"frame {i}: {(mask != ref).sum()} pixels differ from the analytic shadow"
        assert int(result.frames.loc[i, "shadow_pixels"]) == int(mask.sum())

    # Evaluating the truth against itself: perfect scores, as data.
    ev = shadowgt.evaluate(tmp_path / "out", tmp_path / "out")
    assert isinstance(ev, shadowgt.Evaluation)
    assert ev.overall["frames"] == 4 and ev.overall["fp"] == 0 and ev.overall["fn"] == 0
    assert ev.overall["iou"] == 1.0 and list(ev.frames.index) == [f"{i:06d}.png" for i in range(4)]
    assert "IoU" in ev.summary()
    assert ev.as_dict()["frames"][0]["name"] == "000000.png"


def test_render_accepts_a_dict_or_a_file_and_refuses_bad_requests(tmp_path):
    req = make_request(time={"start": "2012-06-23T15:00:00", "end": "2012-06-23T15:00:00", "step_s": 60})
    path = tmp_path / "req.json"
    path.write_text(json.dumps(req))
    a = shadowgt.render(req, tmp_path / "a")
    b = shadowgt.render(path, tmp_path / "b")
    assert (np.asarray(Image.open(a.mask_path(0))) == np.asarray(Image.open(b.mask_path(0)))).all()
    req["camera"]["hfov_deg"] = 200
    with pytest.raises(ValueError, match="hfov_deg"):
        shadowgt.render(req, tmp_path / "c")
    assert not (tmp_path / "c").exists()


def test_evaluate_refuses_missing_frames(tmp_path):
    (tmp_path / "t").mkdir()
    (tmp_path / "p").mkdir()
    Image.fromarray(np.zeros((2, 2), np.uint8)).save(tmp_path / "t" / "000000.png")
    with pytest.raises(shadowgt.EvaluationError, match="000000.png"):
        shadowgt.evaluate(tmp_path / "t", tmp_path / "p")


def test_docstring_examples_run():
    import shadowgt.api

    failures, tried = doctest.testmod(shadowgt.api, verbose=False)
    assert tried > 0 and failures == 0
