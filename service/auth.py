"""Optional API keys and request-size limits.

With ``SHADOWGT_API_KEYS`` set (comma-separated keys), every ``/v1`` endpoint
needs one, as ``X-API-Key: KEY`` or ``Authorization: Bearer KEY``; a job
belongs to the key that submitted it, and another key's job id answers 404,
the same as an unknown id. Without keys the service is open (a lab network).
"""

from __future__ import annotations

import hashlib
import hmac
from typing import Annotated

from fastapi import Depends, HTTPException, Request
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from shadowgt.errors import JobNotFound
from shadowgt.queue import JobQueue, JobState


def owner_of_key(key: str) -> str:
    """What Redis stores as a job's owner: a digest, never the key itself."""
    return hashlib.sha256(key.encode()).hexdigest()[:32]


def parse_keys(text: str | None) -> list[str]:
    return [k.strip() for k in (text or "").split(",") if k.strip()]


def caller(request: Request) -> str:
    """The caller's owner id ("" when the service runs without keys)."""
    keys: list[str] = request.app.state.api_keys
    if not keys:
        return ""
    given = request.headers.get("x-api-key")
    auth = request.headers.get("authorization", "")
    if not given and auth.lower().startswith("bearer "):
        given = auth[7:].strip()
    if given:
        for k in keys:
            if hmac.compare_digest(given.encode(), k.encode()):
                return owner_of_key(k)
    raise HTTPException(status_code=401, detail="an API key is required (X-API-Key header or Authorization: Bearer)",
                        headers={"WWW-Authenticate": "Bearer"})


CallerDep = Annotated[str, Depends(caller)]


def owned_job(queue: JobQueue, job_id: str, owner: str) -> JobState:
    """The job, if it exists and belongs to ``owner``; else JobNotFound (404)."""
    state = queue.get(job_id)
    if state.owner != owner:
        raise JobNotFound(job_id)
    return state


class BodySizeLimit:
    """Answer 413 to request bodies over ``max_bytes``, declared or streamed."""

    def __init__(self, app: ASGIApp, max_bytes: int, path_limits: dict[str, int] | None = None):
        self.app = app
        self.max_bytes = max_bytes
        self.path_limits = path_limits or {}
        """Larger limits for upload endpoints (exact paths), e.g. ``{"/v1/assets": max_asset_bytes}``."""

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        limit = self.path_limits.get(scope.get("path", ""), self.max_bytes)
        declared = dict(scope.get("headers") or []).get(b"content-length")
        if declared is not None and declared.isdigit() and int(declared) > limit:
            await self._reject(send, limit)
            return
        # Read the body up to the limit before the app sees any of it, then replay it.
        chunks: list[bytes] = []
        seen = 0
        while True:
            msg = await receive()
            if msg["type"] != "http.request":
                break
            chunks.append(msg.get("body", b""))
            seen += len(chunks[-1])
            if seen > limit:
                await self._reject(send, limit)
                return
            if not msg.get("more_body", False):
                break
        body = b"".join(chunks)
        sent = False

        async def replay() -> Message:
            nonlocal sent
            if not sent:
                sent = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()

        await self.app(scope, replay, send)

    async def _reject(self, send: Send, limit: int) -> None:
        import json

        name = "max_body_bytes" if limit == self.max_bytes else "max_asset_bytes"
        body = json.dumps({"detail": f"request body over the limit of {limit} bytes ({name})"}).encode()
        await send({"type": "http.response.start", "status": 413,
                    "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]})
        await send({"type": "http.response.body", "body": body})
