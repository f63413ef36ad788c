"""The viewer's Starlette application: the page, its vendored static files and the JSON API.

Handlers only translate between HTTP and `Viewer`; they are plain functions, which
Starlette runs on its thread pool, so a slow route does not hold up the others. A user
mistake is HTTP 400 `{"error": …}`, an unreachable goal 422 with the planner's message, an
unknown path 404; nothing answers with a traceback.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path

from starlette.applications import Starlette
from starlette.concurrency import run_in_threadpool
from starlette.exceptions import HTTPException
from starlette.middleware import Middleware
from starlette.requests import Request
from starlette.responses import JSONResponse, Response
from starlette.routing import Mount, Route
from starlette.staticfiles import StaticFiles

from skyroute.errors import SkyrouteError
from skyroute.io.outputs import FILES
from skyroute.io.routes import to_json
from skyroute.planning.search import NoPathError
from skyroute.web import query
from skyroute.web.viewer import Viewer

STATIC = Path(__file__).parent / "static"
#: Host names the app answers to when bound to the loopback interface (a page on another
#: site cannot reach it through a DNS name it controls).
LOCAL_HOSTS = ("127.0.0.1", "localhost", "::1")
#: The page may load only what this server serves: nothing from the network.
CSP = ("default-src 'self'; img-src 'self' data: blob:; style-src 'self' 'unsafe-inline'; "
       "script-src 'self'; connect-src 'self'; object-src 'none'; base-uri 'none'; "
       "frame-ancestors 'none'")
MEDIA_TYPES = {".geojson": "application/geo+json", ".csv": "text/csv; charset=utf-8",
               ".pgm": "image/x-portable-graymap", ".yaml": "application/yaml",
               ".json": "application/json", ".png": "image/png"}
log = logging.getLogger("skyroute.web")


class JSON(JSONResponse):
    """Strict JSON (no NaN or Infinity tokens), not cached."""

    def render(self, content) -> bytes:
        return to_json(content).encode()


def _error(status: int, message: str) -> JSON:
    return JSON({"error": message}, status_code=status, headers={"Cache-Control": "no-store"})


def create_app(viewer: Viewer, *, allowed_hosts: Sequence[str] | None = LOCAL_HOSTS
               ) -> Starlette:
    """The application serving `viewer`. `allowed_hosts` are the Host header names it
    answers to (`None`: any, for a server bound to a public interface)."""
    index = (STATIC / "index.html").read_bytes()

    def page(request: Request) -> Response:
        return Response(index, media_type="text/html; charset=utf-8",
                        headers={"Content-Security-Policy": CSP, "Cache-Control": "no-cache"})

    def health(request: Request) -> JSON:
        query.params(request.query_params.multi_items(), ())
        return JSON({"status": "ok", "perceptions": list(viewer.perceptions)})

    def info(request: Request) -> JSON:
        query.params(request.query_params.multi_items(), ())
        return JSON(viewer.info(), headers={"Cache-Control": "no-store"})

    def route(request: Request) -> JSON:
        q = query.route_query(request.query_params.multi_items(), viewer)
        return JSON(viewer.route_info(q), headers={"Cache-Control": "no-store"})

    def where(request: Request) -> JSON:
        cell = query.where_query(request.query_params.multi_items(), viewer)
        return JSON(viewer.where(cell))

    def layer(request: Request) -> Response:
        name = request.path_params["name"]
        if not name.endswith(".png"):
            raise HTTPException(404, f"no layer {name[:40]!r}: layers are NAME.png")
        perception, risk, lam = query.layer_query(request.query_params.multi_items(), viewer)
        data = viewer.layer_png(name[:-4], perception, risk, lam)
        return Response(data, media_type="image/png", headers={"Cache-Control": "no-cache"})

    def download(request: Request) -> Response:
        name = request.path_params["name"]
        if name not in FILES:
            raise HTTPException(404, f"no file {name[:40]!r}; known: {', '.join(FILES)}")
        q = query.route_query(request.query_params.multi_items(), viewer)
        data = viewer.file(name, q)
        return Response(data, media_type=MEDIA_TYPES[Path(name).suffix], headers={
            "Content-Disposition": f'attachment; filename="{name}"',
            "Cache-Control": "no-store"})

    async def observe(request: Request) -> JSON:
        query.params(request.query_params.multi_items(), ())
        body = await json_body(request)
        cells, ids = query.observation(body, viewer)
        return JSON(await run_in_threadpool(viewer.observe, cells, ids),
                    headers={"Cache-Control": "no-store"})

    async def reset(request: Request) -> JSON:
        query.params(request.query_params.multi_items(), ())
        query.reset_body(await json_body(request, empty=True))
        return JSON(await run_in_threadpool(viewer.reset), headers={"Cache-Control": "no-store"})

    routes = [
        Route("/", page),
        Route("/api/observe", observe, methods=["POST"]),
        Route("/api/reset", reset, methods=["POST"]),
        Route("/api/health", health),
        Route("/api/info", info),
        Route("/api/route", route),
        Route("/api/where", where),
        Route("/api/layers/{name}", layer),
        Route("/api/files/{name}", download),
        Mount("/static", app=StaticFiles(directory=STATIC)),
    ]
    middleware = [Middleware(Guard, allowed_hosts=allowed_hosts)]
    app = Starlette(routes=routes, middleware=middleware, exception_handlers={
        NoPathError: lambda request, e: _error(422, str(e)),
        SkyrouteError: lambda request, e: _error(400, str(e)),
        HTTPException: _http_error,
        Exception: _internal_error,
    })
    app.router.redirect_slashes = False  # /api/health/ is a JSON 404, not a 307 elsewhere
    return app


async def json_body(request: Request, *, empty: bool = False) -> bytes:
    """The body of a POST, at most `query.MAX_BODY` bytes (HTTP 413 past it, read no
    further), sent as `application/json` (HTTP 415 otherwise: a page on another site
    cannot send that without the browser asking this server first, which it never
    allows). With `empty`, the body may be empty (the content type is still asked for)."""
    kind = request.headers.get("content-type", "").split(";")[0].strip().lower()
    length = request.headers.get("content-length")
    if length is not None and length.isdigit() and int(length) > query.MAX_BODY:
        raise HTTPException(413, f"the body is over {query.MAX_BODY} bytes")
    chunks, size = [], 0
    async for chunk in request.stream():
        size += len(chunk)
        if size > query.MAX_BODY:
            raise HTTPException(413, f"the body is over {query.MAX_BODY} bytes")
        chunks.append(chunk)
    if kind != "application/json":
        raise HTTPException(415, "send the body as application/json")
    body = b"".join(chunks)
    if not body and not empty:
        raise SkyrouteError("the body is empty")
    return body


def _http_error(request: Request, e: HTTPException) -> JSON:
    return _error(e.status_code, str(e.detail))


def _internal_error(request: Request, e: Exception) -> JSON:
    log.error("skyroute view: internal error on %s", request.url.path, exc_info=e)
    return _error(500, f"internal error ({type(e).__name__}); the terminal has the details")


def host_name(header: str) -> str:
    """The name in a Host header, without its port (`[::1]:8000` → `::1`)."""
    header = header.strip().lower()
    if header.startswith("["):
        return header[1:header.find("]")] if "]" in header else header
    return header.rsplit(":", 1)[0] if header.count(":") == 1 else header


class Guard:
    """ASGI middleware: refuses a Host header not in `allowed_hosts` (`None`: any), and
    says `X-Content-Type-Options: nosniff` (a download is never run as a script) and
    `Referrer-Policy: no-referrer` on every response."""

    def __init__(self, app, allowed_hosts: Sequence[str] | None = None):
        self.app = app
        self.allowed = None if allowed_hosts is None else {h.lower() for h in allowed_hosts}

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        if self.allowed is not None:
            host = dict(scope["headers"]).get(b"host", b"").decode("latin-1")
            if host_name(host) not in self.allowed:
                response = _error(400, f"this viewer answers only to "
                                       f"{', '.join(sorted(self.allowed))}, not {host[:60]!r}")
                return await response(scope, receive, send)

        async def send_with_headers(message):
            if message["type"] == "http.response.start":
                message["headers"] = [*message.get("headers", []),
                                      (b"x-content-type-options", b"nosniff"),
                                      (b"referrer-policy", b"no-referrer")]
            await send(message)

        await self.app(scope, receive, send_with_headers)
