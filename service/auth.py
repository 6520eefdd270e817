"""Optional API keys and request-size limits.

With ``SHADOWGT_API_KEYS`` set (comma-separated keys), every ``/v1`` endpoint
needs one, as ``X-API-Key: KEY`` or ``Authorization: Bearer KEY``; a job
belongs to the key that submitted it, and another key's job id answers 404,
the same as an unknown id. Without keys the service is open (a lab network).
"""

from __future__ import annotations

import hashlib
import hmac
import json
from typing import Annotated

import anyio
from fastapi import Depends, HTTPException, Request
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from shadowgt.errors import JobNotFound
from shadowgt.queue import JobQueue, JobState
from shadowgt.settings import FOOTAGE_UPLOAD_MIN_BYTES_PER_S, MAX_DRAIN_BYTES, Settings


def owner_of_key(key: str) -> str:
    """What Redis stores as a job's owner: a digest, never the key itself."""
    return hashlib.sha256(key.encode()).hexdigest()[:32]


def parse_keys(text: str | None) -> list[str]:
    return [k.strip() for k in (text or "").split(",") if k.strip()]


def key_owner(x_api_key: str, authorization: str, keys: list[str]) -> str | None:
    """The owner id of the key in the headers (``X-API-Key`` or ``Authorization: Bearer``), or None."""
    given = x_api_key
    if not given and authorization.lower().startswith("bearer "):
        given = authorization[7:].strip()
    if given:
        for k in keys:
            if hmac.compare_digest(given.encode(), k.encode()):
                return owner_of_key(k)
    return None


def caller(request: Request) -> str:
    """The caller's owner id ("" when the service runs without keys)."""
    keys: list[str] = request.app.state.api_keys
    if not keys:
        return ""
    owner = key_owner(request.headers.get("x-api-key", ""), request.headers.get("authorization", ""), keys)
    if owner is not None:
        return owner
    raise HTTPException(status_code=401, detail="an API key is required (X-API-Key header or Authorization: Bearer)",
                        headers={"WWW-Authenticate": "Bearer"})


CallerDep = Annotated[str, Depends(caller)]


def owned_job(queue: JobQueue, job_id: str, owner: str, *, with_request: bool = True) -> JobState:
    """The job, if it exists and belongs to ``owner``; else JobNotFound (404). ``with_request=False``
    leaves the request (megabytes for a big scene) unread: for routes that need only the state."""
    state = queue.get(job_id, with_request=with_request)
    if state.owner != owner:
        raise JobNotFound(job_id)
    return state


