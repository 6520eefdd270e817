"""Issue 14, round 2, item 12 and the "Also" list: request bodies against a real uvicorn.

A real API process (``shadowgt api``) on loopback and raw sockets, so what is tested is
what a client on the wire sees: the key is checked before the body is read, a trickled
body is cut within ``body_timeout_s``, uploads in flight are bounded per key and in all,
Python's urllib sees the 413 (not a connection reset), and a misspelled ``SHADOWGT_*``
variable stops the API before it starts.
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request

import pytest

from shadowgt.settings import check_environment
from shadowgt.errors import SettingsError
from tests.conftest import make_request
from tests.stack import ROOT, free_port, stack_env, start_api, stop_process

BODY_TIMEOUT_S = 3.0
MAX_BODY_BYTES = 200_000
KEY = "k-round2"


@pytest.fixture(scope="module")
def api(redis_server, tmp_path_factory):
    """One API process with keys, a short body timeout and tight upload bounds."""
    tmp = tmp_path_factory.mktemp("guard")
    port = free_port()
    env = stack_env(redis_server.url, tmp / "data", SHADOWGT_API_KEYS=f"{KEY},other",
                    SHADOWGT_BODY_TIMEOUT_S=str(BODY_TIMEOUT_S), SHADOWGT_MAX_BODY_BYTES=str(MAX_BODY_BYTES),
                    SHADOWGT_MAX_UPLOADS_PER_KEY="2", SHADOWGT_MAX_CONCURRENT_UPLOADS="3")
    proc = start_api(env, port, log=tmp / "api.log")
    yield port
    stop_process(proc)


def connect(port: int) -> socket.socket:
    s = socket.create_connection(("127.0.0.1", port), timeout=30)
    s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    return s


def head(path: str, length: int, key: str | None = KEY) -> bytes:
    lines = [f"POST {path} HTTP/1.1", "Host: 127.0.0.1", "Content-Type: application/json",
             f"Content-Length: {length}"]
    if key:
        lines.append(f"X-API-Key: {key}")
    return ("\r\n".join(lines) + "\r\n\r\n").encode()


def read_response(s: socket.socket, timeout_s: float) -> tuple[int, bytes, float]:
    """(status, everything read until the server closed, seconds it took)."""
    t0 = time.monotonic()
    s.settimeout(timeout_s)
    data = b""
    try:
        while True:
            chunk = s.recv(65536)
            if not chunk:
                break
            data += chunk
    except socket.timeout:
        pass
    except ConnectionResetError:
        pass
    status = int(data.split(b" ", 2)[1]) if data.startswith(b"HTTP/1.1 ") else 0
    return status, data, time.monotonic() - t0


def test_the_key_is_checked_before_the_body_is_read(api):
    """A keyless 150 kB body gets its 401 although not one byte of it was sent."""
    s = connect(api)
    s.sendall(head("/v1/jobs", 150_000, key=None))
    status, data, took = read_response(s, timeout_s=BODY_TIMEOUT_S + 5)
    s.close()
    assert status == 401, data[:200]
    # Not the body timeout: the answer came without waiting for the body.
    assert took < BODY_TIMEOUT_S - 1, took
    s = connect(api)
    s.sendall(head("/v1/jobs", 150_000, key="wrong"))
    assert read_response(s, BODY_TIMEOUT_S + 5)[0] == 401
    s.close()


def test_a_trickled_body_is_cut_within_the_body_timeout(api):
    """One byte every 2 s never finishes: 408 and a closed connection within body_timeout_s (+ one byte's wait)."""
    body = json.dumps(make_request()).encode()
    s = connect(api)
    s.sendall(head("/v1/jobs", len(body)))
    t0 = time.monotonic()
    closed_after = None
    for i in range(30):
        try:
            s.sendall(body[i:i + 1])
        except OSError:
            closed_after = time.monotonic() - t0
            break
        s.settimeout(2.0)
        try:
            got = s.recv(65536)
        except socket.timeout:
            continue
        assert got.startswith(b"HTTP/1.1 408"), got[:200]
        closed_after = time.monotonic() - t0
        break
    s.close()
    assert closed_after is not None, "the trickled body was still being read after 60 s"
    assert closed_after < BODY_TIMEOUT_S + 3, closed_after


def test_uploads_in_flight_are_bounded_per_key_and_in_all(api):
    """Two unfinished bodies of one key hold its slots: a third of that key is a 429 at once;
    a fourth body of another key fills the API's three, and a fifth is a 503."""
    body = json.dumps(make_request()).encode()
    held = []
    for _ in range(2):
        s = connect(api)
        s.sendall(head("/v1/jobs", len(body)) + body[:10])
        held.append(s)
    time.sleep(0.3)
    s = connect(api)
    s.sendall(head("/v1/jobs", len(body)) + body)
    status, data, took = read_response(s, timeout_s=BODY_TIMEOUT_S + 5)
    s.close()
    assert status == 429, data[:200]
    o = connect(api)
    o.sendall(head("/v1/jobs", len(body), key="other") + body[:10])
    held.append(o)
    time.sleep(0.3)
    s = connect(api)
    s.sendall(head("/v1/jobs", len(body), key="other") + body)
    status, data, _ = read_response(s, timeout_s=BODY_TIMEOUT_S + 5)
    s.close()
    assert status == 503, data[:200]
    for h in held:
        h.close()
    time.sleep(0.5)
    # The slots come back when the bodies end: the key can submit again.
    s = connect(api)
    s.sendall(head("/v1/jobs", len(body)) + body)
    status, data, _ = read_response(s, timeout_s=10)
    s.close()
    assert status == 202, data[:300]


@pytest.mark.parametrize("size", [MAX_BODY_BYTES + 1, 4 * 1024 * 1024])
def test_urllib_sees_the_413(api, size):
    """curl, requests and httpx saw the 413; urllib sent its body into a closed socket and got a reset."""
    req = urllib.request.Request(f"http://127.0.0.1:{api}/v1/jobs", data=b"x" * size, method="POST",
                                 headers={"Content-Type": "application/json", "X-API-Key": KEY})
    with pytest.raises(urllib.error.HTTPError) as e:
        urllib.request.urlopen(req, timeout=30)
    assert e.value.code == 413
    assert "max_body_bytes" in json.loads(e.value.read())["detail"]


def test_a_client_expecting_100_continue_gets_its_413_without_sending_the_body(api):
    s = connect(api)
    s.sendall(head("/v1/jobs", 4 * 1024 * 1024)[:-2] + b"Expect: 100-continue\r\n\r\n")
    status, data, took = read_response(s, timeout_s=BODY_TIMEOUT_S + 5)
    s.close()
    assert status == 413 and b"100 Continue" not in data, data[:200]
    assert took < BODY_TIMEOUT_S - 1, took


def test_a_streamed_body_over_the_limit_is_413(api):
    s = connect(api)
    s.sendall(b"POST /v1/jobs HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\nTransfer-Encoding: chunked\r\n"
              + f"X-API-Key: {KEY}\r\n\r\n".encode())
    chunk = b"x" * 50_000
    try:
        for _ in range(6):
            s.sendall(f"{len(chunk):x}\r\n".encode() + chunk + b"\r\n")
        s.sendall(b"0\r\n\r\n")
    except OSError:
        pass
    status, data, _ = read_response(s, timeout_s=10)
    s.close()
    assert status == 413, data[:200]


# --- settings: a misspelled variable stops the process ---------------------------


def test_unknown_setting_names_the_closest_one():
    with pytest.raises(SettingsError, match="SHADOWGT_DATADIR.*did you mean SHADOWGT_DATA_DIR"):
        check_environment({"SHADOWGT_DATADIR": "/data", "SHADOWGT_DATA_DIR": "/d"})
    with pytest.raises(SettingsError, match="SHADOWGT_API_KEY:.*SHADOWGT_API_KEYS"):
        check_environment({"SHADOWGT_API_KEY": "k"})
    check_environment({"SHADOWGT_DATA_DIR": "/d", "SHADOWGT_POVRAY": "povray", "HOME": "/root", "SHADOWGT_PORT": "8000"})


@pytest.mark.parametrize("command", [["api", "--port", "0"], ["worker", "--burst"]])
def test_the_api_and_workers_refuse_to_start_with_a_misspelled_setting(redis_server, tmp_path, command):
    env = stack_env(redis_server.url, tmp_path / "data", SHADOWGT_DATADIR=str(tmp_path / "other"))
    p = subprocess.run([sys.executable, "-m", "shadowgt.cli", *command], env=env, cwd=ROOT, capture_output=True,
                       text=True, timeout=60)
    assert p.returncode == 4, (p.returncode, p.stderr[-500:])
    assert "SHADOWGT_DATADIR" in p.stderr and "SHADOWGT_DATA_DIR" in p.stderr


def test_an_asset_body_is_bounded_by_max_asset_bytes_before_it_is_read(api):
    """Assets take bodies up to max_asset_bytes (64 MiB), not max_body_bytes; over that, the declared
    length is refused before a byte of the body is read."""
    s = connect(api)
    lines = ["POST /v1/assets HTTP/1.1", "Host: 127.0.0.1", "Content-Type: multipart/form-data; boundary=x",
             f"Content-Length: {65 * 1024 * 1024}", f"X-API-Key: {KEY}", "Expect: 100-continue"]
    s.sendall(("\r\n".join(lines) + "\r\n\r\n").encode())
    status, data, took = read_response(s, timeout_s=BODY_TIMEOUT_S + 5)
    s.close()
    assert status == 413 and b"max_asset_bytes" in data, data[:300]
    assert took < BODY_TIMEOUT_S - 1, took  # answered at once, not after waiting for the body
    # 250 kB, over max_body_bytes (200 kB) but an asset: read and stored.
    obj = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n" + b"# padding\n" * 25_000
    boundary = "b0undary"
    body = (f"--{boundary}\r\nContent-Disposition: form-data; name=\"file\"; filename=\"t.obj\"\r\n"
            "Content-Type: application/octet-stream\r\n\r\n").encode() + obj + f"\r\n--{boundary}--\r\n".encode()
    assert len(body) > MAX_BODY_BYTES
    req = urllib.request.Request(f"http://127.0.0.1:{api}/v1/assets", data=body, method="POST",
                                 headers={"Content-Type": f"multipart/form-data; boundary={boundary}", "X-API-Key": KEY})
    with urllib.request.urlopen(req, timeout=60) as resp:
        assert resp.status == 201
