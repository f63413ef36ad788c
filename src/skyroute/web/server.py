"""Bind and run the viewer on uvicorn.

The socket is bound by skyroute itself, before the networks run, so that a busy port is one
clear line at once and `--port 0` can pick a free port whose URL is then known.

Clients are untrusted too. A connection that has not sent a whole request head within
`HEADER_TIMEOUT_S` is answered 408 and closed, so half-sent requests cannot pile up; the
bound on concurrency counts requests being answered (`MAX_REQUESTS`, beyond it a JSON 503),
not open connections, so slow or idle clients lock nobody out. Every answer the server
makes itself is JSON (malformed HTTP 400, 408, 503); websocket upgrades are not spoken (an
upgrade request is answered as a plain request).
"""

from __future__ import annotations

import contextlib
import errno
import ipaddress
import json
import socket
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from skyroute.errors import SkyrouteError

#: Host names that only this machine can reach.
LOOPBACK_NAMES = ("localhost",)
#: Seconds a client has to send a whole request head (request line and headers) after it
#: connects or after its previous answer: ample for any client on this machine.
HEADER_TIMEOUT_S = 10.0
#: Requests answered at once (a route search each, at most); more wait for none: 503.
MAX_REQUESTS = 64


def is_loopback(host: str) -> bool:
    """Whether `host` is an address or name that only this machine can reach, as the OS
    reads it: 127.0.0.0/8 in any spelling it accepts (`127.1`, `2130706433`), `::1`,
    `::ffff:127.x.x.x`, or a name that resolves only to those."""
    if host in LOOPBACK_NAMES:
        return True
    try:
        infos = socket.getaddrinfo(host, None, type=socket.SOCK_STREAM)
    except (socket.gaierror, UnicodeError, ValueError):
        return False
    return bool(infos) and all(is_loopback_address(info[4][0]) for info in infos)


def is_loopback_address(address: str) -> bool:
    """Whether an IP address (as a socket reports it) is a loopback one, an IPv4 loopback
    mapped into IPv6 included."""
    try:
        ip = ipaddress.ip_address(address.split("%", 1)[0])
    except ValueError:
        return False
    mapped = getattr(ip, "ipv4_mapped", None)
    return bool(ip.is_loopback or (mapped is not None and mapped.is_loopback))


def host_warning(host: str) -> str | None:
    """The one-line warning for a host other machines may reach, else `None`."""
    if is_loopback(host):
        return None
    return (f"serving on {host}: other machines on the network can open the viewer and "
            "its API (no password); use the default 127.0.0.1 to keep it to this machine")


def local_hosts(sock: socket.socket, names: Sequence[str]) -> tuple[str, ...] | None:
    """The Host header names a server on `sock` answers to: `names` and the address it is
    bound to when that is a loopback address (so the printed URL works), else None (any:
    a server other machines reach has no single name)."""
    bound = sock.getsockname()[0]
    if not is_loopback_address(bound):
        return None
    return tuple(dict.fromkeys([*names, bound.lower()]))


def bind(host: str, port: int) -> socket.socket:
    """A TCP socket bound to `host`:`port` (0 picks a free port), not yet listening."""
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
    except (socket.gaierror, UnicodeError) as e:
        raise SkyrouteError(f"--host {host!r} is not an address of this machine: {e}") from None
    family, _, _, _, addr = infos[0]
    sock = socket.socket(family, socket.SOCK_STREAM)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind(addr)
    except OSError as e:
        sock.close()
        why = "is in use; pick another with --port (0: any free one)" \
            if e.errno == errno.EADDRINUSE else f"cannot be bound: {e.strerror or e}"
        raise SkyrouteError(f"port {port} on {host} {why}") from None
    return sock


def url_of(sock: socket.socket) -> str:
    """The http:// URL of a bound socket (IPv6 addresses in brackets; a socket bound to
    every interface is opened through the loopback one)."""
    host, port = sock.getsockname()[:2]
    host = {"0.0.0.0": "127.0.0.1", "::": "::1"}.get(host, host)
    return f"http://[{host}]:{port}/" if ":" in host else f"http://{host}:{port}/"


def make_server(app: Any, *, log_level: str = "warning",
                header_timeout: float = HEADER_TIMEOUT_S,
                max_requests: int = MAX_REQUESTS) -> Any:
    """A uvicorn server for `app`: no access log (the terminal stays readable), a bound on
    the requests answered at once (`LimitRequests`), a time limit on request heads
    (`guarded_protocol`), short keep-alive, no websockets."""
    import uvicorn

    config = uvicorn.Config(LimitRequests(app, max_requests), log_level=log_level,
                            access_log=False, lifespan="off", timeout_keep_alive=5,
                            server_header=False, ws="none",
                            http=guarded_protocol(header_timeout))
    return uvicorn.Server(config)