class BodyGuard:
    """Guard request bodies before any of them is buffered.

    In order: with API keys, a request with a body to ``/v1`` must carry a valid key
    (401 before the body is read); a key (or, without keys, a client address) may have
    ``max_uploads_per_key`` requests with a body in flight (429) and the API
    ``max_concurrent_uploads`` in all (503); a body over ``max_body_bytes``, declared or
    streamed, is a 413; a body not complete within ``body_timeout_s`` of its first byte
    being awaited is a 408 (a byte trickled every 2 s never finishes). The 413, 429 and
    503 first read and discard up to ``MAX_DRAIN_BYTES`` of the body (within the same
    timeout), so a client that sends the whole body before it reads (Python's urllib)
    sees the answer; the 401 reads nothing. Every refusal closes the connection. The slot is held until the app has answered, which
    bounds validation per key too.

    Footage uploads (``POST /v1/footage``, up to ``max_footage_bytes``) are not buffered: the
    body is handed to the app as it arrives (the route streams it to disk), counted on the way;
    past the limit, or arriving slower than ``FOOTAGE_UPLOAD_MIN_BYTES_PER_S`` on average once
    ``body_timeout_s`` has passed, the guard answers 413 or 408 itself and the app sees the
    client go away.
    """

    def __init__(self, app: ASGIApp, settings: Settings, api_keys: list[str]):
        self.app = app
        self.max_bytes = settings.max_body_bytes
        # Upload endpoints take bigger bodies (multipart framing adds a little to the file itself).
        self.path_limits = {"/v1/assets": (settings.max_asset_bytes + 64 * 1024, "max_asset_bytes"),
                            "/v1/footage": (settings.max_footage_bytes + 64 * 1024, "max_footage_bytes")}
        self.streamed = {"/v1/footage"}
        """Paths whose bodies go to the app as they arrive (it streams them to disk)."""
        self.timeout_s = settings.body_timeout_s
        self.max_total = settings.max_concurrent_uploads
        self.max_per_key = settings.max_uploads_per_key
        self.keys = api_keys
        self.in_flight: dict[str, int] = {}
        self.total = 0

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = dict(scope.get("headers") or [])
        declared = headers.get(b"content-length")
        chunked = b"chunked" in headers.get(b"transfer-encoding", b"").lower()
        if not chunked and (declared is None or declared.strip() in (b"", b"0")):
            await self.app(scope, receive, send)  # no body: nothing to guard
            return
        deadline = anyio.current_time() + self.timeout_s
        waits = headers.get(b"expect", b"").lower() == b"100-continue"
        if self.keys and scope.get("path", "").startswith("/v1"):
            who = key_owner(headers.get(b"x-api-key", b"").decode("latin-1"),
                            headers.get(b"authorization", b"").decode("latin-1"), self.keys)
            if who is None:
                # At once, nothing read: a caller without a key gets no say over the API's time or memory.
                await _answer(send, 401, "an API key is required (X-API-Key header or Authorization: Bearer)",
                              [(b"www-authenticate", b"Bearer")])
                return
        else:
            who = "client:" + str((scope.get("client") or ("",))[0])
        limit, limit_name = self.path_limits.get(scope.get("path", ""), (self.max_bytes, "max_body_bytes"))
        if declared is not None and not (declared.isdigit() and int(declared) <= limit):
            if declared.isdigit():
                await self._refuse(receive, send, deadline, 413,
                                   f"request body over the limit of {limit} bytes ({limit_name})",
                                   expects_continue=waits)
            else:
                await self._refuse(receive, send, deadline, 400, "the Content-Length header is not a number",
                                   expects_continue=waits)
            return
        if self.in_flight.get(who, 0) >= self.max_per_key:
            await self._refuse(receive, send, deadline, 429,
                               f"{self.max_per_key} requests with a body are already in flight for this key "
                               "(max_uploads_per_key): send them one after another", [(b"retry-after", b"1")],
                               expects_continue=waits)
            return
        if self.total >= self.max_total:
            await self._refuse(receive, send, deadline, 503,
                               f"the API is reading {self.max_total} request bodies (max_concurrent_uploads)",
                               [(b"retry-after", b"1")], expects_continue=waits)
            return
        self.in_flight[who] = self.in_flight.get(who, 0) + 1
        self.total += 1
        try:
            if scope.get("path", "") in self.streamed:
                await self._stream_and_forward(scope, receive, send, limit, limit_name)
            else:
                await self._read_and_forward(scope, receive, send, deadline, limit, limit_name)
        finally:
            self.total -= 1
            self.in_flight[who] -= 1
            if not self.in_flight[who]:
                del self.in_flight[who]

    async def _stream_and_forward(self, scope: Scope, receive: Receive, send: Send, limit: int,
                                  limit_name: str) -> None:
        """Hand the body to the app as it arrives, counting it; answer 413 or 408 in its place when needed."""
        start = anyio.current_time()
        seen = 0
        answered = started = False

        async def refuse(status: int, detail: str) -> Message:
            nonlocal answered
            if not started:
                answered = True
                await _answer(send, status, detail)
            return {"type": "http.disconnect"}

        async def guarded_receive() -> Message:
            nonlocal seen
            if answered:
                return {"type": "http.disconnect"}
            allowed = start + self.timeout_s + seen / FOOTAGE_UPLOAD_MIN_BYTES_PER_S
            try:
                with anyio.fail_after(max(0.0, allowed - anyio.current_time())):
                    msg = await receive()
            except TimeoutError:
                return await refuse(408, f"the upload arrived slower than {FOOTAGE_UPLOAD_MIN_BYTES_PER_S} bytes/s "
                                         f"after {self.timeout_s:g} s (body_timeout_s)")
            if msg["type"] == "http.request":
                seen += len(msg.get("body", b""))
                if seen > limit:
                    return await refuse(413, f"request body over the limit of {limit} bytes ({limit_name})")
            return msg

        async def guarded_send(message: Message) -> None:
            nonlocal started
            if answered:
                return  # the guard answered for the app
            started = True
            await send(message)

        await self.app(scope, guarded_receive, guarded_send)

    async def _read_and_forward(self, scope: Scope, receive: Receive, send: Send, deadline: float,
                                limit: int, limit_name: str) -> None:
        # Read the body up to the limit before the app sees any of it, then replay it.
        chunks: list[bytes] = []
        seen = 0
        while True:
            try:
                with anyio.fail_after(max(0.0, deadline - anyio.current_time())):
                    msg = await receive()
            except TimeoutError:
                await _answer(send, 408, f"the request body did not arrive within {self.timeout_s:g} s (body_timeout_s)")
                return
            if msg["type"] != "http.request":
                return  # the client went away
            chunks.append(msg.get("body", b""))
            seen += len(chunks[-1])
            if seen > limit:
                await self._refuse(receive, send, deadline, 413,
                                   f"request body over the limit of {limit} bytes ({limit_name})",
                                   drained=seen)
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

    async def _refuse(self, receive: Receive, send: Send, deadline: float, status: int, detail: str,
                      headers: list[tuple[bytes, bytes]] = (), drained: int = 0, expects_continue: bool = False) -> None:
        """Read and discard (a bounded amount of) the body, then answer and close.

        A client waiting on ``Expect: 100-continue`` has sent nothing yet (uvicorn would invite the
        body at the first receive()), so it is answered at once."""
        while drained <= MAX_DRAIN_BYTES and not expects_continue:
            try:
                with anyio.fail_after(max(0.0, deadline - anyio.current_time())):
                    msg = await receive()
            except TimeoutError:
                break
            if msg["type"] != "http.request":
                return
            drained += len(msg.get("body", b""))
            if not msg.get("more_body", False):
                break
        await _answer(send, status, detail, headers)


async def _answer(send: Send, status: int, detail: str, headers=()) -> None:
    body = json.dumps({"detail": detail}).encode()
    await send({"type": "http.response.start", "status": status,
                "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode()),
                            (b"connection", b"close"), *headers]})
    await send({"type": "http.response.body", "body": body})
