"""The guide: ``mkdocs build --strict`` passes, its generated pages are complete, and the API serves it at ``/guide/``.

The site is built once for the module into a scratch folder, by the same command a
user runs; a missing MkDocs, a broken link, a missing page or anchor, or a
docstring mkdocstrings cannot read fails the build, and so the tests (never a skip).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from service.app import create_app
from shadowgt import JobRequest
from shadowgt.settings import Settings

ROOT = Path(__file__).resolve().parents[1]
BUILD_TIMEOUT_S = 420
"""A strict build takes about 20 s on an idle 2-core machine; the bound is for a loaded one."""
LAB_ANCHORS = ("location", "time", "camera", "scene", "output", "preview", "pose-points", "footage", "job-page",
               "api-key")
"""The lab form links to /guide/lab/#<anchor> for each of its sections."""


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("site")
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    p = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--config-file", str(ROOT / "mkdocs.yml"),
                        "--site-dir", str(out)], cwd=ROOT, env=env, capture_output=True, text=True,
                       timeout=BUILD_TIMEOUT_S)
    assert p.returncode == 0, f"mkdocs build --strict failed:\n{p.stdout[-4000:]}\n{p.stderr[-8000:]}"
    return out


def client(tmp_path: Path, guide_dir: Path, **env) -> TestClient:
    # The guide's routes never touch Redis; the app connects only when a route uses it.
    settings = Settings(REDIS_URL="redis://127.0.0.1:1/0", SHADOWGT_DATA_DIR=str(tmp_path / "data"),
                        SHADOWGT_GUIDE_DIR=str(guide_dir), **env)
    return TestClient(create_app(settings), follow_redirects=False)


def page(site: Path, name: str) -> str:
    return (site / name / "index.html").read_text(encoding="utf-8")


def test_the_guide_builds_strict_with_every_page(site):
    for name in ("getting-started", "lab", "footage", "request", "http-api", "conventions", "BENCHMARKS",
                 "RELIABILITY", "containers", "design", "reference/shadowgt", "reference/sun", "reference/errors"):
        assert (site / name / "index.html").is_file(), name
    assert (site / "img" / "mask-over-frame.png").is_file()


def test_the_lab_page_has_every_anchor_the_form_links_to(site):
    html = page(site, "lab")
    missing = [a for a in LAB_ANCHORS if f'id="{a}"' not in html]
    assert not missing, f"lab.md lacks the anchors {missing}"


def test_the_http_api_page_lists_every_route(site, tmp_path):
    html = page(site, "http-api")
    doc = client(tmp_path, site).app.openapi()
    missing = [f"{m.upper()} {p}" for p, ops in doc["paths"].items() for m in ops
               if f"<code>{m.upper()} {p}</code>" not in html]
    assert not missing, f"routes missing from http-api.md: {missing}"
    for code in ("202", "409", "413", "422"):
        assert f"<td>{code}</td>" in html


def test_the_request_page_has_every_part_and_field(site):
    html = page(site, "request")
    schema = JobRequest.model_json_schema()
    for name, node in schema["$defs"].items():
        if "enum" in node:
            continue
        assert f'id="{name.lower()}"' in html, f"no section for {name}"
        for field in node.get("properties", {}):
            assert f"<code>{field}</code>" in html, f"{name}.{field} missing"


def test_the_reference_is_read_from_the_docstrings(site):
    html = page(site, "reference/shadowgt")
    assert "shadowgt.render" in html and "Parameters" in html and "out_dir" in html
    assert ":func:" not in html and "[1]_" not in html, "reStructuredText left in the rendered docstrings"


def test_nothing_is_fetched_from_the_network(site):
    outside = re.compile(r"<(?:script|link|img|iframe)\b[^>]*\b(?:src|href)=\"(?:https?:)?//", re.I)
    offenders = [str(p.relative_to(site)) for p in site.rglob("*.html") if outside.search(p.read_text(encoding="utf-8"))]
    assert not offenders, f"pages that load from the network: {offenders}"
    css = "\n".join(p.read_text(encoding="utf-8") for p in site.rglob("*.css"))
    assert "fonts.googleapis" not in css and "@import url(http" not in css


def test_the_api_serves_the_guide(site, tmp_path):
    c = client(tmp_path, site)
    r = c.get("/guide/")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    assert "What a job gives you" in r.text
    r = c.get("/guide")
    assert r.status_code in (307, 308) and r.headers["location"].endswith("/guide/")
    r = c.get("/guide/lab")
    assert r.status_code in (307, 308) and r.headers["location"].endswith("/guide/lab/")
    r = c.get("/guide/lab/")
    assert r.status_code == 200
    assert all(f'id="{a}"' in r.text for a in LAB_ANCHORS)
    r = c.get("/guide/img/mask-over-frame.png")
    assert r.status_code == 200 and r.headers["content-type"] == "image/png"
    assert c.head("/guide/").status_code == 200
    assert c.get("/guide/no-such-page/").status_code == 404


def test_the_guide_serves_nothing_outside_its_folder(site, tmp_path):
    (site.parent / "secret.txt").write_text("not for the web")
    c = client(tmp_path, site)
    for path in ("/guide/%2e%2e/secret.txt", "/guide/..%2fsecret.txt", "/guide/%2e%2e%2f%2e%2e%2fetc/passwd",
                 "/guide//etc/passwd", "/guide/lab/%2e%2e/%2e%2e/secret.txt"):
        r = c.get(path)
        assert r.status_code == 404, (path, r.status_code)
        assert "not for the web" not in r.text and "root:" not in r.text


def test_the_guide_is_public_like_the_docs(site, tmp_path):
    c = client(tmp_path, site, SHADOWGT_API_KEYS="k1")
    assert c.get("/docs").status_code == 200
    assert c.get("/guide/").status_code == 200
    assert c.get("/guide/lab/").status_code == 200


def test_an_unbuilt_guide_is_a_404_that_says_how_to_build_it(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    r = client(tmp_path, empty).get("/guide/")
    assert r.status_code == 404
    assert "mkdocs build" in r.json()["detail"] and "SHADOWGT_GUIDE_DIR" in r.json()["detail"]


def test_the_readme_links_resolve_and_keeps_the_two_commands():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert "bash scripts/run-example.sh" in text and "bash scripts/test.sh" in text
    targets = [t.split("#")[0] for t in re.findall(r"\]\(([^)\s]+)\)", text) if not re.match(r"[a-z]+://", t)]
    missing = [t for t in targets if t and not (ROOT / t).exists()]
    assert targets and not missing, f"README links to missing files: {missing}"
