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

# --- sun ------------------------------------------------------------------
DEFAULT_TEMPERATURE_C = 12.0
"""Air temperature for the refraction correction when the request gives none."""

# --- rendering ------------------------------------------------------------
POVRAY_TIMEOUT_S = 120.0
"""Wall-clock limit of one POV-Ray process (one batch of frames)."""
POVRAY_FRAME_TIMEOUT_S = 30.0
"""Extra wall-clock allowance per frame in a batch."""
FRAMES_PER_POVRAY_PROCESS = 24
"""Most frames one POV-Ray process renders (animation mode amortises its start-up); a sequence is
spread over the processes first, so this bounds long sequences only. 24 rather than 8: each process
then starts once in a 301-frame sequence at 16 processes, 1.36× less CPU a mask frame
(docs/BENCHMARKS.md, section F)."""
IMAGES_METHOD = "deferred"
"""How beauty images are made (``SHADOWGT_IMAGES_METHOD``): ``"deferred"`` composes them from buffers
rendered once a sequence and each frame's exact mask (``shadowgt.shading``); ``"direct"`` renders two
more POV-Ray passes a frame. Requests deferred shading cannot reproduce render directly either way."""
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
    images_method: str = Field(default=IMAGES_METHOD, alias="SHADOWGT_IMAGES_METHOD", pattern="^(deferred|direct)$")
    povray_timeout_s: float = Field(default=POVRAY_TIMEOUT_S, alias="SHADOWGT_POVRAY_TIMEOUT_S", gt=0)
    api_keys: str | None = Field(default=None, alias="SHADOWGT_API_KEYS", description="comma-separated API keys")
    max_body_bytes: int = Field(default=MAX_BODY_BYTES, alias="SHADOWGT_MAX_BODY_BYTES", gt=0)
    max_active_jobs_per_key: int = Field(default=MAX_ACTIVE_JOBS_PER_KEY, alias="SHADOWGT_MAX_ACTIVE_JOBS_PER_KEY", ge=1)


@lru_cache(maxsize=1)
def get_settings() -> Settings:
    return Settings()
