"""A user's input files and output folders: one place that turns OS errors into one-line
messages."""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import stat
import tempfile
import tomllib
from collections.abc import Iterator
from pathlib import Path

from skyroute.errors import SkyrouteError

#: The most bytes any input file is read to: 16 bytes per pixel of the largest image
#: (4096², four channels of 32 bits), more than any image format needs. A stream (a pipe,
#: /dev/stdin, a device such as /dev/zero) is read to this cap and no further.
MAX_INPUT_BYTES = 16 * 4096 * 4096
_BLOCK = 1 << 20


def read_input(path: str | os.PathLike, what: str, *, max_bytes: int | None = None) -> bytes:
    """The bytes of an untrusted input file, or a `SkyrouteError` naming `what` went wrong.

    `what` names the file for the user ("image file", "costs file"); files over `max_bytes`
    (default `MAX_INPUT_BYTES`) are refused: a regular file before it is read, a stream
    (pipe, /dev/stdin, a device) once that many bytes have come.

    Examples
    --------
    >>> read_input("/dev/zero", "image file", max_bytes=1000)
    Traceback (most recent call last):
    ...
    skyroute.errors.SkyrouteError: image file is too large (over 1000 bytes): /dev/zero
    """
    path = Path(path)
    cap = MAX_INPUT_BYTES if max_bytes is None else int(max_bytes)
    try:
        with path.open("rb") as f:
            st = os.fstat(f.fileno())
            if stat.S_ISREG(st.st_mode) and st.st_size > cap:
                raise SkyrouteError(f"{what} is too large (over {cap} bytes): {path}")
            return _read_capped(f, cap, what, path)
    except FileNotFoundError:
        raise SkyrouteError(f"{what} not found: {path}") from None
    except IsADirectoryError:
        raise SkyrouteError(f"{what} path is a directory, not a file: {path}") from None
    except PermissionError:
        raise SkyrouteError(f"{what} is not readable (permission denied): {path}") from None
    except OSError as e:
        raise SkyrouteError(f"cannot read {what} {path}: {e.strerror or e}") from None


def _read_capped(f, cap: int, what: str, path: Path) -> bytes:
    data = bytearray()
    while True:
        block = f.read(min(_BLOCK, cap + 1 - len(data)))
        if not block:
            return bytes(data)
        data += block
        if len(data) > cap:
            raise SkyrouteError(f"{what} is too large (over {cap} bytes): {path}")


@contextlib.contextmanager
def regular_file(path: str | os.PathLike, what: str, *,
                 max_bytes: int | None = None) -> Iterator[Path]:
    """`path` itself when it is a regular file (or missing: readers report that), else a
    temporary regular copy of the stream it names (`cat photo.jpg | skyroute plan
    /dev/stdin`, a named pipe), read once, to at most `max_bytes` (`read_input`), and
    removed on leaving. Commands that read their input more than once (its size first,
    then its pixels, then its checksum) read a stream through this."""
    path = Path(path)
    try:
        is_stream = path.exists() and not path.is_dir() and not path.is_file()
    except OSError:
        is_stream = False
    if not is_stream:
        yield path
        return
    data = read_input(path, what, max_bytes=max_bytes)
    fd, tmp = tempfile.mkstemp(prefix="skyroute-input-", suffix=path.suffix)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        del data
        yield Path(tmp)
    finally:
        with contextlib.suppress(OSError):
            os.unlink(tmp)


def check_readable(path: str | os.PathLike, what: str) -> Path:
    """A path to a readable file, or the same one-line errors `read_input` gives; for
    readers that open the file themselves (rasterio, GDAL windows)."""
    path = Path(path)
    if not path.exists():
        raise SkyrouteError(f"{what} not found: {path}")
    if path.is_dir():
        raise SkyrouteError(f"{what} path is a directory, not a file: {path}")
    if not os.access(path, os.R_OK):
        raise SkyrouteError(f"{what} is not readable (permission denied): {path}")
    return path


def make_folder(path: str | os.PathLike, what: str) -> Path:
    """Create a folder (and its parents) unless it exists; a `SkyrouteError` naming `what`
    when it cannot be (a file is in the way, no permission, a read-only file system)."""
    if not os.fspath(path).strip():
        raise SkyrouteError(f"{what} name is empty")
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise SkyrouteError(f"cannot use {path} as the {what}: it exists and is not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise SkyrouteError(f"cannot create {what} {path}: {e.strerror or e}") from None
    return path


def sha256_of(path: str | os.PathLike) -> str:
    """The SHA-256 hex digest of a file's bytes, read in 1 MiB blocks."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def parse_json(text: str, what: str):
    """`json.loads(text)`, with every way the text can fail to parse one clear error naming
    `what` (a document nested deeper than Python's parser recurses included).

    Examples
    --------
    >>> parse_json('{"a": 1}', "camera file c.json")
    {'a': 1}
    >>> parse_json("[" * 100_000, "camera file c.json")
    Traceback (most recent call last):
    ...
    skyroute.errors.SkyrouteError: camera file c.json is not valid JSON: ...
    """
    try:
        return json.loads(text)
    except (json.JSONDecodeError, RecursionError) as e:
        raise SkyrouteError(f"{what} is not valid JSON: {e}") from None


def parse_toml(text: str, what: str) -> dict:
    """`tomllib.loads(text)`, with every way the text can fail to parse one clear error
    naming `what`, as `parse_json`.

    Examples
    --------
    >>> parse_toml("road = 2", "costs file c.toml")
    {'road': 2}
    """
    try:
        return tomllib.loads(text)
    except (tomllib.TOMLDecodeError, RecursionError) as e:
        raise SkyrouteError(f"{what} is not valid TOML: {e}") from None
