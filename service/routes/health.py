"""``/healthz``: liveness, and whether Redis and POV-Ray are reachable."""

from __future__ import annotations

import shutil
import subprocess
from functools import lru_cache

import redis
from fastapi import APIRouter, Request
from fastapi.responses import JSONResponse

from service.deps import QueueDep, SettingsDep
from service.schemas import Health
from shadowgt.sandbox import workers_by_sandbox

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
def healthz(request: Request, queue: QueueDep, settings: SettingsDep):
    redis_ok = queue.ping()
    version = povray_version(settings.povray)
    ok = redis_ok and version is not None
    by_sandbox = None
    warnings = []
    if redis_ok:
        try:
            by_sandbox = workers_by_sandbox(queue.redis)
        except redis.RedisError:
            by_sandbox = None
    if by_sandbox and by_sandbox.get("off"):
        warnings.append(f"{by_sandbox['off']} worker(s) run POV-Ray without a sandbox (SHADOWGT_SANDBOX=off)")
    if settings.sandbox == "off":
        warnings.append("SHADOWGT_SANDBOX=off is set for this API's host")
    body = Health(status="ok" if ok else "degraded", redis=redis_ok, povray=version is not None, povray_version=version,
                  detail=None if ok else ", ".join(n for n, up in (("redis", redis_ok), ("povray", version)) if not up) + " unreachable",
                  sandbox=settings.sandbox, workers_by_sandbox=by_sandbox, warnings=warnings,
                  api_keys=bool(request.app.state.api_keys))
    return JSONResponse(body.model_dump(), status_code=200 if ok else 503)
