"""Bind and run the viewer on uvicorn.

The socket is bound by skyroute itself, before the networks run, so that a busy port is one
clear line at once and `--port 0` can pick a free port whose URL is then known.
"""

from __future__ import annotations

import contextlib
import errno
import ipaddress
import socket
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

from skyroute.errors import SkyrouteError

#: Host names that only this machine can reach.
LOOPBACK_NAMES = ("localhost",)


def is_loopback(host: str) -> bool:
    """Whether `host` is an address or name that only this machine can reach."""
    if host in LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def host_warning(host: str) -> str | None:
    """The one-line warning for a host other machines may reach, else `None`."""
    if is_loopback(host):
        return None
    return (f"serving on {host}: other machines on the network can open the viewer and "
            "its API (no password); use the default 127.0.0.1 to keep it to this machine")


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


def make_server(app: Any, *, log_level: str = "warning") -> Any:
    """A uvicorn server for `app`: no access log (the terminal stays readable), a bound on
    concurrent connections, short keep-alive."""
    import uvicorn

    config = uvicorn.Config(app, log_level=log_level, access_log=False, lifespan="off",
                            limit_concurrency=64, timeout_keep_alive=5, server_header=False)
    return uvicorn.Server(config)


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
def running(app: Any, host: str = "127.0.0.1", port: int = 0) -> Iterator[str]:
    """Serve `app` on a thread for the duration of a `with` block; yields the URL (for tests
    and benchmarks that need a real server)."""
    sock = bind(host, port)
    server = make_server(app)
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
