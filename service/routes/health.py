"""``/healthz``: liveness, and whether Redis and POV-Ray are reachable."""

from __future__ import annotations

import shutil
import subprocess
from functools import lru_cache

from fastapi import APIRouter
from fastapi.responses import JSONResponse

from service.deps import QueueDep, SettingsDep
from service.schemas import Health

router = APIRouter(tags=["health"])


@lru_cache(maxsize=4)
def povray_version(binary: str) -> str | None:
    path = shutil.which(binary)
    if path is None:
        return None
    try:
        out = subprocess.run([path, "--version"], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired):
        return None
    for line in (out.stdout + out.stderr).splitlines():
        if line.startswith("POV-Ray "):
            return line.split()[1]
    return None


@router.get("/healthz", response_model=Health, responses={503: {"model": Health, "description": "a component is down"}})
def healthz(queue: QueueDep, settings: SettingsDep):
    redis_ok = queue.ping()
    version = povray_version(settings.povray)
    ok = redis_ok and version is not None
    body = Health(status="ok" if ok else "degraded", redis=redis_ok, povray=version is not None, povray_version=version,
                  detail=None if ok else ", ".join(n for n, up in (("redis", redis_ok), ("povray", version)) if not up) + " unreachable")
    return JSONResponse(body.model_dump(), status_code=200 if ok else 503)
