"""Shared fixtures: requests, and rendering under known suns."""

from __future__ import annotations

import copy
import shutil

import numpy as np
import pytest

from shadowgt.request import JobRequest
from shadowgt.store import FileKind, FrameStore
from shadowgt.mask import read_mask_png
from shadowgt.pipeline import FrameRenderer, FrameStatus
from shadowgt.plan import FramePlan

BASE_REQUEST = {
    "location": {"latitude_deg": 20.57, "longitude_deg": -100.37, "elevation_m": 1857,
                 "timezone": "America/Mexico_City", "north_reference": "true"},
    "time": {"start": "2012-06-23T15:00:00", "end": "2012-06-23T15:10:00", "step_s": 60},
    "camera": {"position_m": [2.0, -3.0, 1.6], "look_at_m": [0.0, 0.0, 0.3], "hfov_deg": 50,
               "width_px": 128, "height_px": 96},
    "scene": {"ground": {"color": [0.6, 0.6, 0.6]},
              "objects": [{"type": "cylinder", "base_m": [0, 0, 0], "radius_m": 0.15, "height_m": 1.0,
                           "color": [0.9, 0.8, 0.2]}]},
    "output": {"mask_method": "exact", "images": False},
}


LONGEST_FIRST = ("test_schemathesis.py", "test_fit.py", "test_lab_browser.py", "test_calibration.py",
                 "test_packed_masks.py", "test_queue_scale.py", "test_fits_api.py", "test_faults.py", "test_fit_cli.py",
                 "test_service.py", "test_abandoned.py", "test_preview_fairness.py", "test_stack_up.py", "test_cli.py",
                 "test_key_isolation.py", "test_load_script.py", "test_quota.py", "test_instances.py")
"""The test files that take longest (--durations of full runs on two cores, longest first). The test
command runs files on two processes (scripts/test.sh: pytest-xdist, --dist loadfile, in collection
order); starting these first keeps a long one from running alone at the end. Order only: every
file still runs, and each file's tests keep their order."""


def pytest_collection_modifyitems(config, items):
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))


@pytest.fixture(scope="session", autouse=True)
def _povray_present():
    # Rendering tests need the real POV-Ray: fail loudly, never skip.
    assert shutil.which("povray"), "POV-Ray is not installed (apt-get install povray)"


def make_request(**overrides) -> dict:
    """A fresh copy of the base request with top-level sections replaced or updated."""
    req = copy.deepcopy(BASE_REQUEST)
    for key, val in overrides.items():
        if isinstance(val, dict) and isinstance(req.get(key), dict):
            req[key].update(copy.deepcopy(val))
        else:
            req[key] = copy.deepcopy(val)
    return req


@pytest.fixture()
def asset_store(tmp_path, monkeypatch):
    """An asset store in a fresh data dir, which the renderer and workers read too (meshes, textures)."""
    from shadowgt.assets import AssetStore
    from shadowgt.settings import get_settings

    monkeypatch.setenv("SHADOWGT_DATA_DIR", str(tmp_path / "data"))
    get_settings.cache_clear()
    yield AssetStore.in_data_dir(tmp_path / "data")
    get_settings.cache_clear()


def known_sun_plan(suns: list[tuple[float, float]]) -> FramePlan:
    """A FramePlan whose frames have the given (azimuth, elevation) suns, degrees."""
    return FramePlan.for_known_suns(suns)


def render_known_suns(request: dict, suns: list[tuple[float, float]], out_dir, **renderer) -> list[np.ndarray]:
    """Render ``request`` under the given suns (``renderer``: FrameRenderer's options); the cast-shadow
    masks, (H, W) bool each."""
    req = JobRequest.model_validate(request)
    plan = known_sun_plan(suns)
    store = FrameStore(out_dir)
    results = FrameRenderer(req, plan, store, **renderer).render(range(len(plan)))
    assert all(r.status is FrameStatus.done for r in results), [r.error for r in results]
    return [read_mask_png(store.frame_path(FileKind.mask, i)) for i in range(len(plan))]


# --- the real stack: Redis, the API app, worker processes -------------------------------

@pytest.fixture(scope="module")
def redis_server(tmp_path_factory):
    from tests.stack import RedisServer

    server = RedisServer(tmp_path_factory.mktemp("redis"))
    yield server
    server.stop()


@pytest.fixture()
def stack(redis_server, tmp_path):
    """A flushed Redis, a fresh data dir, the API app and a factory for worker processes."""
    from fastapi.testclient import TestClient

    from service.app import create_app
    from shadowgt.settings import Settings
    from tests.stack import stack_env, start_worker, stop_process

    redis_server.client().flushall()
    data = tmp_path / "data"
    settings = Settings(REDIS_URL=redis_server.url, SHADOWGT_DATA_DIR=data)
    client = TestClient(create_app(settings))
    workers = []

    def worker(**env_extra):
        p = start_worker(stack_env(redis_server.url, data, **env_extra), log=tmp_path / "worker.log")
        workers.append(p)
        return p

    yield client, worker, data, tmp_path
    for p in workers:
        stop_process(p)
