"""The lab form in a real browser, on a real stack.

A real ``redis-server`` on a free port, the API (``python -m shadowgt.cli api``)
and a render worker (``python -m shadowgt.cli worker``) as subprocesses, and
Debian's Chromium (``/usr/bin/chromium``) driven by Playwright. Nothing is
mocked and nothing is skipped: a missing Chromium, redis-server or POV-Ray is
a failure. The rendered jobs are tiny (the cylinder preset cut to 6 frames of
128 x 96 px) so the whole file runs in well under two minutes on two cores.
"""

from __future__ import annotations

import io
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import httpx
import numpy as np
import pytest
import redis
from PIL import Image

ROOT = Path(__file__).resolve().parent.parent
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run"]
EXAMPLES = ROOT / "examples"
PRESETS = ROOT / "service" / "static" / "presets"
STARTUP_TIMEOUT_S = 60
# The first test also waits for the stack and Chromium to start; each renders real jobs and previews.
pytestmark = pytest.mark.timeout(600)
JOB_TIMEOUT_MS = 90_000


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def require_components() -> None:
    """Fail (never skip) when a real component is missing."""
    assert Path(CHROMIUM).is_file(), f"{CHROMIUM} is missing (apt-get install chromium)"
    assert shutil.which("redis-server"), "redis-server is missing (apt-get install redis-server)"
    assert shutil.which("povray"), "POV-Ray is missing (apt-get install povray)"
    import playwright  # noqa: F401  (pip install playwright; never `playwright install`)


