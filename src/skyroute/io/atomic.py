"""Write a file so that readers never see it half-written: temp file, then rename."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

from skyroute.errors import SkyrouteError
from skyroute.io.interrupts import deferred


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside `path` (same suffix); on success it is renamed onto `path`.

    On an exception the temporary file is removed and `path` is left as it was. Missing
    folders above `path` are made (and stay, even when the write then fails); an `OSError`
    of the body that names no other file is reported as a failure to write `path`.
    """
    path = Path(path)
    if _nearest_folder(path) != path.parent:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise SkyrouteError(f"cannot make the folder {path.parent}: {e.strerror or e}"
                                ) from None
    tmp = None
    try:
        with deferred():  # a signal is raised once the temporary file is known
            tmp = _temp_in(path.parent, path)
    except BaseException:
        if tmp is not None:
            tmp.unlink(missing_ok=True)
        raise
    try:
        try:
            yield tmp
        except OSError as e:
            if e.filename is not None and Path(e.filename) != tmp:
                raise
            # a failed write (a full disk): name the file asked for, not the temporary one
            raise SkyrouteError(f"cannot write {path}: {e.strerror or e}") from None
        if tmp.exists():
            os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual mode
        if path.is_dir():
            raise SkyrouteError(f"cannot write {path}: it is a folder, not a file")
        try:
            os.replace(tmp, path)
        except OSError as e:
            raise SkyrouteError(f"cannot write {path}: {e.strerror or e}") from None
    finally:
        tmp.unlink(missing_ok=True)


def check_writable(path: str | os.PathLike, what: str = "output file") -> Path:
    """Refuse, before any work, a file that could not be written: a file where a folder
    above it should be, no right to write there, or the path itself a folder (missing
    folders are fine: writing makes them). Returns the path; nothing is left behind.

    Why: a training run or an evaluation writes its file only at the end; finding then
    that it cannot loses the work.

    Examples
    --------
    >>> import tempfile
    >>> folder = Path(tempfile.mkdtemp())
    >>> check_writable(folder / "model.safetensors").name
    'model.safetensors'
    >>> check_writable(folder)
    Traceback (most recent call last):
    ...
    skyroute.errors.SkyrouteError: output file ... is a folder, not a file
    """
    path = Path(path)
    if path.is_dir():
        raise SkyrouteError(f"{what} {path} is a folder, not a file")
    _temp_in(_nearest_folder(path, what), path, what).unlink()  # where writing would start
    return path


def _nearest_folder(path: Path, what: str = "output file") -> Path:
    """The nearest existing folder above `path`; a file on the way, or no file name, is an
    error."""
    if not path.name or path.name in (".", ".."):
        raise SkyrouteError(f"not a file name: {os.fspath(path)!r}")
    for folder in path.parents:
        if folder.exists():
            if not folder.is_dir():
                raise SkyrouteError(f"cannot write {what} {path}: {folder} is a file, "
                                    "not a folder")
            return folder
    return Path(path.anchor or ".")


def _temp_in(folder: Path, path: Path, what: str = "output file") -> Path:
    """An empty temporary file in `folder` named after `path`, or a clear error naming
    `path`."""
    try:
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{path.name}.",
                                   suffix=f".tmp{path.suffix}")
    except OSError as e:
        raise SkyrouteError(f"cannot write {what} {path}: {e.strerror or e}") from None
    os.close(fd)
    return Path(tmp)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_bytes(path: str | os.PathLike, data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def write_text(path: str | os.PathLike, text: str) -> None:
    write_bytes(path, text.encode("utf-8"))
