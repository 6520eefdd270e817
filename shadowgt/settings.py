"""One place for shadowgt's limits, defaults and environment settings.

Module constants are the defaults, named with their units; :class:`Settings`
reads the environment (``REDIS_URL``, ``SHADOWGT_DATA_DIR``, ``SHADOWGT_POVRAY``
and the ``SHADOWGT_*`` limits) once, through pydantic-settings.
"""

from __future__ import annotations

import os
from functools import lru_cache
from pathlib import Path

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

# --- request limits -------------------------------------------------------
MAX_FRAMES_PER_JOB = 100_000
"""Frames a job may plan after the daily window (the paper's urban week is 17,640)."""
MAX_TIME_STEPS = 2_000_000
"""Time steps from start to end before the daily window is applied (bounds planning)."""
MAX_IMAGE_SIDE_PX = 4096
MAX_IMAGE_PIXELS = 4096 * 3072
MAX_OBJECTS_PER_SCENE = 5_000
MAX_PRISM_VERTICES = 256
MAX_SCENE_EXTENT_M = 1.0e6
"""No coordinate may lie further than this from the origin."""
MIN_OBJECT_SIZE_M = 1.0e-6
MAX_BODY_BYTES = 8 * 1024 * 1024
"""Largest request body the API reads."""
MAX_ACTIVE_JOBS_PER_KEY = 20
"""Queued or running jobs one API key (or the open service) may have at once."""

# --- assets (uploaded meshes and images) -----------------------------------
MAX_ASSET_BYTES = 64 * 1024 * 1024
"""Largest uploaded asset file (``POST /v1/assets`` alone may send a body this big)."""
MAX_MESH_TRIANGLES = 2_000_000
"""Largest mesh accepted, in triangles after triangulation."""

# --- camera pose from footage (POST /v1/camera-poses) ----------------------
POSE_MIN_POINTS = 4
"""Fewest 2D–3D points a pose is solved from (SQPnP needs 3; a fourth removes the ambiguity)."""
POSE_MAX_POINTS = 500
"""Most points one pose request may carry (solved in the API's thread pool: milliseconds)."""
POSE_RANSAC_MIN_POINTS = 8
"""From this many points on, RANSAC separates outliers before the fit."""
POSE_RANSAC_THRESHOLD_PX = 3.0
"""RANSAC: a point reprojecting further than this (pixels) is an outlier."""
POSE_RANSAC_ITERATIONS = 500
POSE_MAX_RMS_PX = 10.0
"""A best pose whose RMS reprojection error (over the inliers) is larger fits no camera: refused.
OpenCV keeps every point in front of the camera, so points that only fit behind it end here."""
POSE_COLLINEAR_RATIO = 1e-6
"""Points whose second principal extent is below this share of the first lie on one line."""

# --- footage (POST /v1/jobs/{id}/footage) ----------------------------------
MAX_FOOTAGE_FRAMES = 100_000
"""Frames one footage zip may hold (a job's frame limit)."""
MAX_FOOTAGE_MEMBER_BYTES = 64 * 1024 * 1024
"""Largest uncompressed frame in a footage zip."""
FOOTAGE_TINT_RGB = (255, 40, 40)
"""Colour the cast shadows are tinted with over real footage."""
FOOTAGE_TINT_ALPHA = 0.45
"""How strongly the tint covers a shadowed footage pixel."""
FOOTAGE_OUTLINE_RGB = (255, 255, 0)
"""Colour of the objects' outlines drawn over real footage."""

# --- sun ------------------------------------------------------------------
DEFAULT_TEMPERATURE_C = 12.0
"""Air temperature for the refraction correction when the request gives none."""

# --- rendering ------------------------------------------------------------
POVRAY_TIMEOUT_S = 120.0
"""Wall-clock limit of one POV-Ray process (one batch of frames)."""
POVRAY_FRAME_TIMEOUT_S = 30.0
"""Extra wall-clock allowance per frame in a batch."""
FRAMES_PER_POVRAY_PROCESS = 8
"""Frames rendered by one POV-Ray process (animation mode amortises its start-up)."""
SKY_AMBIENT = 0.2
"""Share of a surface's albedo lit by the sky in the beauty images (linear)."""
SUN_INTENSITY = 0.8
"""Direct sun on a surface facing it, in the beauty images (linear)."""


def default_render_processes() -> int:
    """POV-Ray processes run at once: POV-Ray 3.7 mostly waits, so oversubscribe."""
    try:
        cpus = len(os.sched_getaffinity(0))  # the CPUs this process may use (containers, taskset)
    except AttributeError:
        cpus = os.cpu_count() or 1
    return max(2, 8 * cpus)


class Settings(BaseSettings):
    """Settings read from the environment."""

    model_config = SettingsConfigDict(env_prefix="", extra="ignore")

    redis_url: str | None = Field(default=None, alias="REDIS_URL")
    data_dir: Path = Field(default=Path("./data"), alias="SHADOWGT_DATA_DIR")
    povray: str = Field(default="povray", alias="SHADOWGT_POVRAY")
    render_processes: int = Field(default_factory=default_render_processes, alias="SHADOWGT_RENDER_PROCESSES", ge=1, le=256)
    povray_timeout_s: float = Field(default=POVRAY_TIMEOUT_S, alias="SHADOWGT_POVRAY_TIMEOUT_S", gt=0)
    api_keys: str | None = Field(default=None, alias="SHADOWGT_API_KEYS", description="comma-separated API keys")
    max_body_bytes: int = Field(default=MAX_BODY_BYTES, alias="SHADOWGT_MAX_BODY_BYTES", gt=0)
    max_active_jobs_per_key: int = Field(default=MAX_ACTIVE_JOBS_PER_KEY, alias="SHADOWGT_MAX_ACTIVE_JOBS_PER_KEY", ge=1)
    max_asset_bytes: int = Field(default=MAX_ASSET_BYTES, alias="SHADOWGT_MAX_ASSET_BYTES", gt=0)
    max_mesh_triangles: int = Field(default=MAX_MESH_TRIANGLES, alias="SHADOWGT_MAX_MESH_TRIANGLES", gt=0)


@lru_cache(maxsize=1)
def get_settings() -> Settings:
    return Settings()
