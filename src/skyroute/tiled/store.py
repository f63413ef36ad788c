"""Disk-backed arrays in a temporary folder, mapped one band of rows at a time.

Survey-sized maps (`(K,H,W)` probabilities at 10⁸ pixels are gigabytes) live in raw files;
a caller maps only the rows it works on and unmaps them when done, so the process holds a
band, not the map. The folder is removed when the `Scratch` context ends, on errors and
SIGTERM included (the command turns SIGTERM into an exception).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from skyroute.errors import SkyrouteError


class Scratch:
    """A temporary folder of named raw arrays, all of them rows-first.

    An array of `shape = (H, *rest)` is stored row by row, so rows `r0:r1` are one
    contiguous stretch of the file; `(K,H,W)` maps are therefore stored as `(H,K,W)`
    (`full(...).transpose(1, 0, 2)` is the `(K,H,W)` view of DESIGN.md).
    """

    def __init__(self, parent: str | os.PathLike | None = None) -> None:
        self.parent = parent
        self.dir: Path | None = None
        self._arrays: dict[str, tuple[tuple[int, ...], np.dtype]] = {}

    def __enter__(self) -> Scratch:
        try:
            self.dir = Path(tempfile.mkdtemp(prefix="skyroute-tiled-", dir=self.parent))
        except OSError as e:
            raise SkyrouteError(f"cannot create a temporary folder for the tiles: "
                                f"{e.strerror or e}") from None
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self.dir is not None:
            shutil.rmtree(self.dir, ignore_errors=True)
            self.dir = None

    def path(self, name: str) -> Path:
        if self.dir is None:
            raise RuntimeError("Scratch is not open")
        return self.dir / f"{name}.raw"

    def create(self, name: str, shape: tuple[int, ...], dtype) -> None:
        """A new zero-filled array, its disk space reserved (no data is written)."""
        dtype = np.dtype(dtype)
        size = int(np.prod(shape)) * dtype.itemsize
        try:
            with open(self.path(name), "wb") as f:
                f.truncate(size)
                if size and hasattr(os, "posix_fallocate"):
                    # reserve the blocks now: a full disk is this error, not a SIGBUS later
                    os.posix_fallocate(f.fileno(), 0, size)
        except OSError as e:
            raise SkyrouteError(f"cannot create a {size / 1e9:.1f} GB temporary array in "
                                f"{self.dir}: {e.strerror or e} (set TMPDIR to a roomier "
                                "folder)") from None
        self._arrays[name] = (tuple(int(v) for v in shape), dtype)

    def __contains__(self, name: str) -> bool:
        return name in self._arrays

    def shape(self, name: str) -> tuple[int, ...]:
        return self._arrays[name][0]

    def rows(self, name: str, r0: int, r1: int, *, write: bool = False) -> np.memmap:
        """Rows `r0:r1` of an array, mapped (`write`: changes go to the file). Delete the
        result when done to unmap it."""
        shape, dtype = self._arrays[name]
        row_bytes = int(np.prod(shape[1:], dtype=np.int64)) * dtype.itemsize
        return np.memmap(self.path(name), dtype=dtype, mode="r+" if write else "r",
                         offset=r0 * row_bytes, shape=(r1 - r0, *shape[1:]))

    def full(self, name: str) -> np.memmap:
        """The whole array, mapped read-only (pages are read only when touched)."""
        shape, dtype = self._arrays[name]
        return np.memmap(self.path(name), dtype=dtype, mode="r", shape=shape)


def bands(height: int, band: int) -> list[tuple[int, int]]:
    """`(r0, r1)` row bands of at most `band` rows covering `height` rows."""
    return [(r, min(r + band, height)) for r in range(0, height, band)]
