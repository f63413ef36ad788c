"""An output folder that receives all of a run's files or none of them.

Files are written into a hidden staging folder inside the target (same file system, so the
final renames are atomic); `commit` moves them in, and on any error `abort` removes the
staging folder and any folder this run created, leaving the target as it was.

A run killed outright (SIGKILL, power loss) cannot clean up. The staging folder's name
carries the process id (`.skyroute-staging-PID-XXXX`), so the next run into the same
folder recognises a staging folder whose process is gone as its own leftover and removes
it.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

from skyroute.errors import SkyrouteError
from skyroute.io.interrupts import deferred

PREFIX = ".skyroute-staging-"
_STAGING = re.compile(re.escape(PREFIX) + r"(\d+)-")


class StagedDir:
    """Collect output files in a staging folder; move them into `target` on `commit`."""

    def __init__(self, target: str | os.PathLike):
        if not os.fspath(target).strip():
            raise SkyrouteError("output folder name is empty: give a folder, e.g. --out out")
        self.target = Path(target)
        self._created: list[Path] = []
        self.staging: Path | None = None
        self.names: list[str] = []

    def open(self) -> StagedDir:
        """Create the target (and parents) if needed and the staging folder; a clear error
        when the target cannot be written, raised before any expensive work."""
        t = self.target
        if t.exists() and not t.is_dir():
            raise SkyrouteError(f"output path exists and is not a folder: {t}")
        missing = []
        p = t
        while not p.exists():
            missing.append(p)
            if p.parent == p:
                break
            p = p.parent
        try:
            with deferred():  # a signal now is raised once the folders are known, below
                for d in reversed(missing):
                    d.mkdir()
                    self._created.append(d)
                remove_stale_staging(t)
                self.staging = Path(tempfile.mkdtemp(prefix=f"{PREFIX}{os.getpid()}-",
                                                     dir=t))
        except PermissionError:
            self._remove_created()
            raise SkyrouteError(f"output folder is not writable (permission denied): {t}") \
                from None
        except OSError as e:
            self._remove_created()
            raise SkyrouteError(f"cannot write to output folder {t}: {e.strerror or e}") \
                from None
        except BaseException:  # SIGTERM or Ctrl-C: leave the target as it was
            self.abort()
            raise
        return self

    def path(self, name: str) -> Path:
        """Where to write output file `name` now (inside the staging folder)."""
        if self.staging is None:
            raise RuntimeError("StagedDir.open() first")
        if os.sep in name or name.startswith("."):
            raise ValueError(f"bad output name {name!r}")
        if name not in self.names:
            self.names.append(name)
        return self.staging / name

    def write_bytes(self, name: str, data: bytes) -> None:
        self.path(name).write_bytes(data)

    def write_all(self, files: dict[str, bytes]) -> None:
        """Stage every `name -> bytes` of a report."""
        for name, data in files.items():
            self.write_bytes(name, data)

    def write_text(self, name: str, text: str) -> None:
        self.write_bytes(name, text.encode("utf-8"))

    def commit(self) -> list[Path]:
        """Move every staged file into the target; returns the final paths."""
        if self.staging is None:
            raise RuntimeError("StagedDir.open() first")
        done: list[Path] = []
        try:
            for name in self.names:
                src = self.staging / name
                if src.exists():
                    dst = self.target / name
                    os.replace(src, dst)
                    done.append(dst)
        except BaseException as e:  # a full disk, or SIGTERM between two renames
            for p in done:
                p.unlink(missing_ok=True)
            self.abort()
            if not isinstance(e, OSError):
                raise
            raise SkyrouteError(f"cannot move results into {self.target}: {e.strerror or e}") \
                from None
        shutil.rmtree(self.staging, ignore_errors=True)
        self.staging = None
        return done

    def abort(self) -> None:
        """Remove the staging folder and the folders this run created (if still empty)."""
        if self.staging is not None:
            shutil.rmtree(self.staging, ignore_errors=True)
            self.staging = None
        self._remove_created()

    def _remove_created(self) -> None:
        for d in reversed(self._created):
            with contextlib.suppress(OSError):
                d.rmdir()
        self._created = []


def remove_stale_staging(folder: Path) -> list[Path]:
    """Remove the staging folders in `folder` left by skyroute runs that no longer exist
    (killed before they could clean up); returns what was removed."""
    removed = []
    try:
        entries = list(folder.iterdir())
    except OSError:
        return removed
    for p in entries:
        m = _STAGING.match(p.name)
        if m and p.is_dir() and not p.is_symlink() and not _alive(int(m.group(1))):
            shutil.rmtree(p, ignore_errors=True)
            removed.append(p)
    return removed


def _alive(pid: int) -> bool:
    """Whether a process with this id runs on this machine (unsure counts as alive)."""
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (OverflowError, OSError):  # no permission to signal it: it runs
        return True
    return True


@contextlib.contextmanager
def staged_dir(target: str | os.PathLike) -> Iterator[StagedDir]:
    """`with staged_dir(out) as out: out.write_text(...)`: committed on success only."""
    sd = StagedDir(target).open()
    try:
        yield sd
    except BaseException:
        sd.abort()
        raise
    sd.commit()
