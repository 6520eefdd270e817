#!/usr/bin/env python3
"""Screenshot the lab's job page for the guide (docs/lab.md): ``python3 scripts/screenshot_lab.py [OUT.png]``.

Starts the same real stack as ``tests/test_lab_browser.py`` (redis-server, the
API, one worker) in a temporary folder, composes the paper's cylinder in the
form (24 frames, 320 x 240 px), previews a frame, submits it, waits for the
job to finish and saves a full-page screenshot of the job page (default
``docs/lab-job-page.png``), and beside it the form at 1280 x 900 (``lab-form.png``) and the form
and the job page at 390 x 844 (``lab-form-390.png``, ``lab-job-390.png``). Needs Chromium at /usr/bin/chromium, redis-server
and POV-Ray, like the tests.
"""

from __future__ import annotations

import importlib.util
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _lab_test_module():
    spec = importlib.util.spec_from_file_location("lab_browser_tests", ROOT / "tests" / "test_lab_browser.py")
    mod = importlib.util.module_from_spec(spec)
    sys.path.insert(0, str(ROOT))
    spec.loader.exec_module(mod)
    return mod


def main(argv: list[str]) -> int:
    out = Path(argv[1] if len(argv) > 1 else ROOT / "docs" / "lab-job-page.png")
    lab = _lab_test_module()
    lab.require_components()
    from playwright.sync_api import sync_playwright

    with tempfile.TemporaryDirectory(prefix="shadowgt-lab-") as tmp:
        stack = lab.LabStack(Path(tmp))
        try:
            with sync_playwright() as p:
                browser = lab.launch_browser(p)
                page = browser.new_page(viewport={"width": 1280, "height": 900}, base_url=stack.url)
                page.set_default_timeout(30_000)
                lab.open_form(page)
                lab.small_cylinder(page, end="2012-06-23T15:23:00", width=320, height=240)
                page.wait_for_function("document.querySelector('#frame-count').textContent === '24'")
                page.click("#preview-btn")
                page.wait_for_function("document.querySelector('#preview-img').naturalWidth > 0", timeout=60_000)
                out.parent.mkdir(parents=True, exist_ok=True)
                # The form as a 1280 x 900 window shows it (the preview panel beside the fields).
                page.screenshot(path=str(out.with_name("lab-form.png")))
                page.click("#submit-btn")
                page.wait_for_url("**/jobs/*")
                page.wait_for_selector("body[data-job-status='finished']", timeout=180_000)
                page.wait_for_selector("#thumbs .thumb.loaded >> nth=7")
                # Show a frame from the middle of the sequence in the viewer.
                page.evaluate("() => { const s = document.querySelector('#frame-slider'); s.value = 12;"
                              " s.dispatchEvent(new Event('input')); }")
                page.wait_for_timeout(500)
                out.parent.mkdir(parents=True, exist_ok=True)
                page.screenshot(path=str(out), full_page=True)
                job_url = page.url
                # A 390 x 844 phone: the form and the job page, whole.
                phone = browser.new_page(viewport={"width": 390, "height": 844}, base_url=stack.url)
                lab.open_form(phone)
                phone.screenshot(path=str(out.with_name("lab-form-390.png")), full_page=True)
                phone.goto(job_url)
                phone.wait_for_selector("body[data-job-status='finished']")
                phone.wait_for_timeout(500)
                phone.screenshot(path=str(out.with_name("lab-job-390.png")), full_page=True)
                browser.close()
        finally:
            stack.close()
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
