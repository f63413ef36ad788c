"""skyroute.web: the interactive route viewer (`skyroute view`) and its HTTP API.

`viewer.Viewer` holds the perceptions (computed once) and answers route, layer and file
questions with plain Python values; `query` checks untrusted request parameters; `app`
is the Starlette application (JSON API, vendored static page); `server` binds and runs it
on uvicorn; `skyroute.cli.view` adds `skyroute view`. Starlette and uvicorn are the optional `[web]`
extra; nothing here is imported by `skyroute --help`.
"""

__all__ = [
    "app",
    "query",
    "server",
    "viewer",
]
