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
    from shadowgt.models import JobRequest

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
    page.wait_for_function("(localStorage.getItem('shadowgt.draft') || '').includes('333')")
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
    from shadowgt.models import Camera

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
    "api-key": "#key-form",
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