def json_answer(status: int, reason: str, message: str) -> bytes:
    """A whole HTTP/1.1 answer with a JSON `{"error": message}` body that closes the
    connection: what the server says itself, outside the app."""
    body = json.dumps({"error": message}).encode()
    return (f"HTTP/1.1 {status} {reason}\r\ncontent-type: application/json\r\n"
            f"content-length: {len(body)}\r\nconnection: close\r\n"
            "cache-control: no-store\r\n\r\n").encode() + body


def guarded_protocol(header_timeout: float) -> type:
    """uvicorn's h11 protocol, with a request head that does not arrive whole within
    `header_timeout` seconds answered 408 and closed, and malformed HTTP answered with a
    JSON 400 (uvicorn's own is plain text)."""
    import h11
    from uvicorn.protocols.http.h11_impl import H11Protocol

    class GuardedH11(H11Protocol):
        _head_timer = None

        def connection_made(self, transport) -> None:
            super().connection_made(transport)
            self._arm()

        def data_received(self, data: bytes) -> None:
            super().data_received(data)
            if self.conn.their_state is h11.IDLE and not self.transport.is_closing():
                self._arm()  # (part of) a request head: it must come whole in time
            else:
                self._disarm()

        def connection_lost(self, exc) -> None:
            self._disarm()
            super().connection_lost(exc)

        def send_400_response(self, msg: str) -> None:
            self._disarm()
            self.transport.write(json_answer(400, "Bad Request",
                                             "malformed HTTP request (" + msg.rstrip(".") +
                                             ")"))
            self.transport.close()

        def _arm(self) -> None:
            if self._head_timer is None:
                self._head_timer = self.loop.call_later(header_timeout, self._too_slow)

        def _disarm(self) -> None:
            if self._head_timer is not None:
                self._head_timer.cancel()
                self._head_timer = None

        def _too_slow(self) -> None:
            self._head_timer = None
            if self.conn.their_state is h11.IDLE and not self.transport.is_closing():
                self.transport.write(json_answer(
                    408, "Request Timeout", f"the request was not sent whole within "
                    f"{header_timeout:g} s"))
                self.transport.close()

    return GuardedH11


class LimitRequests:
    """ASGI middleware: at most `limit` HTTP requests answered at once; one more is a JSON
    503 at once (never a queue that grows without bound)."""

    def __init__(self, app: Any, limit: int):
        self.app = app
        self.limit = int(limit)
        self.active = 0

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        if self.active >= self.limit:
            body = json.dumps({"error": f"busy: {self.limit} requests are being answered; "
                                        "try again"}).encode()
            await send({"type": "http.response.start", "status": 503, "headers": [
                (b"content-type", b"application/json"), (b"retry-after", b"1"),
                (b"cache-control", b"no-store")]})
            await send({"type": "http.response.body", "body": body})
            return None
        self.active += 1
        try:
            return await self.app(scope, receive, send)
        finally:
            self.active -= 1


def serve(app: Any, sock: socket.socket, *, on_ready: Callable[[], None] | None = None) -> None:
    """Serve `app` on `sock` until Ctrl-C (which uvicorn turns into a clean shutdown);
    `on_ready` runs on a thread once the server accepts connections."""
    server = make_server(app)
    if on_ready is not None:
        def call_when_started() -> None:
            if _wait_started(server, 30.0):
                on_ready()

        threading.Thread(target=call_when_started, name="skyroute-view-ready",
                         daemon=True).start()
    server.run(sockets=[sock])


@contextlib.contextmanager
def running(app: Any, host: str = "127.0.0.1", port: int = 0, **server_options
            ) -> Iterator[str]:
    """Serve `app` on a thread for the duration of a `with` block; yields the URL (for tests
    and benchmarks that need a real server); `server_options` go to `make_server`."""
    sock = bind(host, port)
    server = make_server(app, **server_options)
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]},
                              name="skyroute-view-server", daemon=True)
    thread.start()
    try:
        if not _wait_started(server, 30.0):
            raise RuntimeError("the viewer's server did not start within 30 s")
        yield url_of(sock)
    finally:
        server.should_exit = True
        thread.join(timeout=10.0)
        sock.close()


def _wait_started(server: Any, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while not server.started:
        if time.monotonic() > deadline or getattr(server, "should_exit", False):
            return False
        time.sleep(0.02)
    return True