class LabStack:
    """redis-server, the API and ``workers`` render workers, each its own process group."""

    def __init__(self, workdir: Path, *, workers: int = 1, env: dict | None = None):
        self.extra_env = dict(env or {})
        self.workdir = Path(workdir)
        self.data_dir = self.workdir / "data"
        self.data_dir.mkdir(parents=True, exist_ok=True)
        self.procs: list[subprocess.Popen] = []
        self.logs: list[Path] = []
        try:
            self._start(workers)
        except BaseException:
            self.close()
            raise

    def _spawn(self, name: str, args: list[str], env: dict | None = None) -> subprocess.Popen:
        log = self.workdir / f"{name}.log"
        self.logs.append(log)
        with open(log, "ab") as out:
            p = subprocess.Popen(args, cwd=ROOT, env=env, stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
        self.procs.append(p)
        return p

    def _start(self, workers: int) -> None:
        rport = free_port()
        self._spawn("redis", [shutil.which("redis-server"), "--port", str(rport), "--bind", "127.0.0.1",
                              "--dir", str(self.workdir), "--save", "", "--appendonly", "no"])
        self.redis_url = f"redis://127.0.0.1:{rport}/0"
        self.redis = redis.Redis.from_url(self.redis_url, socket_connect_timeout=0.5)
        self._wait(lambda: self._ping(), "redis-server")
        env = dict(os.environ, REDIS_URL=self.redis_url, SHADOWGT_DATA_DIR=str(self.data_dir),
                   SHADOWGT_RENDER_PROCESSES="2", PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1")
        env.update(self.extra_env)
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        me = [sys.executable, "-m", "shadowgt.cli"]
        self._spawn("api", me + ["api", "--port", str(self.port)], env)
        for i in range(workers):
            self._spawn(f"worker{i}", me + ["worker"], env)
        self._wait(self._api_up, "the API")
        from rq import Worker

        self._wait(lambda: Worker.count(connection=self.redis) >= workers, "the workers")

    def _ping(self) -> bool:
        try:
            return bool(self.redis.ping())
        except redis.RedisError:
            return False

    def _api_up(self) -> bool:
        try:
            return httpx.get(f"{self.url}/healthz", timeout=2).status_code in (200, 401)
        except httpx.TransportError:
            return False

    def _wait(self, predicate, what: str) -> None:
        deadline = time.monotonic() + STARTUP_TIMEOUT_S
        while not predicate():
            dead = [p for p in self.procs if p.poll() is not None]
            if dead or time.monotonic() > deadline:
                raise AssertionError(f"{what} did not start ({'a process exited' if dead else 'timeout'}):\n{self.log_tail()}")
            time.sleep(0.1)

    def log_tail(self, n: int = 3000) -> str:
        return "\n".join(f"--- {p.name}\n{p.read_text(errors='replace')[-n:]}" for p in self.logs if p.exists())

    def close(self) -> None:
        # Workers first (a warm shutdown lets a running chunk end; it needs Redis), then the API, then Redis.
        for p in reversed(self.procs):
            _stop(p, grace_s=15 if p is not self.procs[0] else 5)


def _stop(p: subprocess.Popen, grace_s: float) -> None:
    """SIGTERM the process group we started, then SIGKILL it after ``grace_s``."""
    if p.poll() is not None:
        return
    try:
        os.killpg(p.pid, signal.SIGTERM)
        p.wait(timeout=grace_s)
    except ProcessLookupError:
        return
    except subprocess.TimeoutExpired:
        try:
            os.killpg(p.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        p.wait(timeout=10)


def launch_browser(playwright):
    return playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)


# ---------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    require_components()
    s = LabStack(tmp_path_factory.mktemp("lab"))
    yield s
    s.close()


@pytest.fixture(scope="module")
def browser():
    require_components()
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = launch_browser(p)
        yield b
        b.close()


@pytest.fixture
def page(browser, stack):
    ctx = browser.new_context(viewport={"width": 1360, "height": 1000}, accept_downloads=True, base_url=stack.url)
    ctx.set_default_timeout(20_000)
    # Playwright's expect() waits 5 s by default, not the context's 20 s: on a loaded 2-core machine a
    # backdrop upload's box took longer and failed a test that passes alone.
    from playwright.sync_api import expect

    expect.set_options(timeout=20_000)
    pg = ctx.new_page()
    errors: list[str] = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    yield pg
    ctx.close()
    assert not errors, f"JavaScript errors on the page: {errors}"


@pytest.fixture
def api(stack):
    with httpx.Client(base_url=stack.url, timeout=30) as c:
        yield c


def open_form(page):
    page.goto("/")
    page.wait_for_selector("body[data-ready='1']")


def load_preset(page, name: str, *, replace_edits: bool = True) -> list[str]:
    """Load a preset; when the form holds edits the page asks first: answer ``replace_edits``. The questions asked."""
    asked: list[str] = []

    def answer(dialog):
        asked.append(dialog.message)
        dialog.accept() if replace_edits else dialog.dismiss()

    page.on("dialog", answer)
    try:
        page.select_option("#preset", name)
        page.click("#load-preset")
        page.wait_for_selector("body[data-preset-pending='0']", state="attached")
    finally:
        page.remove_listener("dialog", answer)
    return asked


def field(page, path: str):
    return page.locator(f"[data-field='{path}']")


def error_for(page, path: str):
    return page.locator(f"[data-error-for='{path}']")


def small_cylinder(page, *, end="2012-06-23T15:05:00", width=128, height=96) -> None:
    """The cylinder preset, cut to a few frames of a small image, through the form fields."""
    load_preset(page, "paper_cylinder")
    field(page, "time.end").fill(end)
    field(page, "camera.width_px").fill(str(width))
    field(page, "camera.height_px").fill(str(height))


def wait_preview(api, status_url: str, timeout_s: float = 60) -> dict:
    deadline = time.monotonic() + timeout_s
    while True:
        s = api.get(status_url).json()
        if s["status"] in ("finished", "failed") or time.monotonic() > deadline:
            return s
        time.sleep(0.1)


# ---------------------------------------------------------------------------- no browser


def test_presets_are_copies_of_the_examples():
    names = sorted(p.name for p in EXAMPLES.glob("*.json"))
    assert names == ["campus.json", "paper_cylinder.json", "paper_tree.json", "urban_block.json"]
    assert sorted(p.name for p in PRESETS.glob("*.json")) == names
    for n in names:
        assert (PRESETS / n).read_bytes() == (EXAMPLES / n).read_bytes(), f"service/static/presets/{n} drifted from examples/{n}"
    # The files a preset's meshes name ship beside it (the lab uploads them when the preset loads).
    for n in names:
        for o in json.loads((EXAMPLES / n).read_text())["scene"]["objects"]:
            if o["type"] == "mesh":
                assert (PRESETS / o["asset"]).read_bytes() == (EXAMPLES / o["asset"]).read_bytes(), o["asset"]


def test_previews_api(stack, api):
    req = json.loads((EXAMPLES / "paper_cylinder.json").read_text())
    # Unknown ids.
    assert api.get("/v1/previews/" + "0" * 32).status_code == 404
    assert api.get("/v1/previews/not-an-id").status_code == 404
    assert api.get("/v1/previews/" + "0" * 32 + "/overlay.png").status_code == 404
    # frame_index must be one of the planned frames (the preset plans 301).
    for bad in (301, -1):
        r = api.post("/v1/previews", json={"request": req, "frame_index": bad})
        assert r.status_code == 422, r.text
        assert [e["loc"] for e in r.json()["detail"]] == [["body", "frame_index"]]
        assert "300" in r.json()["detail"][0]["msg"]
    # The request is validated by the job request model, errors located inside it.
    bad = json.loads(json.dumps(req))
    bad["camera"]["hfov_deg"] = 200
    r = api.post("/v1/previews", json={"request": bad, "frame_index": 0})
    assert r.status_code == 422
    assert r.json()["detail"][0]["loc"] == ["body", "request", "camera", "hfov_deg"]
    bad = json.loads(json.dumps(req))
    bad["time"]["end"] = "2012-06-23T14:00:00"
    r = api.post("/v1/previews", json={"request": bad, "frame_index": 0})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "request", "time", "end"]
    # A real preview: small (aspect kept, at most 512 px a side), images on, on the fast queue.
    req["camera"].update(width_px=1024, height_px=768)
    req["output"]["images"] = False
    r = api.post("/v1/previews", json={"request": req, "frame_index": 120})
    assert r.status_code == 202, r.text
    body = r.json()
    assert body["status_url"] == f"/v1/previews/{body['id']}"
    assert stack.redis.ttl(f"shadowgt:preview:{body['id']}") > 3600
    assert (stack.data_dir / "previews" / body["id"] / "request.json").is_file()
    s = wait_preview(api, body["status_url"])
    assert s["status"] == "finished", s
    assert (s["width_px"], s["height_px"]) == (512, 384)
    assert s["frame"]["index"] == 120 and s["frame"]["time_local"] == "2012-06-23T17:00:00-05:00"
    assert s["frame"]["shadow_pixels"] > 0 and s["render_s"] > 0
    imgs = {}
    for name in ("image", "mask", "overlay"):
        f = api.get(s[f"{name}_url"])
        assert f.status_code == 200 and f.headers["content-type"] == "image/png"
        imgs[name] = np.asarray(Image.open(io.BytesIO(f.content)).convert("RGB")).astype(int)
        assert imgs[name].shape == (384, 512, 3)
    shadow = imgs["mask"][..., 0] > 127
    assert shadow.sum() == s["frame"]["shadow_pixels"]
    # The overlay is the image, tinted red exactly where the mask says cast shadow.
    assert (imgs["overlay"][~shadow] == imgs["image"][~shadow]).all()
    tinted = imgs["overlay"][shadow]
    assert (tinted[:, 0] > tinted[:, 1] + 40).all()
    assert api.get(f"/v1/previews/{body['id']}/nope.png").status_code == 404


def test_page_timezones_and_rates(stack, api):
    for path in ("/", "/jobs/" + "0" * 32):
        r = api.get(path)
        assert r.status_code == 200 and "text/html" in r.headers["content-type"] and "/static/app.js" in r.text
    for path in ("/static/app.js", "/static/style.css", "/static/presets/paper_tree.json"):
        assert api.get(path).status_code == 200, path
    zones = api.get("/v1/timezones").json()
    assert zones == sorted(zones) and "America/Mexico_City" in zones and "UTC" in zones
    rates = api.get("/v1/estimate-rates").json()
    assert rates["workers"] >= 1 and rates["s_per_megapixel"] > 0


# ---------------------------------------------------------------------------- in the browser


def test_bad_fields_show_their_errors(page):
    from playwright.sync_api import expect

    open_form(page)
    small_cylinder(page)
    # A value the API rejects: the message sits in the field's own slot, beside the input.
    field(page, "camera.hfov_deg").fill("200")
    page.click("#submit-btn")
    expect(error_for(page, "camera.hfov_deg")).to_contain_text("less than 180")
    box = page.locator(".field", has=page.locator("[data-field='camera.hfov_deg']"))
    expect(box).to_have_class(re.compile(r"\binvalid\b"))
    expect(box.locator("[data-error-for='camera.hfov_deg']")).to_be_visible()
    assert "/jobs/" not in page.url
    # Editing the field clears its error.
    field(page, "camera.hfov_deg").fill("50")
    expect(error_for(page, "camera.hfov_deg")).to_be_empty()
    # Place and time are checked as they are typed (through POST /v1/sun).
    field(page, "location.timezone").fill("Mars/Olympus_Mons")
    expect(error_for(page, "location.timezone")).to_contain_text("unknown IANA time zone")
    field(page, "location.timezone").fill("America/Mexico_City")
    expect(error_for(page, "location.timezone")).to_be_empty()
    # The objects editor: broken JSON and a bad object show beside it, before anything is sent.
    editor = page.locator("#objects-editor")
    editor.fill('[{"type": "cylinder", "base_m": [0, 0, 0], "radius_m": 0.15, "height_m": 1.0,}]')
    expect(error_for(page, "scene.objects")).to_contain_text("not valid JSON at line 1, column 78")
    editor.fill('[{"type": "cylinder", "base_m": [0, 0], "radius_m": -1, "height_m": 1.0}]')
    expect(error_for(page, "scene.objects")).to_contain_text("object 0 (cylinder): radius_m must be > 0.000001")
    expect(error_for(page, "scene.objects")).to_contain_text("base_m needs at least 3 items")
    # The API's own verdict on an object (a footprint that crosses itself) lands there too.
    editor.fill('[{"type": "prism", "footprint_m": [[0, 0], [1, 1], [1, 0], [0, 1]], "height_m": 3}]')
    expect(page.locator("#objects-status")).to_contain_text("1 object")
    page.click("#submit-btn")
    expect(error_for(page, "scene.objects")).to_contain_text("object 0 (prism) footprint_m")
    # A preview of a frame the request does not plan.
    load_preset(page, "paper_cylinder")
    field(page, "time.end").fill("2012-06-23T15:05:00")
    expect(page.locator("#frame-count")).to_have_text("6")
    page.evaluate("document.querySelector('#preview-index').value = 42")
    page.click("#preview-btn")
    expect(error_for(page, "frame_index")).to_contain_text("from 0 to 5")


def test_compose_preview_submit_follow_download(page, stack, api, tmp_path):
    from playwright.sync_api import expect

    open_form(page)
    # Presets fill the whole form.
    load_preset(page, "paper_tree")
    expect(field(page, "camera.hfov_deg")).to_have_value("55")
    expect(field(page, "output.mask_method")).to_have_value("difference")
    load_preset(page, "paper_cylinder")
    expect(field(page, "location.latitude_deg")).to_have_value("20.57")
    expect(field(page, "location.timezone")).to_have_value("America/Mexico_City")
    expect(field(page, "camera.hfov_deg")).to_have_value("50")
    expect(field(page, "output.mask_method")).to_have_value("exact")
    expect(page.locator("#objects-editor")).to_have_value(re.compile('"type": "cylinder"'))
    expect(page.locator("#frame-count")).to_have_text("301")
    # The time zone search lists the IANA names.
    assert page.locator("#tz-list option[value='Europe/Madrid']").count() == 1

    small_cylinder(page)
    expect(page.locator("#frame-count")).to_have_text("6")
    expect(page.locator("#estimate")).to_have_text(re.compile(r"^≈ \d"))
    expect(page.locator("#estimate-note")).to_contain_text("an estimate")
    # The sun plot: elevation and azimuth lines through the six frames, the preview frame marked.
    el_path = page.locator("#sun-plot path.el-line").get_attribute("d")
    az_path = page.locator("#sun-plot path.az-line").get_attribute("d")
    assert el_path.count("L") == 5 and az_path.count("L") == 5, (el_path, az_path)
    assert page.locator("#sun-plot line.marker").count() == 1

    # Preview frame 3: the image with the mask over it, right away.
    page.fill("#preview-index", "3")
    expect(page.locator("#preview-frame-info")).to_contain_text("2012-06-23T15:03:00-05:00")
    page.click("#preview-btn")
    expect(page.locator("#preview-status")).to_contain_text("rendered in", timeout=60_000)
    img = page.locator("#preview-img")
    expect(img).to_be_visible()
    assert "/overlay.png" in img.get_attribute("src")
    page.wait_for_function("document.querySelector('#preview-img').complete && document.querySelector('#preview-img').naturalWidth > 0")
    assert img.evaluate("i => [i.naturalWidth, i.naturalHeight]") == [128, 96]
    expect(page.locator("#preview-meta")).to_contain_text("frame 3")
    expect(page.locator("#estimate-note")).to_contain_text("preview")
    page.check("input[name=preview-view][value=mask]")
    expect(img).to_have_attribute("src", re.compile(r"/mask\.png$"))
    page.check("input[name=preview-view][value=overlay]")

    # Submit, and follow the job page to the end.
    page.click("#submit-btn")
    page.wait_for_url(re.compile(r"/jobs/[0-9a-f]{32}$"))
    job_id = page.url.rsplit("/", 1)[1]
    expect(page.locator("#job-id")).to_have_text(job_id)
    page.wait_for_selector("body[data-job-status='finished']", timeout=JOB_TIMEOUT_MS)
    expect(page.locator("#job-progress")).to_have_attribute("aria-valuenow", "100")
    expect(page.locator("#progress-label")).to_have_text("100%")
    expect(page.locator("#progress-bar")).to_have_attribute("style", re.compile("width: 100%"))
    expect(page.locator("#frames-done")).to_have_text("6")
    expect(page.locator("#frames-failed")).to_have_text("0")
    expect(page.locator("#time-left")).to_have_text("done")
    expect(page.locator("#job-status")).to_have_text("finished")
    expect(page.locator("#cancel-btn")).to_be_hidden()
    assert api.get(f"/v1/jobs/{job_id}").json()["status"] == "finished"

    # Thumbnails of the latest masks over their images; one opens a larger view.
    thumbs = page.locator("#thumbs .thumb")
    expect(thumbs).to_have_count(6)
    page.wait_for_selector("#thumbs .thumb.loaded >> nth=5")
    first = thumbs.nth(0)
    thumb_w = first.locator("canvas").bounding_box()["width"]
    first.click()
    box = page.locator("#lightbox")
    expect(box).to_have_attribute("open", "")
    page.wait_for_function("document.querySelector('#lightbox-canvas').width === 128")
    assert page.locator("#lightbox-canvas").bounding_box()["width"] > 2 * thumb_w
    expect(page.locator("#lightbox-info")).to_contain_text("frame 0")
    page.click("#lightbox-next")
    expect(page.locator("#lightbox-info")).to_contain_text("frame 1")
    # The overlay really is red where the mask is: sample the lightbox canvas.
    red = page.evaluate("""() => { const c = document.querySelector('#lightbox-canvas');
        const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data; let n = 0;
        for (let p = 0; p < d.length; p += 4) if (d[p] > d[p + 1] + 60 && d[p] > d[p + 2] + 60) n++; return n; }""")
    frames = api.get(f"/v1/jobs/{job_id}/frames").json()
    assert red >= frames[1]["shadow_pixels"] > 0
    page.click("#lightbox-close")
    expect(box).not_to_have_attribute("open", "")

    # The slider walks the sequence.
    page.evaluate("s => { s.value = 0; s.dispatchEvent(new Event('input')); }", page.locator("#frame-slider").element_handle())
    expect(page.locator("#frame-info")).to_contain_text("frame 0 · 2012-06-23T15:00:00-05:00")
    expect(page.locator("#frame-slider-label")).to_have_text("frame 0 of 0–5")  # the API's 0-based index everywhere

    # The archive downloads as a zip with masks/, images/, frames.csv.
    with page.expect_download() as dl:
        page.click("#download-link")
    path = tmp_path / "job.zip"
    dl.value.save_as(path)
    with zipfile.ZipFile(path) as z:
        names = set(z.namelist())
        assert {f"masks/{i:06d}.png" for i in range(6)} <= names
        assert {f"images/{i:06d}.png" for i in range(6)} <= names
        assert {"frames.csv", "request.json"} <= names
        assert json.loads(z.read("request.json"))["camera"]["width_px"] == 128

    # The job page can be reloaded (and bookmarked).
    page.reload()
    page.wait_for_selector("body[data-job-status='finished']")
    expect(page.locator("#job-id")).to_have_text(job_id)
    expect(page.locator("#frames-done")).to_have_text("6")
    expect(page.locator("#thumbs .thumb")).to_have_count(6)
    page.goto(f"/?job={job_id}")
    page.wait_for_selector("body[data-job-status='finished']")
    expect(page.locator("#job-id")).to_have_text(job_id)

    # The recent jobs list shows it, finished, and leads back to it.
    page.click("header a:has-text('New job')")
    row = page.locator(f"#recent-jobs tr[data-job-id='{job_id}']")
    expect(row).to_contain_text("finished")
    expect(row).to_contain_text("6 / 6")
    row.locator("a").click()
    page.wait_for_url(f"**/jobs/{job_id}")
    page.wait_for_selector("body[data-job-status='finished']")
    # "New job from this request" fills the form again.
    page.click("#reuse-btn")
    expect(field(page, "time.end")).to_have_value("2012-06-23T15:05:00")
    expect(field(page, "camera.width_px")).to_have_value("128")


def test_cancel_a_longer_job(page, api):
    from playwright.sync_api import expect

    open_form(page)
    small_cylinder(page, end="2012-06-23T20:00:00")  # 301 frames: minutes of work
    expect(page.locator("#frame-count")).to_have_text("301")
    page.click("#submit-btn")
    page.wait_for_url(re.compile(r"/jobs/[0-9a-f]{32}$"))
    job_id = page.url.rsplit("/", 1)[1]
    expect(page.locator("#cancel-btn")).to_be_visible()
    page.once("dialog", lambda d: d.accept())
    with page.expect_request(lambda r: r.method == "DELETE" and r.url.endswith(f"/v1/jobs/{job_id}")):
        page.click("#cancel-btn")
    page.wait_for_selector("body[data-job-status='canceled']")
    expect(page.locator("#job-status")).to_have_text("canceled")
    expect(page.locator("#cancel-btn")).to_be_hidden()
    state = api.get(f"/v1/jobs/{job_id}").json()
    assert state["status"] == "canceled" and state["frames_done"] < state["frames_total"]


def test_with_api_keys_the_page_asks_for_one_and_previews_are_per_key(browser, tmp_path):
    """With SHADOWGT_API_KEYS the page sends the key on every call, images included."""
    from playwright.sync_api import expect

    keyed = LabStack(tmp_path / "keyed", env={"SHADOWGT_API_KEYS": "alpha-key,beta-key"})
    try:
        with httpx.Client(base_url=keyed.url, timeout=30) as c:
            req = json.loads((EXAMPLES / "paper_cylinder.json").read_text())
            req["camera"].update(width_px=128, height_px=96)
            assert c.post("/v1/previews", json={"request": req}).status_code == 401
            assert c.get("/v1/timezones").status_code == 401
            r = c.post("/v1/previews", json={"request": req, "frame_index": 2}, headers={"X-API-Key": "alpha-key"})
            assert r.status_code == 202, r.text
            url = r.json()["status_url"]
            assert c.get(url, headers={"X-API-Key": "beta-key"}).status_code == 404
            assert c.get(url + "/overlay.png", headers={"X-API-Key": "beta-key"}).status_code == 404
            assert c.get(url, headers={"X-API-Key": "alpha-key"}).status_code == 200
        ctx = browser.new_context(base_url=keyed.url)
        page = ctx.new_page()
        errors: list[str] = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto("/")
        expect(page.locator("#key-form")).to_be_visible()
        expect(page.locator("#key-msg")).to_contain_text("needs an API key")
        page.fill("#api-key", "alpha-key")
        # The page's first calls run at once: a 401 that lands after the user typed must
        # leave the typed key alone (CI once submitted an empty key that way).
        assert page.evaluate("api('GET', '/v1/timezones').then((r) => r.status)") == 401
        expect(page.locator("#api-key")).to_have_value("alpha-key")
        with page.expect_navigation():
            page.click("#key-form button")
        page.wait_for_selector("body[data-ready='1']")
        expect(page.locator("#key-form")).to_be_hidden()
        expect(page.locator("#key-toggle")).to_be_visible()  # the service has keys: the link stays
        expect(page.locator("#frame-count")).to_have_text("301")
        field(page, "camera.width_px").fill("128")
        field(page, "camera.height_px").fill("96")
        page.click("#preview-btn")
        expect(page.locator("#preview-status")).to_contain_text("rendered in", timeout=60_000)
        page.wait_for_function("document.querySelector('#preview-img').naturalWidth === 128")
        assert page.locator("#preview-img").get_attribute("src").startswith("blob:")
        ctx.close()
        assert not errors, errors
    finally:
        keyed.close()


def test_preview_scales_calibrated_intrinsics(redis_server, tmp_path):
    """A preview shrinks the picture; a calibrated camera's pixels shrink with it."""
    import json as _json

    from fastapi.testclient import TestClient

    from service.app import create_app
    from shadowgt.settings import Settings

    redis_server.client().flushall()
    c = TestClient(create_app(Settings(REDIS_URL=redis_server.url, SHADOWGT_DATA_DIR=tmp_path / "d")))
    req = _json.loads((ROOT / "examples" / "paper_cylinder.json").read_text())
    req["camera"].pop("hfov_deg")
    req["camera"].update(width_px=1024, height_px=768,
                         intrinsics={"fx_px": 1000.0, "fy_px": 1100.0, "cx_px": 500.0, "cy_px": 400.0})
    r = c.post("/v1/previews", json={"request": req, "frame_index": 0})
    assert r.status_code == 202, r.text
    stored = _json.loads((tmp_path / "d" / "previews" / r.json()["id"] / "request.json").read_text())
    assert stored["camera"]["width_px"] == 512 and stored["camera"]["height_px"] == 384
    assert stored["camera"]["intrinsics"] == {"fx_px": 500.0, "fy_px": 550.0, "cx_px": 250.0, "cy_px": 200.0}


# ---------------------------------------------------------------------------- issue 12: a form that loses nothing

def calibrated_request() -> dict:
    """A request the old form could not express: intrinsics, distortion, rotation_deg and every output option."""
    req = json.loads((EXAMPLES / "paper_cylinder.json").read_text())
    req["location"].update(pressure_pa=81234.5, temperature_c=21.25)
    req["time"].update(end="2012-06-23T15:05:00", daily_window=["10:00", "17:00"], skip_night=True)
    cam = req["camera"]
    for k in ("look_at_m", "up_m", "hfov_deg"):
        cam.pop(k, None)
    cam.update(width_px=128, height_px=96, rotation_deg={"yaw": 33.25, "pitch": -12.5, "roll": 1.75},
               intrinsics={"fx_px": 120.5, "fy_px": 126.25, "cx_px": 65.125, "cy_px": 47.5},
               distortion={"k1": -0.21, "k2": 0.051, "p1": 0.0011, "p2": -0.0009, "k3": 0.002})
    cam["position_m"] = [-1.2, -3.0, 1.6]
    req["output"] = {"mask_method": "exact", "images": True, "antialias": True, "distortion": "apply",
                     "attached_shadow_mask": True, "reuse_tolerance_px": 0.5}
    return req


def export_from_form(page) -> dict:
    from playwright.sync_api import expect

    if not page.locator("#json-io").evaluate("d => d.open"):
        page.click("#json-io summary")
        expect(page.locator("#request-json-status")).to_have_text(re.compile("^the form as a job request"))
    page.click("#export-json")
    return json.loads(page.locator("#request-json").input_value())


def normalised(req: dict) -> dict:
    from shadowgt.request import JobRequest

    return JobRequest.model_validate(req).model_dump(mode="json")


def test_new_job_from_a_calibrated_request_round_trips_every_field(page, api):
    from playwright.sync_api import expect

    req = calibrated_request()
    r = api.post("/v1/jobs", json=req)
    assert r.status_code == 202, r.text
    job_id = r.json()["id"]
    api.delete(f"/v1/jobs/{job_id}")  # its request is what matters here, not its frames
    stored = api.get(f"/v1/jobs/{job_id}").json()["request"]
    page.goto(f"/jobs/{job_id}")
    page.wait_for_selector("body[data-job-status]")
    page.click("#reuse-btn")
    expect(field(page, "camera.intrinsics.fx_px")).to_have_value("120.5")
    expect(field(page, "camera.distortion.k1")).to_have_value("-0.21")
    expect(field(page, "camera.rotation_deg.yaw")).to_have_value("33.25")
    expect(field(page, "output.distortion")).to_have_value("apply")
    expect(field(page, "output.reuse_tolerance_px")).to_have_value("0.5")
    expect(page.locator("input[name=orient-mode][value=rotation]")).to_be_checked()
    expect(page.locator("input[name=lens-mode][value=intrinsics]")).to_be_checked()
    exported = export_from_form(page)
    assert "look_at_m" not in exported["camera"] and "hfov_deg" not in exported["camera"]
    assert normalised(exported) == normalised(stored) == normalised(req)
    # Submitted again from the form, the new job's request is the same request.
    page.click("#submit-btn")
    page.wait_for_url(re.compile(r"/jobs/(?!" + job_id + r")[0-9a-f]{32}$"))
    new_id = page.url.rsplit("/", 1)[1]
    assert normalised(api.get(f"/v1/jobs/{new_id}").json()["request"]) == normalised(req)
    api.delete(f"/v1/jobs/{new_id}")

    # JSON import of a rotation-matrix camera, and export again.
    open_form(page)
    req2 = calibrated_request()
    del req2["camera"]["rotation_deg"]
    req2["camera"]["rotation_matrix"] = [[0.8, -0.6, 0.0], [0.0, 0.0, -1.0], [0.6, 0.8, 0.0]]
    page.click("#json-io summary")
    # Opening the panel exports the form into the box from the details' toggle event, a task that runs
    # after the click returns: wait for it, or it overwrites (or splices into) what is filled next.
    expect(page.locator("#request-json-status")).to_have_text(re.compile("^the form as a job request"))
    page.fill("#request-json", json.dumps(req2))
    page.click("#import-json")
    expect(page.locator("#request-json-status")).to_have_text("the form now holds this request")
    expect(page.locator("input[name=orient-mode][value=matrix]")).to_be_checked()
    assert normalised(export_from_form(page)) == normalised(req2)


def test_draft_survives_a_reload_and_presets_ask_before_replacing_edits(page):
    from playwright.sync_api import expect

    open_form(page)
    field(page, "camera.width_px").fill("333")
    page.locator("#objects-editor").fill('[{"type": "sphere", "center_m": [1, 2, 0.5], "radius_m": 0.25}]')
    page.wait_for_function("(d => d.includes('333') && d.includes('sphere'))(localStorage.getItem('shadowgt.draft') || '')")
    page.reload()
    page.wait_for_selector("body[data-ready='1']")
    expect(field(page, "camera.width_px")).to_have_value("333")
    expect(page.locator("#objects-editor")).to_have_value(re.compile('"type": "sphere"'))
    expect(page.locator("#draft-note")).to_contain_text("restored")
    # A preset asks first; "no" keeps the edits, "yes" replaces them.
    asked = load_preset(page, "paper_tree", replace_edits=False)
    assert asked and "replaces the edits" in asked[0]
    expect(field(page, "camera.width_px")).to_have_value("333")
    assert load_preset(page, "paper_tree", replace_edits=True)
    expect(field(page, "camera.hfov_deg")).to_have_value("55")
    # Right after a preset the form holds no edits: loading another one does not ask.
    assert load_preset(page, "paper_cylinder") == []


def overflow_px(page) -> int:
    return page.evaluate("document.documentElement.scrollWidth - document.documentElement.clientWidth")


def test_390_px_has_no_horizontal_overflow_and_the_panel_stays_on_screen(browser, stack, api):
    r = api.post("/v1/jobs", json={**calibrated_request(), "output": {"mask_method": "exact", "images": True}})
    job_id = r.json()["id"]
    narrow = browser.new_context(viewport={"width": 390, "height": 844}, base_url=stack.url)
    try:
        pg = narrow.new_page()
        pg.goto("/")
        pg.wait_for_selector("body[data-ready='1']")
        assert overflow_px(pg) <= 0, "the form is wider than the phone"
        pg.goto(f"/jobs/{job_id}")
        pg.wait_for_selector("body[data-job-status]")
        pg.wait_for_selector(f"#recent-jobs-2 tr[data-job-id='{job_id}']")
        assert overflow_px(pg) <= 0, "the job page is wider than the phone"
    finally:
        narrow.close()
    wide = browser.new_context(viewport={"width": 1280, "height": 900}, base_url=stack.url)
    try:
        pg = wide.new_page()
        pg.goto("/")
        pg.wait_for_selector("body[data-ready='1']")
        # Editing the objects at the bottom of the form, the preview and submit buttons stay in view.
        pg.locator("#fs-output").scroll_into_view_if_needed()
        pg.locator("#objects-editor").click()
        for sel in ("#submit-btn", "#preview-btn"):
            box = pg.locator(sel).bounding_box()
            assert box and 0 <= box["y"] and box["y"] + box["height"] <= 900, (sel, box)
    finally:
        wide.close()


def test_outdated_preview_and_stale_messages_cleared(page):
    from playwright.sync_api import expect

    open_form(page)
    small_cylinder(page)
    page.click("#preview-btn")
    expect(page.locator("#preview-status")).to_contain_text("rendered in", timeout=60_000)
    expect(page.locator("#preview-outdated")).to_be_hidden()
    page.locator("[data-field='camera.position_m'] input").first.fill("2.5")
    expect(page.locator("#preview-outdated")).to_be_visible()
    expect(page.locator("#preview-outdated")).to_contain_text("outdated")
    page.locator("[data-field='camera.position_m'] input").first.fill("2")
    expect(page.locator("#preview-outdated")).to_be_hidden()  # back to what was rendered
    # "not submitted: N problems" goes once the fields change.
    field(page, "camera.hfov_deg").fill("200")
    page.click("#submit-btn")
    expect(page.locator("#submit-status")).to_contain_text("not submitted")
    field(page, "camera.hfov_deg").fill("50")
    expect(page.locator("#submit-status")).to_be_empty()


CONTRAST_JS = """() => {
  const lum = (c) => { const v = c.map((x) => { x /= 255; return x <= 0.03928 ? x / 12.92 : ((x + 0.055) / 1.055) ** 2.4; });
                       return 0.2126 * v[0] + 0.7152 * v[1] + 0.0722 * v[2]; };
  const rgba = (s) => { const m = s.match(/[\\d.]+/g); return m ? m.map(Number) : [0, 0, 0, 0]; };
  const bg = (e) => { for (; e; e = e.parentElement) { const c = rgba(getComputedStyle(e).backgroundColor);
                        if ((c[3] ?? 1) > 0.5) return c; } return [255, 255, 255, 1]; };
  const bad = [];
  const all = [...document.querySelectorAll("body *")];
  for (const e of all) {
    const own = [...e.childNodes].some((n) => n.nodeType === 3 && n.textContent.trim());
    if (!own || !e.getClientRects().length || e.closest("[hidden], option, datalist, dialog:not([open])")) continue;
    const cs = getComputedStyle(e);
    if (cs.visibility === "hidden" || Number(cs.opacity) === 0) continue;
    const svg = e instanceof SVGElement;
    const fg = rgba(svg ? cs.fill : cs.color);
    const b = bg(svg ? e.ownerSVGElement : e);
    const l1 = lum(fg), l2 = lum(b);
    const ratio = (Math.max(l1, l2) + 0.05) / (Math.min(l1, l2) + 0.05);
    if (ratio < 4.5) bad.push(`${e.tagName}.${e.className?.baseVal ?? e.className} "${e.textContent.trim().slice(0, 30)}" ${ratio.toFixed(2)}`);
  }
  return bad;
}"""


def test_accessibility_live_status_described_errors_and_contrast(page):
    open_form(page)
    small_cylinder(page)
    for sel in ("#preview-status", "#submit-status", "#frame-count-note", "#tz-warning"):
        live = page.locator(sel).evaluate("e => e.closest('[aria-live]')?.getAttribute('aria-live')")
        assert live == "polite", sel
    # Each input names its error slot; an API error lands in the slot it names.
    inp = field(page, "camera.hfov_deg")
    slot_id = error_for(page, "camera.hfov_deg").get_attribute("id")
    assert slot_id and slot_id in inp.get_attribute("aria-describedby").split()
    for vec_input in page.locator("[data-field='camera.position_m'] input").all():
        assert error_for(page, "camera.position_m").get_attribute("id") in vec_input.get_attribute("aria-describedby")
    # Every visible text, the sun plot's axis labels included, at 4.5:1 or better.
    page.wait_for_selector("#sun-plot text.tick")
    assert page.evaluate(CONTRAST_JS) == []
    assert float(page.locator("#sun-plot text.tick").first.evaluate("e => parseFloat(getComputedStyle(e).fontSize)")) >= 12


def test_time_zone_warning_offers_the_zone_of_the_coordinates_and_the_sketch(page):
    from playwright.sync_api import expect

    open_form(page)
    small_cylinder(page)
    expect(page.locator("#tz-warning")).to_be_hidden()
    field(page, "location.latitude_deg").fill("50.8798")
    field(page, "location.longitude_deg").fill("4.7005")
    expect(page.locator("#tz-warning")).to_be_visible()
    expect(page.locator("#tz-warning")).to_contain_text("America/Mexico_City")
    expect(page.locator("#tz-use")).to_have_text("Use Europe/Brussels")
    page.click("#tz-use")
    expect(field(page, "location.timezone")).to_have_value("Europe/Brussels")
    expect(page.locator("#tz-warning")).to_be_hidden()
    # The sketch: camera, field-of-view wedge, one footprint an object, north, and the sun of the preview frame.
    page.locator("#objects-editor").fill(json.dumps([
        {"type": "cylinder", "base_m": [0, 0, 0], "radius_m": 0.15, "height_m": 1.0},
        {"type": "box", "center_m": [1, 1, 0.5], "size_m": [0.5, 0.4, 1.0], "yaw_deg": 30},
        {"type": "prism", "footprint_m": [[-1, 1], [-0.5, 1], [-0.5, 1.5]], "height_m": 2}]))
    sketch = page.locator("#sketch")
    expect(sketch).to_have_attribute("data-objects", "3")
    assert sketch.locator(".sk-camera").count() == 1 and sketch.locator("polygon.sk-fov").count() == 1
    assert sketch.locator(".sk-north").count() == 1
    page.wait_for_function("document.querySelector('#sketch').dataset.sun !== undefined")
    rows = page.evaluate("state.sunRows")
    i = int(page.locator("#preview-index").input_value())
    assert abs(float(sketch.get_attribute("data-sun")) - rows[i]["sun_azimuth_scene_deg"]) < 1e-3


def test_docs_and_redoc_load_without_the_internet(page, stack):
    outside: list[str] = []

    def only_local(route):
        if route.request.url.startswith(stack.url) or route.request.url.startswith(("data:", "blob:")):
            route.continue_()
        else:
            outside.append(route.request.url)
            route.abort()

    page.route("**/*", only_local)
    page.goto("/docs")
    page.wait_for_selector(".swagger-ui .info .title", timeout=30_000)
    assert "shadowgt" in page.locator(".swagger-ui .info .title").inner_text()
    page.goto("/redoc")
    page.wait_for_selector("h1:has-text('shadowgt')", timeout=30_000)
    assert outside == [], outside


def test_backdrop_points_solve_the_pose_and_the_preview_shows_the_real_frame(page, api, tmp_path):
    from playwright.sync_api import expect

    from shadowgt.camera import camera_frame
    from shadowgt.request import Camera

    open_form(page)
    small_cylinder(page)
    cam = {"position_m": [2.0, -3.0, 1.6], "look_at_m": [0.0, 0.0, 0.3], "hfov_deg": 50, "width_px": 128, "height_px": 96}
    frame = camera_frame(Camera(**cam))
    world = np.array([[0, 0, 0], [0.6, 0.3, 0], [-0.5, 0.4, 0], [0.2, -0.8, 0], [0, 0, 1.0], [0.4, 0.5, 0.6], [-0.3, -0.2, 0.4]])
    u, v, depth = frame.project(world)
    assert (depth > 0).all() and ((0 < u) & (u < 128) & (0 < v) & (v < 96)).all()
    backdrop = tmp_path / "frame.png"
    Image.fromarray(np.random.default_rng(4).integers(0, 256, (96, 128, 3), dtype=np.uint8)).save(backdrop)
    page.set_input_files("#backdrop-file", str(backdrop))
    expect(page.locator("#backdrop-box")).to_be_visible()
    expect(page.locator("#backdrop-status")).to_contain_text("128×96")
    img = page.locator("#backdrop-img")
    box = img.bounding_box()
    for k in range(len(world)):  # click near each point, then type exact values
        img.click(position={"x": box["width"] * u[k] / 128, "y": box["height"] * v[k] / 96})
    rows = page.locator("#pose-points tr")
    expect(rows).to_have_count(len(world))
    for k in range(len(world)):
        clicked_u = float(rows.nth(k).locator("input[data-k='u']").input_value())
        assert abs(clicked_u - u[k]) < 1.0  # the click landed where it was made
        for key, val in zip("uvxyz", (u[k], v[k], *world[k])):
            rows.nth(k).locator(f"input[data-k='{key}']").fill(repr(float(val)))
    page.click("#solve-pose")
    expect(page.locator("#pose-status")).to_contain_text("solved")
    assert page.locator("input[name=orient-mode][value=matrix]").is_checked()
    pos = [float(x.input_value()) for x in page.locator("[data-field='camera.position_m'] input").all()]
    assert np.abs(np.array(pos) - cam["position_m"]).max() < 1e-4
    assert all(float(t.split()[0]) < 0.01 for t in rows.locator("td.residual").all_inner_texts())
    # The preview renders with the backdrop and shows the shadows over it.
    page.click("#preview-btn")
    expect(page.locator("#preview-status")).to_contain_text("rendered in", timeout=60_000)
    expect(page.locator("#preview-img")).to_have_attribute("src", re.compile(r"/backdrop-overlay\.png$"))
    page.wait_for_function("document.querySelector('#preview-img').naturalWidth === 128")
    # A backdrop of another size is refused beside the backdrop field.
    field(page, "camera.width_px").fill("130")
    page.click("#preview-btn")
    expect(error_for(page, "backdrop")).to_contain_text("128×96")


GUIDE_LINKS = {  # the anchor in /guide/lab/ -> where the page puts its link
    "location": "#fs-location legend", "time": "#fs-time legend", "camera": "#fs-camera legend",
    "footage": "#fs-footage legend", "pose-points": "#backdrop-box", "scene": "#fs-scene legend",
    "output": "#fs-output legend", "preview": ".preview h3", "job-page": "#job-view .job-head h1",
    "api-key": "#key-form", "fit": "#fit-card h2",
}


def test_the_modules_load_cleanly_and_each_section_links_its_guide(page, stack):
    """Every ES module under service/static/js/ loads, as JavaScript, from the API alone and with no
    console error; each section's "?" opens its part of the user guide (/guide/lab/#<anchor>) in a new tab."""
    from playwright.sync_api import expect

    console_errors: list[str] = []
    outside: list[str] = []
    scripts: dict[str, str] = {}
    page.on("console", lambda m: console_errors.append(m.text) if m.type == "error" else None)
    page.on("response", lambda r: scripts.__setitem__(r.url, r.headers.get("content-type", ""))
            if r.request.resource_type == "script" else None)

    def only_local(route):
        if route.request.url.startswith(stack.url) or route.request.url.startswith(("data:", "blob:")):
            route.continue_()
        else:
            outside.append(route.request.url)
            route.abort()

    page.route("**/*", only_local)
    open_form(page)
    expect(page.locator("#frame-count")).to_have_text("301")
    static = ROOT / "service" / "static"
    modules = sorted(p.relative_to(static).as_posix() for p in (static / "js").glob("*.js"))
    assert len(modules) > 10
    loaded = {url.removeprefix(f"{stack.url}/static/"): ctype for url, ctype in scripts.items()}
    assert sorted(loaded) == ["app.js", *modules]
    assert all(c.split(";")[0].strip() in ("text/javascript", "application/javascript") for c in loaded.values()), loaded
    assert outside == [], outside
    assert console_errors == [], console_errors
    assert page.locator("a[href^='/guide/']").count() == len(GUIDE_LINKS)
    for anchor, where in GUIDE_LINKS.items():
        link = page.locator(f"{where} a.guide-link")
        expect(link).to_have_count(1)
        assert link.get_attribute("href") == f"/guide/lab/#{anchor}", where
        assert link.get_attribute("target") == "_blank" and "noopener" in link.get_attribute("rel").split(), where


# ---------------------------------------------------------------------------- round 3 (issue 25)

AXE_JS = ROOT / "tests" / "vendor" / "axe-core" / "axe.min.js"  # axe-core 4.10.3 (npm), MPL-2.0: shipped, offline
# What pydantic (or OpenCV) says and a person should never read.
INTERNALS = re.compile(r"function-|validation|TimeRange|model_type|Value error,|dictionary or instance|json-or-python|"
                       r"Input tag|discriminator|cv2|OpenCV|\(-215|\w\[\w+\(\)")


def axe_violations(page) -> list[str]:
    page.add_script_tag(path=str(AXE_JS))
    found = page.evaluate("async () => (await axe.run(document, {resultTypes: ['violations']})).violations"
                          ".map((v) => `${v.id}: ${v.nodes.map((n) => n.target.join(' ')).join(', ')}`)")
    return found


def backdrop_png(tmp_path, w=128, h=96, seed=4) -> Path:
    p = tmp_path / f"frame{w}x{h}.png"
    Image.fromarray(np.random.default_rng(seed).integers(0, 256, (h, w, 3), dtype=np.uint8)).save(p)
    return p


def wait_summary_fresh(page):
    page.wait_for_selector("body[data-summary='fresh']", state="attached", timeout=60_000)


def visible_text(page) -> str:
    """Every message the page shows about the request: the error slots, the warnings, the status lines."""
    return page.evaluate("""() => [...document.querySelectorAll('[data-error-for], .warn, .status-line, .error-box, #frame-count-note')]
        .filter((e) => e.getClientRects().length).map((e) => e.innerText).join('\\n')""")


def test_reload_with_broken_json_keeps_every_edit_the_backdrop_and_the_pose_points(page, tmp_path):
    from playwright.sync_api import expect

    open_form(page)
    small_cylinder(page)
    field(page, "time.step_s").fill("77")
    field(page, "camera.hfov_deg").fill("41.5")
    page.set_input_files("#backdrop-file", str(backdrop_png(tmp_path)))
    expect(page.locator("#backdrop-box")).to_be_visible()
    img = page.locator("#backdrop-img")
    box = img.bounding_box()
    img.click(position={"x": box["width"] * 0.25, "y": box["height"] * 0.5})
    img.click(position={"x": box["width"] * 0.75, "y": box["height"] * 0.25})
    page.locator("#pose-points tr").nth(1).locator("input[data-k='x']").fill("1.25")
    broken = '[{"type": "cylinder", "base_m": [0, 0, 0], "radius_m": 0.15, "height_m": 1.0},\n {"type": "box", '
    page.locator("#objects-editor").fill(broken)
    page.wait_for_function("(d => d.includes('1.25') && d.includes('41.5') && d.includes('data:image/jpeg'))"
                           "(localStorage.getItem('shadowgt.draft') || '')")
    page.wait_for_timeout(500)  # the last edit's save (debounced)
    page.reload()
    page.wait_for_selector("body[data-ready='1']")
    expect(page.locator("#draft-note")).to_contain_text("restored")
    expect(page.locator("#objects-editor")).to_have_value(broken)  # as typed, broken
    expect(error_for(page, "scene.objects")).to_contain_text("not valid JSON")
    expect(field(page, "time.step_s")).to_have_value("77")
    expect(field(page, "camera.hfov_deg")).to_have_value("41.5")
    expect(field(page, "camera.width_px")).to_have_value("128")
    expect(field(page, "time.end")).to_have_value("2012-06-23T15:05:00")
    # The backdrop (its asset id for previews, a small copy to see) and the points clicked on it.
    expect(page.locator("#backdrop-box")).to_be_visible()
    expect(page.locator("#backdrop-status")).to_contain_text("128×96")
    page.wait_for_function("document.querySelector('#backdrop-img').naturalWidth > 0")
    rows = page.locator("#pose-points tr")
    expect(rows).to_have_count(2)
    assert abs(float(rows.nth(0).locator("input[data-k='u']").input_value()) - 32) < 1.5
    expect(rows.nth(1).locator("input[data-k='x']")).to_have_value("1.25")
    assert page.locator("#backdrop-marks circle").count() == 2


def test_no_pydantic_wording_in_any_visible_error(page):
    """A sweep of bad inputs, as a person types them: every message beside its field, in plain words."""
    from playwright.sync_api import expect

    open_form(page)
    small_cylinder(page)
    wait_summary_fresh(page)
    # Step cleared: checked while typing (POST /v1/sun, an instant or a range): the range's own field.
    field(page, "time.step_s").fill("")
    expect(error_for(page, "time.step_s")).to_contain_text("Field required")
    expect(error_for(page, "time")).to_be_empty()
    assert not INTERNALS.search(visible_text(page)), visible_text(page)
    field(page, "time.step_s").fill("60")
    field(page, "time.start").fill("yesterday")
    expect(error_for(page, "time.start")).to_contain_text("ISO 8601")
    assert not INTERNALS.search(visible_text(page))
    field(page, "time.start").fill("2012-06-23T15:00:00")
    expect(error_for(page, "time.start")).to_be_empty()
    # Submitted: the terrain's short row, an unknown object type, a blank zone.
    page.fill("#heightfield-editor", '{"origin_m": [0, 0], "cell_m": 1, "elevations_m": [[0, 0], [1]]}')
    page.click("#submit-btn")
    expect(error_for(page, "scene.ground.heightfield")).to_contain_text("elevations_m[1]: should have at least 2 items, not 1")
    assert not INTERNALS.search(visible_text(page)), visible_text(page)
    page.fill("#heightfield-editor", "")
    page.locator("#objects-editor").fill('[{"type": "cylinder", "base_m": [0, 0, 0], "radius_m": 0.1, "height_m": 1}, 7]')
    page.click("#submit-btn")
    expect(error_for(page, "scene.objects")).to_contain_text("object 1")
    assert not INTERNALS.search(visible_text(page)), visible_text(page)
    field(page, "location.timezone").fill("")
    expect(error_for(page, "location.timezone")).not_to_be_empty()
    assert not INTERNALS.search(visible_text(page)), visible_text(page)


SKETCH_AREAS_JS = """() => {
  const svg = document.querySelector('#sketch'), k = Number(svg.dataset.scale);
  const area = (ring) => { let a = 0; for (let i = 0; i < ring.length; i++) { const [x1, y1] = ring[i], [x2, y2] = ring[(i + 1) % ring.length]; a += x1 * y2 - x2 * y1; } return Math.abs(a) / 2; };
  const out = {};
  for (const p of svg.querySelectorAll('path.sk-object')) {
    const rings = p.getAttribute('d').split('Z').filter((s) => s.trim()).map((s) => s.replace('M', '').split('L').map((q) => q.split(',').map(Number)));
    const a = (area(rings[0]) - rings.slice(1).reduce((s, r) => s + area(r), 0)) / (k * k);  // the even-odd rule: holes cut out
    out[p.dataset.index] = (out[p.dataset.index] || 0) + a;
  }
  return out;
}"""


def true_footprint_areas(req: dict) -> dict[str, float]:
    """Each object's footprint area (m²) by an independent route: pyproj (via shadowgt.geo) and shapely
    for the map, scipy's convex hull for the mesh, πr² for the round things."""
    from scipy.spatial import ConvexHull
    from shapely.geometry import Polygon

    from shadowgt.geo import lonlat_to_enu

    loc = req["location"]
    out = {}
    for i, o in enumerate(req["scene"]["objects"]):
        if o["type"] == "buildings":
            total = 0.0
            for f in o["geojson"]["features"]:
                g = f["geometry"]
                for poly in ([g["coordinates"]] if g["type"] == "Polygon" else g["coordinates"]):
                    rings = [lonlat_to_enu(np.array(r)[:, 0], np.array(r)[:, 1], origin_latitude_deg=loc["latitude_deg"],
                                           origin_longitude_deg=loc["longitude_deg"], origin_height_m=loc["elevation_m"])[:, :2]
                             for r in poly]
                    total += Polygon(rings[0], rings[1:]).area
            out[str(i)] = total
        elif o["type"] == "mesh":
            v = np.array([[float(x) for x in line.split()[1:4]] for line in (EXAMPLES / o["asset"]).read_text().splitlines()
                          if line.startswith("v ")])
            out[str(i)] = ConvexHull(v[:, :2] * o.get("scale", 1.0)).volume  # a 2-D hull's "volume" is its area
        elif o["type"] == "tree":
            out[str(i)] = np.pi * max(o["crown_radius_m"], o["trunk_radius_m"]) ** 2
        elif o["type"] in ("cylinder", "cone"):
            out[str(i)] = np.pi * o["radius_m"] ** 2
    return out


def courtyard_centre(req: dict, wall: bool = False) -> list[float]:
    """ENU metres of the middle of the campus library's courtyard (or of its wall, between courtyard and outside)."""
    from shadowgt.geo import lonlat_to_enu

    loc = req["location"]
    outer, court = (np.array(r) for r in req["scene"]["objects"][0]["geojson"]["features"][0]["geometry"]["coordinates"])
    enu = lambda r: lonlat_to_enu(r[:, 0], r[:, 1], origin_latitude_deg=loc["latitude_deg"], origin_longitude_deg=loc["longitude_deg"],
                                  origin_height_m=loc["elevation_m"])[:, :2]
    c, o, k = enu(court).mean(axis=0), enu(outer), enu(court)
    if wall:  # halfway between the outer wall's west edge and the courtyard's
        return [float((o[:, 0].min() + k[:, 0].min()) / 2), float(c[1])]
    return [float(c[0]), float(c[1])]


def test_the_sketch_draws_every_object_at_its_true_footprint(page):
    from playwright.sync_api import expect

    open_form(page)
    load_preset(page, "campus")
    campus = json.loads((EXAMPLES / "campus.json").read_text())
    # 3 map buildings (4 polygons, one with a courtyard), the mesh's hull, 2 trees, a pole.
    expect(page.locator("#sketch")).to_have_attribute("data-objects", "8", timeout=30_000)
    drawn = page.evaluate(SKETCH_AREAS_JS)
    true = true_footprint_areas(campus)
    assert set(drawn) == set(true), (drawn, true)
    for i, a in true.items():
        assert abs(drawn[i] - a) <= 0.01 * a, (i, campus["scene"]["objects"][int(i)]["type"], drawn[i], a)
    # The library's courtyard shows the ground: the even-odd rule cuts it out (a click there hits no building).
    page.locator("#sketch").scroll_into_view_if_needed()
    hit = page.evaluate("""() => {
      const svg = document.querySelector('#sketch'), k = Number(svg.dataset.scale), cx = Number(svg.dataset.cx), cy = Number(svg.dataset.cy), S = Number(svg.dataset.size);
      const r = svg.getBoundingClientRect(), z = r.width / S;
      const at = (x, y) => document.elementFromPoint(r.left + (S / 2 + (x - cx) * k) * z, r.top + (S / 2 - (y - cy) * k) * z);
      return [at(...window.__court).getAttribute('class'), at(...window.__wall).getAttribute('class')];
    }""".replace("window.__court", json.dumps(courtyard_centre(campus))).replace("window.__wall", json.dumps(courtyard_centre(campus, wall=True))))
    assert "sk-buildings" not in (hit[0] or "") and "sk-buildings" in (hit[1] or ""), hit
    # The terrain as contour lines inside its extent.
    sk = page.locator("#sketch")
    assert int(sk.get_attribute("data-contours")) >= 3
    assert page.locator("#sketch path.sk-contour").count() >= 3
    # The field of view reaches the target (the campus camera looks 70 m away).
    inside = page.evaluate("""() => {
      const svg = document.querySelector('#sketch'), k = Number(svg.dataset.scale), cx = Number(svg.dataset.cx), cy = Number(svg.dataset.cy), S = Number(svg.dataset.size);
      const t = [S / 2 + (-8 - cx) * k, S / 2 - (6 - cy) * k];
      const [a, b, c] = svg.querySelector('polygon.sk-fov').getAttribute('points').split(' ').map((q) => q.split(',').map(Number));
      const s = (p, q, r) => (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0]);
      const d1 = s(a, b, t), d2 = s(b, c, t), d3 = s(c, a, t);
      return !((d1 < 0 || d2 < 0 || d3 < 0) && (d1 > 0 || d2 > 0 || d3 > 0));
    }""")
    assert inside, "the target lies outside the field-of-view wedge"


def release(page, held: list) -> None:
    """Let the held requests go on, then stop holding."""
    from playwright.sync_api import Error

    while held:
        try:
            held.pop(0).continue_()
        except Error as e:  # the page navigated or the ask was dropped meanwhile
            assert "already handled" in str(e), e
    page.unroute("**/v1/sun")


def test_submit_waits_while_the_summary_is_stale(page):
    from playwright.sync_api import expect

    open_form(page)
    expect(page.locator("#frame-count")).to_have_text("301")
    expect(page.locator("#submit-btn")).to_be_enabled()
    held = []
    page.route("**/v1/sun", lambda route: held.append(route))
    load_preset(page, "urban_block")  # 17,640 frames: the sun takes seconds to answer
    expect(page.locator("#frame-count")).to_have_text("computing…")
    expect(page.locator("#submit-btn")).to_be_disabled()
    expect(page.locator("#estimate")).to_have_text("computing…")
    page.wait_for_function("document.body.dataset.summary === 'stale'")
    page.wait_for_timeout(700)  # long past the debounce: the ask is held, the summary still waits
    expect(page.locator("#submit-btn")).to_be_disabled()
    release(page, held)
    expect(page.locator("#frame-count")).to_have_text("17,640", timeout=60_000)
    expect(page.locator("#submit-btn")).to_be_enabled()
    # An edit of the place makes it stale again until its own answer.
    held.clear()
    page.route("**/v1/sun", lambda route: held.append(route))
    field(page, "location.latitude_deg").fill("21")
    expect(page.locator("#submit-btn")).to_be_disabled()
    page.wait_for_function("document.body.dataset.summary === 'stale'")
    page.wait_for_timeout(700)
    expect(page.locator("#submit-btn")).to_be_disabled()
    release(page, held)
    expect(page.locator("#submit-btn")).to_be_enabled(timeout=60_000)


def test_pose_points_by_keyboard_drag_blank_rows_sigma_and_warnings(page, api, tmp_path):
    from playwright.sync_api import expect

    from shadowgt.camera import camera_frame
    from shadowgt.request import Camera

    open_form(page)
    small_cylinder(page)
    cam = {"position_m": [2.0, -3.0, 1.6], "look_at_m": [0.0, 0.0, 0.3], "hfov_deg": 50, "width_px": 128, "height_px": 96}
    frame = camera_frame(Camera(**cam))
    world = np.array([[0, 0, 0], [0.6, 0.3, 0], [-0.5, 0.4, 0], [0.2, -0.8, 0], [0, 0, 1.0], [0.4, 0.5, 0.6], [-0.3, -0.2, 0.4]])
    u, v, _ = frame.project(world)
    page.set_input_files("#backdrop-file", str(backdrop_png(tmp_path)))
    expect(page.locator("#backdrop-box")).to_be_visible()
    # Keyboard only: u, v typed, Enter adds the row and moves to its x; Tab walks to y and z.
    sent = []
    page.on("request", lambda r: sent.append(r.url) if "/v1/camera-poses" in r.url else None)
    for k in range(len(world)):
        page.focus("#pose-add-u")
        page.keyboard.type(repr(float(u[k])))
        page.keyboard.press("Tab")
        page.keyboard.type(repr(float(v[k])))
        page.keyboard.press("Enter")
        page.wait_for_function(f"document.activeElement?.closest('tr')?.dataset.index === '{k}'")
        page.keyboard.type(repr(float(world[k][0])))
        page.keyboard.press("Tab")
        page.keyboard.type(repr(float(world[k][1])))
        if k != 3:  # row 3's z is left blank
            page.keyboard.press("Tab")
            page.keyboard.type(repr(float(world[k][2])))
    rows = page.locator("#pose-points tr")
    expect(rows).to_have_count(len(world))
    page.click("#solve-pose")
    expect(error_for(page, "points")).to_contain_text("point 3: z is blank")
    assert sent == [], "a blank row was sent"
    assert rows.nth(3).locator("input[data-k='z']").get_attribute("aria-invalid") == "true"
    rows.nth(3).locator("input[data-k='z']").fill(repr(float(world[3][2])))
    page.click("#solve-pose")
    expect(page.locator("#pose-status")).to_contain_text("solved")
    pos = [float(x.input_value()) for x in page.locator("[data-field='camera.position_m'] input").all()]
    assert np.abs(np.array(pos) - cam["position_m"]).max() < 1e-4
    expect(page.locator("#pose-sigma")).to_contain_text("±(")
    expect(page.locator("#pose-warnings")).to_be_hidden()
    # Drag mark 0 to the middle of the picture: its u, v follow.
    mark = page.locator("#backdrop-marks circle").nth(0)
    mb, sb = mark.bounding_box(), page.locator(".backdrop-stage").bounding_box()
    page.mouse.move(mb["x"] + mb["width"] / 2, mb["y"] + mb["height"] / 2)
    page.mouse.down()
    page.mouse.move(sb["x"] + sb["width"] / 2, sb["y"] + sb["height"] / 2, steps=5)
    page.mouse.up()
    assert abs(float(rows.nth(0).locator("input[data-k='u']").input_value()) - 64) < 1.5
    assert abs(float(rows.nth(0).locator("input[data-k='v']").input_value()) - 48) < 1.5
    expect(rows).to_have_count(len(world))  # a drag is no click: no point added
    # Points nearly on one line: solved, with a warning that says where to add points.
    t = np.linspace(-1, 1, 6)
    line = np.stack([t, 0.5 * t, 0.002 * np.sin(7 * t)], 1)
    lu, lv, _ = frame.project(line)
    while rows.count():
        rows.nth(0).locator("button").click()
    for k in range(len(line)):
        page.fill("#pose-add-u", repr(float(lu[k])))
        page.fill("#pose-add-v", repr(float(lv[k])))
        page.click("#pose-add")
        for key, val in zip("xyz", line[k]):
            rows.nth(k).locator(f"input[data-k='{key}']").fill(repr(float(val)))
    page.click("#solve-pose")
    expect(page.locator("#pose-warnings")).to_be_visible()
    expect(page.locator("#pose-warnings")).to_contain_text("almost on one line")
    expect(page.locator("#pose-warnings")).to_contain_text("Add points away from the line, e.g. near (")
    assert not INTERNALS.search(visible_text(page))


def test_zone_at_the_coordinates_is_offered_when_blank_or_misspelt(page):
    from playwright.sync_api import expect

    open_form(page)
    small_cylinder(page)
    for typed in ("", "America/Mexico_Cty"):
        field(page, "location.timezone").fill(typed)
        expect(page.locator("#tz-use")).to_have_text("Use America/Mexico_City")
        expect(page.locator("#tz-warning")).to_be_visible()
    page.click("#tz-use")
    expect(field(page, "location.timezone")).to_have_value("America/Mexico_City")
    expect(page.locator("#tz-warning")).to_be_hidden()
    expect(error_for(page, "location.timezone")).to_be_empty()


def test_backdrop_note_follows_the_camera_and_offers_the_photos_size(page, tmp_path):
    from playwright.sync_api import expect

    open_form(page)
    small_cylinder(page, width=512, height=384)
    page.set_input_files("#backdrop-file", str(backdrop_png(tmp_path)))
    expect(page.locator("#backdrop-status")).to_contain_text("the camera is 512×384 px")
    page.click("#preview-btn")
    expect(error_for(page, "backdrop")).to_contain_text("128×96")
    expect(page.locator("#backdrop-use-size")).to_have_text("Use the photo's size (128×96)")
    page.click("#backdrop-use-size")
    expect(field(page, "camera.width_px")).to_have_value("128")
    expect(field(page, "camera.height_px")).to_have_value("96")
    expect(page.locator("#backdrop-status")).not_to_contain_text("the camera is")
    expect(error_for(page, "backdrop")).to_be_empty()
    expect(page.locator("#backdrop-use-size")).to_be_hidden()
    # Typed by hand, the note follows too.
    field(page, "camera.width_px").fill("130")
    expect(page.locator("#backdrop-status")).to_contain_text("the camera is 130×96 px")


def camera_frame_of(req: dict):
    from shadowgt.camera import camera_frame
    from shadowgt.request import JobRequest

    return camera_frame(JobRequest.model_validate(req).camera)


def test_switching_lens_or_orientation_converts_the_values(page):
    from playwright.sync_api import expect

    open_form(page)
    small_cylinder(page)  # hfov 50°, 128×96, a target point
    before = camera_frame_of(export_from_form(page))
    page.check("input[name=lens-mode][value=intrinsics]")
    f = 64 / np.tan(np.radians(25))
    assert abs(float(field(page, "camera.intrinsics.fx_px").input_value()) - f) < 1e-6
    expect(field(page, "camera.intrinsics.cx_px")).to_have_value("64")
    page.check("input[name=lens-mode][value=sensor]")
    assert abs(float(field(page, "camera.focal_length_mm").input_value()) - 18 / np.tan(np.radians(25))) < 1e-6
    page.check("input[name=lens-mode][value=fov]")
    expect(field(page, "camera.hfov_deg")).to_have_value("50")
    for mode in ("rotation", "matrix", "look_at", "matrix", "rotation", "look_at"):
        page.check(f"input[name=orient-mode][value={mode}]")
        req = export_from_form(page)
        assert {"look_at": "look_at_m", "rotation": "rotation_deg", "matrix": "rotation_matrix"}[mode] in req["camera"], req["camera"]
        got = camera_frame_of(req)
        for a in ("forward", "right", "up"):
            assert np.abs(getattr(got, a) - getattr(before, a)).max() < 1e-9, (mode, a)
    # The target point came back at its own distance.
    target = [float(x.input_value()) for x in page.locator("[data-field='camera.look_at_m'] input").all()]
    assert np.abs(np.array(target) - [0, 0, 0.3]).max() < 1e-9


def test_small_things_plot_axis_plurals_key_link_matrix_inputs_keyboard_plot(browser, stack):
    from playwright.sync_api import expect

    for w, h in ((1280, 800), (390, 844)):
        ctx = browser.new_context(viewport={"width": w, "height": h}, base_url=stack.url)
        try:
            pg = ctx.new_page()
            open_form(pg)
            expect(pg.locator("#frame-count")).to_have_text("301")
            # The right axis's labels inside the plot, at 12 px or more on the screen.
            ticks = pg.evaluate("""() => { const svg = document.querySelector('#sun-plot'), r = svg.getBoundingClientRect();
                return [...svg.querySelectorAll('text.tick.az')].map((t) => { const b = t.getBoundingClientRect();
                  return [t.textContent, b.right <= r.right + 0.5, b.height]; }); }""")
            assert len(ticks) == 5 and all(inside for _, inside, _ in ticks), ticks
            assert all(height >= 12 for *_, height in ticks), ticks
            # No API key link where the service has no keys.
            expect(pg.locator("#key-toggle")).to_be_hidden()
            # A solved rotation matrix is read in full.
            pg.check("input[name=orient-mode][value=matrix]")
            pg.evaluate("""() => document.querySelectorAll("[data-field='camera.rotation_matrix'] input")
                .forEach((i, k) => { i.value = (k % 2 ? -0.7071067811865476 : 0.7071067811865475); })""")
            cut = pg.evaluate("""() => [...document.querySelectorAll("[data-field='camera.rotation_matrix'] input")]
                .filter((i) => i.scrollWidth > i.clientWidth).length""")
            assert cut == 0, f"{cut} matrix inputs cut their numbers off at {w} px"
            assert overflow_px(pg) <= 0
        finally:
            ctx.close()
    ctx = browser.new_context(viewport={"width": 1280, "height": 800}, base_url=stack.url)
    try:
        pg = ctx.new_page()
        open_form(pg)
        expect(pg.locator("#frame-count")).to_have_text("301")
        # The sun plot by keyboard: a slider over the frames.
        pg.focus("#sun-plot")
        for _ in range(3):
            pg.keyboard.press("ArrowRight")
        expect(pg.locator("#preview-index")).to_have_value("3")
        expect(pg.locator("#sun-plot")).to_have_attribute("aria-valuenow", "3")
        pg.keyboard.press("End")
        expect(pg.locator("#preview-index")).to_have_value("300")
        pg.keyboard.press("PageDown")
        expect(pg.locator("#preview-index")).to_have_value("270")
        pg.keyboard.press("Home")
        expect(pg.locator("#preview-index")).to_have_value("0")
        # Plurals.
        pg.locator("#objects-editor").fill(json.dumps(
            [{"type": "box", "center_m": [0, 0, 0.5], "size_m": [1, 1, 1]}] * 2 + [{"type": "sphere", "center_m": [2, 0, 1], "radius_m": 0.5}]
            + [{"type": "buildings", "geojson": {"type": "FeatureCollection", "features": []}}] * 2))
        expect(pg.locator("#objects-status")).to_have_text("✓ 5 objects: 2 boxes, 1 sphere, 2 buildings")
    finally:
        ctx.close()


def test_a_job_shows_signs_of_life_and_a_canceled_empty_job_offers_no_empty_archive(page, api):
    from playwright.sync_api import expect

    req = json.loads((PRESETS / "paper_cylinder.json").read_text())
    req["camera"].update(width_px=256, height_px=192)
    busy = api.post("/v1/jobs", json=req).json()["id"]  # keeps the one worker busy
    waiting = api.post("/v1/jobs", json=req).json()["id"]
    try:
        job = api.get(f"/v1/jobs/{waiting}").json()
        assert job["chunks_total"] >= 1 and job["chunk_frames"] >= 1 and job["chunks_running"] == 0, job
        page.goto(f"/jobs/{waiting}")
        page.wait_for_selector("body[data-job-status]")
        expect(page.locator("#job-activity")).to_contain_text("waiting for a worker")
        expect(page.locator("#job-activity")).to_contain_text("chunks")
        api.delete(f"/v1/jobs/{waiting}")
        page.wait_for_selector("body[data-job-status='canceled']")
        expect(page.locator("#frames-done")).to_have_text("0")
        expect(page.locator("#download-link")).to_be_hidden()
        expect(page.locator("#no-frames")).to_contain_text("nothing to download")
        expect(page.locator("#reuse-btn")).to_have_class(re.compile(r"\bprimary\b"))
        expect(page.locator("#job-activity")).to_be_empty()
        # The busy one: rendering its first batch, the chunks counted, the first frames' time said.
        page.goto(f"/jobs/{busy}")
        page.wait_for_function("document.querySelector('#job-activity').textContent.includes('rendering') || "
                               "Number(document.querySelector('#frames-done').textContent) > 0", timeout=60_000)
        if page.locator("#frames-done").inner_text() == "0":
            expect(page.locator("#job-activity")).to_contain_text("first")
        assert api.get(f"/v1/jobs/{busy}").json()["started_at"]
    finally:
        api.delete(f"/v1/jobs/{busy}")
        api.delete(f"/v1/jobs/{waiting}")


def test_axe_finds_no_violations_on_the_form_and_the_job_page(browser, stack, api, tmp_path):
    req = json.loads((PRESETS / "paper_cylinder.json").read_text())
    req["time"]["end"] = "2012-06-23T15:02:00"
    req["camera"].update(width_px=64, height_px=48)
    job_id = api.post("/v1/jobs", json=req).json()["id"]
    for w, h in ((1280, 800), (390, 844)):
        ctx = browser.new_context(viewport={"width": w, "height": h}, base_url=stack.url)
        try:
            pg = ctx.new_page()
            open_form(pg)
            load_preset(pg, "campus")
            pg.set_input_files("#backdrop-file", str(backdrop_png(tmp_path)))
            pg.wait_for_selector("#backdrop-box:not([hidden])")
            pg.locator("#backdrop-img").click()
            field(pg, "camera.hfov_deg").fill("200")
            pg.click("#submit-btn")
            pg.wait_for_selector("[data-error-for='camera.hfov_deg'] .msg")
            assert axe_violations(pg) == [], f"the form at {w} px"
            pg.goto(f"/jobs/{job_id}")
            pg.wait_for_selector("body[data-job-status='finished']", timeout=JOB_TIMEOUT_MS)
            assert axe_violations(pg) == [], f"the job page at {w} px"
        finally:
            ctx.close()


# ---------------------------------------------------------------------------- footage first (issue 21, item 5)


def test_footage_upload_probe_backdrop_time_preview_job_overlays_and_video(page, api, tmp_path):
    """A real H.264 video made with PyAV: dropped on the form it is probed (frames, rate, first instant, size), its
    first frame is the backdrop pose points are clicked on, the camera takes its size and the job its clock in a
    click each; a preview draws the shadows over the very footage frame it renders; the job page scrubs the
    footage, truth and mask side by side and plays overlay.mp4."""
    from playwright.sync_api import expect

    from tests.footage_media import write_video

    video = write_video(tmp_path / "cam.mp4", 4, size=(96, 72), rate=1, creation_time="2012-06-23T20:00:00Z")
    open_form(page)
    small_cylinder(page)
    page.set_input_files("#footage-file", str(video))
    probe = page.locator("#footage-probe")
    expect(probe).to_contain_text("4", timeout=30_000)
    for text in ("cam.mp4 (video)", "1.000 fps", "2012-06-23T20:00:00", "96×72 px", "container"):
        expect(probe).to_contain_text(text)
    expect(page.locator("#backdrop-status")).to_contain_text("96×72")  # its first frame is the backdrop
    page.wait_for_function("document.querySelector('#backdrop-img').naturalWidth === 96")
    assert page.evaluate("state.backdrop.footageFrame") == 0
    page.click("#footage-use-size")
    assert field(page, "camera.width_px").input_value() == "96" and field(page, "camera.height_px").input_value() == "72"
    expect(page.locator("#footage-use-size")).to_be_hidden()
    page.click("#footage-use-time")
    assert page.locator("input[name=time-mode][value=footage]").is_checked()
    footage_id = field(page, "time.footage").input_value()
    assert re.fullmatch(r"[0-9a-f]{32}", footage_id), footage_id
    expect(field(page, "time.step_s")).to_be_hidden()
    field(page, "time.every_s").fill("2")
    wait_summary_fresh(page)
    expect(page.locator("#frame-count")).to_have_text("2")
    expect(page.locator("#footage-every-note")).to_contain_text("4 footage frames")
    expect(page.locator("#footage-every-note")).to_contain_text("one every 2 s takes 2")
    # The sun plot's rows are the footage's own frames at its clock.
    rows = page.evaluate("state.sunRows.map((r) => [r.footage_frame, r.time_utc])")
    assert [r[0] for r in rows] == [0, 2] and rows[1][1].startswith("2012-06-23T20:00:02"), rows
    # A pose point is clicked on the footage's frame.
    img = page.locator("#backdrop-img")
    box = img.bounding_box()
    img.click(position={"x": box["width"] / 2, "y": box["height"] / 2})
    expect(page.locator("#pose-points tr")).to_have_count(1)
    # The preview of frame 1 renders footage frame 2 and draws its shadows over that frame.
    page.fill("#preview-index", "1")
    page.dispatch_event("#preview-index", "input")
    page.click("#preview-btn")
    expect(page.locator("#preview-status")).to_contain_text("rendered in", timeout=60_000)
    assert page.evaluate("[state.backdrop.footage, state.backdrop.footageFrame]") == [footage_id, 2]
    expect(page.locator("#preview-img")).to_have_attribute("src", re.compile(r"/backdrop-overlay\.png$"))
    expect(page.locator("#pose-points tr")).to_have_count(1)  # the same camera: its points stay
    # The job: timed by the footage, its frames' footage and overlays side by side, and the video.
    page.click("#submit-btn")
    page.wait_for_url(re.compile(r"/jobs/[0-9a-f]{32}$"))
    job_id = page.url.rsplit("/", 1)[1]
    sent = api.get(f"/v1/jobs/{job_id}").json()["request"]["time"]
    assert (sent["footage"], sent["every_s"]) == (footage_id, 2) and "step_s" not in sent, sent
    page.wait_for_selector("body[data-job-status='finished']", timeout=JOB_TIMEOUT_MS)
    expect(page.locator("#job-meta")).to_contain_text(f"footage {footage_id[:12]}… one frame every 2 s")
    expect(page.locator("#footage-side")).to_be_visible()
    for mode in ("footage_overlay", "mask", "footage"):
        page.wait_for_function(f"document.querySelector('#side-{mode}').width === 96")
    page.select_option("#view-mode", "footage_overlay")
    page.wait_for_function("document.querySelector('#frame-canvas').width === 96")
    frames = api.get(f"/v1/jobs/{job_id}/frames").json()
    assert [f["footage_frame"] for f in frames] == [0, 2]
    # The footage with the truth on the page is the API's footage-overlay.png of that frame (the slider's: the last).
    page.wait_for_function("document.querySelector('#side-footage_overlay').dataset.index === '1'")
    shown = page.evaluate("""() => { const c = document.querySelector('#side-footage_overlay');
        return Array.from(c.getContext('2d').getImageData(0, 0, c.width, c.height).data); }""")
    served = np.asarray(Image.open(io.BytesIO(api.get(frames[1]["footage_overlay_url"]).content)).convert("RGBA"))
    assert np.abs(np.array(shown, dtype=int).reshape(72, 96, 4) - served.astype(int)).max() <= 2
    link = page.locator("#overlay-video-link")
    expect(link).to_be_visible()
    assert link.get_attribute("href") == f"/v1/jobs/{job_id}/overlay.mp4"
    page.wait_for_function("document.querySelector('#overlay-video').getAttribute('src')", timeout=60_000)
    page.wait_for_function("(v => v.readyState >= 1 && v.videoWidth === 96)(document.querySelector('#overlay-video'))")
    r = api.get(f"/v1/jobs/{job_id}/overlay.mp4")
    assert r.status_code == 200 and r.headers["content-type"] == "video/mp4"
    import av

    with av.open(io.BytesIO(r.content)) as v:
        assert sum(1 for _ in v.decode(video=0)) == 2
# ---------------------------------------------------------------------------- the fit (issue 22)

FIT_OFFSET_S = 137.0  # the camera clock's error the labels carry and the fit is not told


def pick_job_frame(page, i: int) -> None:
    page.locator("#frame-slider").evaluate(f"(s) => {{ s.value = {i}; s.dispatchEvent(new Event('input')); }}")


def click_polygons(page, polygons: list[list[float]], w: int, h: int) -> None:
    """Click each polygon's corners on the fit's canvas (camera pixels → CSS pixels), closing each."""
    # Clicks relative to the canvas where it is at each click (Playwright's position=), not to where it
    # was once: images loading above it moved it under a loaded machine, and a corner opened the lightbox.
    canvas = page.locator("#fit-canvas")
    box = canvas.bounding_box()
    for poly in polygons:
        for x, y in zip(poly[0::2], poly[1::2]):
            canvas.click(position={"x": x * box["width"] / w, "y": y * box["height"] / h})
        page.click("#fit-close-poly")


def test_fit_labels_drawn_and_uploaded_recover_the_clock_and_make_a_new_job(page, api, tmp_path):
    """On a finished job's page: a mask uploaded for one frame and polygons drawn on another (held
    out), the camera clock freed (its bounds filled around its value), the fit followed to its end,
    the fitted offset with its uncertainty, the plot and the before/after overlays shown, and "New
    job from the fitted request" carries the offset into the form. Bad input names the field."""
    from playwright.sync_api import expect

    from tests.fit_scene import H, SCENE, W, polygons_of, render_at

    truth = render_at(SCENE, {"time.clock_offset_s": FIT_OFFSET_S})
    mask_png = tmp_path / "frame3.png"  # the low sun's long shadows: they pin the clock
    Image.fromarray(np.where(truth[3], 255, 0).astype(np.uint8)).save(mask_png)
    job_id = api.post("/v1/jobs", json=SCENE).json()["id"]
    page.goto(f"/jobs/{job_id}")
    page.wait_for_selector("body[data-job-status='finished']", timeout=JOB_TIMEOUT_MS)
    pick_job_frame(page, 3)
    expect(page.locator("#fit-frame")).to_have_text("frame 3")
    page.click("#fit-start")
    expect(page.locator("#fit-error")).to_contain_text("labels: label the cast shadows")
    page.set_input_files("#fit-mask-file", str(mask_png))
    expect(page.locator("#fit-labels tr")).to_have_count(1)
    pick_job_frame(page, 0)
    expect(page.locator("#fit-frame")).to_have_text("frame 0")
    click_polygons(page, polygons_of(truth[0]), W, H)
    page.click("#fit-add-label")
    expect(page.locator("#fit-labels tr")).to_have_count(2)
    expect(page.locator("#fit-labels tr").nth(1)).to_contain_text("4 polygons")
    page.locator("#fit-labels tr").nth(1).locator(".fit-holdout").check()
    # The free parameter's bounds come around its value; bounds that leave it out are the API's 422.
    row = page.locator("#fit-free tr").first
    row.locator(".fit-path").fill("time.clock_offset_s")
    row.locator(".fit-path").dispatch_event("change")
    expect(row.locator(".fit-low")).to_have_value("-600")
    expect(row.locator(".fit-high")).to_have_value("600")
    row.locator(".fit-low").fill("60")
    page.click("#fit-start")
    expect(page.locator("#fit-error")).to_contain_text("free.time.clock_offset_s")
    row.locator(".fit-low").fill("-600")
    page.click("#fit-start")
    page.wait_for_selector("body[data-fit-status='finished']", timeout=240_000)
    fitted = page.locator("#fit-params tr").first.locator(".fit-fitted").inner_text()
    value, unc = (float(x) for x in fitted.split(" ± "))
    assert abs(value - FIT_OFFSET_S) <= 20 and 0 < unc < 120, fitted
    expect(page.locator("#fit-overall tr")).to_have_count(2)  # the fitted and the held-out labels
    # The drawn label, held out, is the truth traced pixel for pixel: the fitted clock renders it back.
    held_iou = page.locator("#fit-overall tr").nth(1).locator("td").nth(1).inner_text()
    assert float(held_iou.split(" → ")[1]) >= 0.95, held_iou
    assert page.locator("#fit-plot").evaluate("(i) => i.complete && i.naturalWidth") == 900
    page.wait_for_selector("#fit-overlays[data-done='1']", timeout=120_000)
    # Each overlay pair: fewer pixels where label and render disagree after the fit than before.
    wrong = page.evaluate("""() => [...document.querySelectorAll('#fit-overlays .fit-pair')].map((f) =>
        [...f.querySelectorAll('canvas')].map((c) => {
          const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data; let n = 0;
          for (let i = 0; i < d.length; i += 4) if (d[i] === 214 || d[i] === 47) n++;
          return n; }))""")
    assert len(wrong) == 2 and all(len(p) == 2 and p[1] < p[0] for p in wrong), wrong
    assert wrong[0][1] <= 0.1 * truth[3].sum(), wrong
    page.click("#fit-apply")
    page.wait_for_selector("#form-view:not([hidden])")
    req = export_from_form(page)
    assert req["time"]["clock_offset_s"] == pytest.approx(value, abs=1e-3)
    assert {k: req["camera"]["rotation_deg"][k] for k in ("yaw", "pitch")} == SCENE["camera"]["rotation_deg"]
    print(f"fit in the lab: {fitted} s, {held_iou} held-out IoU, disagreeing pixels before/after {wrong}")
