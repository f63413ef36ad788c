"""skyroute.web: the interactive route viewer (`skyroute view`) and its HTTP API.

`viewer.Viewer` holds the perceptions (computed once) and answers route, layer and file
questions with plain Python values; `query` checks untrusted request parameters; `app`
is the Starlette application (JSON API, vendored static page); `server` binds and runs it
on uvicorn; `commands` adds `skyroute view`. Starlette and uvicorn are installed with
skyroute; nothing here is imported by `skyroute --help`.
"""

__all__ = [
    "app",
    "query",
    "server",
    "viewer",
]
