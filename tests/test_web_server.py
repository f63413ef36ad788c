"""The viewer's server against hostile clients (issue 32, cases 2-4): half-sent requests
time out and lock nobody out, every loopback address the server may be bound to keeps the
Host check and a URL that works, and every answer the server makes itself is JSON. A real
uvicorn server on a thread, serving a perception of the small loop city of fakes.py."""

from __future__ import annotations

import asyncio
import json
import re
import socket
import time
import urllib.error
import urllib.request

import pytest

import skyroute.pipeline as pipeline
from fakes import FakeSegmenter, loop_city
from skyroute.io.frames import MapFrame
from skyroute.web.app import LOCAL_HOSTS, create_app
from skyroute.web.server import (
    MAX_REQUESTS,
    LimitRequests,
    bind,
    host_warning,
    is_loopback,
    local_hosts,
    running,
    url_of,
)
from skyroute.web.viewer import Viewer


@pytest.fixture(scope="module")
def viewer():
    _, img = loop_city()
    seen = pipeline.perceive(img, perception="raw", samples=2,
                             models=pipeline.Models(segmenter=FakeSegmenter()))
    return Viewer({"raw": seen}, frame=MapFrame.local(64, 0.5), metres_per_pixel=0.5)


@pytest.fixture(scope="module")
def server(viewer):
    with running(create_app(viewer), header_timeout=1.5) as url:
        yield url


def _address(url: str) -> tuple[str, int]:
    hostport = url.split("//", 1)[1].rstrip("/")
    host, port = hostport.rsplit(":", 1)
    return host.strip("[]"), int(port)


def _raw(url: str, data: bytes, timeout: float = 5.0) -> tuple[int, dict, bytes]:
    """Send raw bytes, read the whole answer: status, headers, body (up to its
    Content-Length when it has one: a kept-alive connection is not closed after it)."""
    with socket.create_connection(_address(url), timeout=timeout) as s:
        s.sendall(data)
        got = b""
        while chunk := s.recv(65536):
            got += chunk
            head, sep, body = got.partition(b"\r\n\r\n")
            length = re.search(rb"(?im)^content-length:\s*(\d+)", head)
            if sep and length and len(body) >= int(length.group(1)):
                break
    head, _, body = got.partition(b"\r\n\r\n")
    lines = head.decode("latin-1").split("\r\n")
    headers = dict(line.lower().split(": ", 1) for line in lines[1:] if ": " in line)
    return int(lines[0].split()[1]), headers, body


def _get(url: str, timeout: float = 2.0, host: str | None = None) -> tuple[int, dict]:
    req = urllib.request.Request(url, headers={"Host": host} if host else {})
    try:
        with urllib.request.urlopen(req, timeout=timeout) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as e:
        return e.code, json.loads(e.read())


def test_half_sent_requests_lock_nobody_out_and_time_out(server):
    slow = []
    try:
        for _ in range(MAX_REQUESTS + 36):  # more than the server's limit
            s = socket.create_connection(_address(server), timeout=10)
            s.sendall(b"GET /api/route?start=1,1&goal=2,2 HTTP/1.1\r\nHo")
            slow.append(s)
        t = time.monotonic()
        status, body = _get(server + "api/health", timeout=2.0)
        assert status == 200 and body["status"] == "ok"
        assert time.monotonic() - t < 2.0
        # the half-sent ones are answered 408 (JSON) and closed once their time is up
        got = b""
        while chunk := slow[0].recv(65536):
            got += chunk
        assert got.startswith(b"HTTP/1.1 408 ")
        assert "not sent whole within" in json.loads(got.partition(b"\r\n\r\n")[2])["error"]
    finally:
        for s in slow:
            s.close()


def test_a_request_sent_slowly_but_in_time_is_answered(server):
    with socket.create_connection(_address(server), timeout=10) as s:
        for part in (b"GET /api/health HTTP/1.1\r\n", b"Host: 127.0.0.1\r\n", b"\r\n"):
            s.sendall(part)
            time.sleep(0.4)  # 1.2 s in all: more than one part's share of the 1.5 s
        assert s.recv(65536).startswith(b"HTTP/1.1 200 ")


@pytest.mark.parametrize("request_bytes", [
    b"GET /api/health HTTP/1.1\r\n\r\n",  # no Host
    b"GET /api/health HTTP/1.1\r\nHost: 127.0.0.1\r\nHost: 127.0.0.1\r\n\r\n",
    b"GET /api/health HTTP/1.1\r\nHost: 127.0.0.1\r\nX-A: a\x00b\r\n\r\n",
    b"GET /api/health HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: -1\r\n\r\n",
    b"GARBAGE\r\n\r\n",
])
def test_malformed_http_is_a_json_400(server, request_bytes):
    status, headers, body = _raw(server, request_bytes)
    assert status == 400 and headers["content-type"] == "application/json"
    assert json.loads(body)["error"].startswith("malformed HTTP request")


def test_upgrades_and_trailing_slashes_are_json(server):
    status, headers, body = _raw(server, (
        b"GET /api/health HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: Upgrade\r\n"
        b"Upgrade: websocket\r\nSec-WebSocket-Version: 13\r\n"
        b"Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n\r\n"))
    assert status == 200 and json.loads(body)["status"] == "ok"  # answered as plain HTTP
    status, body = _get(server + "api/health/")
    assert status == 404 and "error" in body


def test_more_requests_than_the_limit_are_a_json_503():
    started = asyncio.Event()
    release = asyncio.Event()

    async def slow_app(scope, receive, send):
        started.set()
        await release.wait()
        await send({"type": "http.response.start", "status": 200, "headers": []})
        await send({"type": "http.response.body", "body": b"{}"})

    async def call(app):
        sent = []

        async def send(message):
            sent.append(message)

        await app({"type": "http"}, None, send)
        return sent

    async def scenario():
        app = LimitRequests(slow_app, 1)
        first = asyncio.ensure_future(call(app))
        await started.wait()
        second = await call(app)
        release.set()
        return (await first)[0]["status"], second

    first, second = asyncio.run(scenario())
    assert first == 200 and second[0]["status"] == 503
    assert (b"content-type", b"application/json") in second[0]["headers"]
    assert "busy" in json.loads(second[1]["body"])["error"]


LOOPBACKS = ["127.0.0.1", "127.0.0.2", "127.1", "2130706433", "::1", "::ffff:127.0.0.1",
             "localhost"]


def _can_bind(host: str) -> bool:
    try:
        bind(host, 0).close()
        return True
    except Exception:  # noqa: BLE001 - no IPv6 here
        return False


@pytest.mark.parametrize("host", LOOPBACKS)
def test_every_loopback_address_keeps_the_host_check_and_a_working_url(viewer, host):
    if not _can_bind(host):
        pytest.skip(f"{host} cannot be bound on this machine")
    assert is_loopback(host) and host_warning(host) is None
    sock = bind(host, 0)
    hosts, url = local_hosts(sock, LOCAL_HOSTS), url_of(sock)
    port = sock.getsockname()[1]
    sock.close()
    assert hosts is not None
    with running(create_app(viewer, allowed_hosts=hosts), host, port) as served:
        assert served == url
        status, body = _get(url + "api/health")  # the printed URL answers
        assert status == 200, body
        status, body = _get(url + "api/health", host="evil.example")
        assert status == 400 and "answers only to" in body["error"]


def test_other_addresses_are_not_loopback():
    for host in ("0.0.0.0", "192.168.1.5", "::", "10.1"):
        assert not is_loopback(host) and "other machines" in host_warning(host)
