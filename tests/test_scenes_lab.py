"""The lab form with real scenes, in Chromium on a real stack: the campus preset, a mesh upload
that puts its asset id into the editor, the terrain field, and the job rendered by a worker."""

from __future__ import annotations

import hashlib
import json
import re

from playwright.sync_api import expect

from tests.test_lab_browser import (EXAMPLES, JOB_TIMEOUT_MS, api, browser, error_for, field, load_preset,  # noqa: F401
                                    open_form, page, stack)


def test_campus_preset_uploads_its_mesh_previews_and_renders(page, stack, api):  # noqa: F811
    """The campus preset names its mesh by file (as `shadowgt render` takes it): loading it uploads the
    file shipped beside the presets and puts its asset id in, so it previews and submits as loaded."""
    open_form(page)
    load_preset(page, "campus")
    campus = json.loads((EXAMPLES / "campus.json").read_text())
    assert json.loads(page.input_value("#heightfield-editor")) == campus["scene"]["ground"]["heightfield"]
    obj = EXAMPLES / "campus_pavilion.obj"
    asset_id = hashlib.sha256(obj.read_bytes()).hexdigest()
    objects = json.loads(page.input_value("#objects-editor"))
    assert [o.get("asset") for o in objects if o["type"] == "mesh"] == [asset_id]
    expect(page.locator("#asset-status")).to_contain_text("campus_pavilion.obj (from the preset)")
    expect(page.locator("#objects-status")).to_contain_text("✓")
    assert error_for(page, "scene.objects").inner_text() == ""
    faces = sum(line.startswith("f ") for line in obj.read_text().splitlines())
    record = api.get(f"/v1/assets/{asset_id}").json()
    assert record["triangles"] == faces == 64 and len(record["footprint_hull_m"]["z"]) >= 3
    # A few small frames: a preview as loaded, then a job through the worker.
    field(page, "time.end").fill("2012-06-23T09:00:00")
    field(page, "camera.width_px").fill("96")
    field(page, "camera.height_px").fill("72")
    page.click("#preview-btn")
    expect(page.locator("#preview-status")).to_contain_text("rendered in", timeout=90_000)
    page.click("#submit-btn")
    page.wait_for_url(re.compile(r"/jobs/[0-9a-f]{32}$"))
    job_id = page.url.rsplit("/", 1)[1]
    page.wait_for_selector("body[data-job-status='finished']", timeout=JOB_TIMEOUT_MS)
    job = api.get(f"/v1/jobs/{job_id}").json()
    assert job["frames_done"] == 3 and job["frames_failed"] == 0, job
    assert job["request"]["scene"]["ground"]["heightfield"]["cell_m"] == 2.0
    assert sum(r["shadow_pixels"] for r in api.get(f"/v1/jobs/{job_id}/frames").json()) > 100


def test_an_uploaded_mesh_takes_the_place_of_its_file_name(page):  # noqa: F811
    open_form(page)
    page.locator("#objects-editor").fill(json.dumps([{"type": "mesh", "asset": "campus_pavilion.obj", "position_m": [0, 0, 0]}]))
    page.wait_for_function("document.querySelector(\"[data-error-for='scene.objects']\").textContent.includes('upload')")
    obj = EXAMPLES / "campus_pavilion.obj"
    page.set_input_files("#asset-file", str(obj))
    page.wait_for_function("document.querySelector('#asset-status').textContent.startsWith('✓')")
    asset_id = hashlib.sha256(obj.read_bytes()).hexdigest()
    assert page.locator("#asset-status").get_attribute("data-asset-id") == asset_id
    assert [o["asset"] for o in json.loads(page.input_value("#objects-editor"))] == [asset_id]
    assert error_for(page, "scene.objects").inner_text() == ""


def test_a_bad_upload_shows_beside_the_editor(page, tmp_path):  # noqa: F811
    open_form(page)
    bad = tmp_path / "broken.obj"
    bad.write_text("v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n")
    page.set_input_files("#asset-file", str(bad))
    page.wait_for_function("document.querySelector(\"[data-error-for='file']\").textContent.length > 0")
    assert "broken.obj" in error_for(page, "file").inner_text()
