"""Dataset folders as training pairs: `(image, labels)` read from one label folder.

The layout, its listing and its checks belong to `skyroute.datasets.folder` (the one
reader); this is the training-side view over it: which label folder is the target, and
several folders read as one.

Layout: the dataset folder of `datasets.folder` (`images/NAME.png`, `labels/NAME.png`,
`classes.json`; synthetic folders add `ground_labels/`, `occluded/` and `scenes/`). A pair
is `(images/NAME, TARGET/NAME)`, TARGET one of `TARGETS`; the hidden mask is
`occluded/NAME` and the seeds come from `scenes/NAME.json`.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from skyroute.datasets.folder import Dataset, read_dataset
from skyroute.errors import SkyrouteError

#: Label folders a network can be trained on: what the camera sees, or the ground under it.
TARGETS = ("labels", "ground_labels")


@dataclass(frozen=True)
class SegmentationFolder:
    """A dataset folder read for training: `len`, `names`, `load(i) -> (image, labels)`,
    `load_occluded(i)`, `seeds()`.

    `target` names the label folder read by `load`: "labels" (what the camera sees) or
    "ground_labels" (the ground under everything, synthetic datasets only).
    """

    data: Dataset
    target: str = "labels"

    @property
    def root(self) -> Path:
        return self.data.root

    @property
    def names(self) -> tuple[str, ...]:
        return self.data.names

    def __len__(self) -> int:
        return len(self.data)

    def load(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """`(image (H,W,3) uint8, labels (H,W) uint8)`; sizes must agree."""
        return self.data.pair(i, self.target)

    def load_occluded(self, i: int) -> np.ndarray:
        """`(H,W)` bool: where the camera cannot see the ground (synthetic datasets)."""
        return self.data.required(i, "occluded")

    def seeds(self) -> list[int] | None:
        """Scene seeds from `scenes/NAME.json` (synthetic data), else `None`."""
        return self.data.seeds()


def open_folder(path: str | os.PathLike, target: str = "labels") -> SegmentationFolder:
    """Open and check a dataset folder (`datasets.read_dataset`) to train on `target`.

    `target` is the label folder to read (`TARGETS`); "ground_labels" needs a synthetic
    dataset (`skyroute dataset make`).

    Examples
    --------
    >>> import tempfile
    >>> from skyroute.world.dataset import make_dataset
    >>> root = tempfile.mkdtemp()
    >>> _ = make_dataset(root, [3, 1], size=32, progress=False)
    >>> folder = open_folder(root, "ground_labels")
    >>> len(folder), folder.seeds(), folder.load(0)[1].shape
    (2, [1, 3], (32, 32))
    >>> open_folder(root, "heights")
    Traceback (most recent call last):
    ...
    skyroute.errors.SkyrouteError: unknown label target 'heights'; known: labels, ground_labels
    """
    if target not in TARGETS:
        raise SkyrouteError(f"unknown label target {target!r}; known: {', '.join(TARGETS)}")
    return SegmentationFolder(read_dataset(path, need=(target,)), target)


@dataclass(frozen=True)
class FolderUnion:
    """Several dataset folders read as one (for example the classic city and a randomised
    one): the same `len`, `names`, `load`, `load_occluded` and `seeds` as one folder."""

    folders: tuple[SegmentationFolder, ...]

    def _at(self, i: int) -> tuple[SegmentationFolder, int]:
        for f in self.folders:
            if i < len(f):
                return f, i
            i -= len(f)
        raise IndexError(i)

    def __len__(self) -> int:
        return sum(len(f) for f in self.folders)

    @property
    def names(self) -> tuple[str, ...]:
        if len(self.folders) == 1:
            return self.folders[0].names
        return tuple(f"{f.root.name}/{n}" for f in self.folders for n in f.names)

    def load(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        f, j = self._at(i)
        return f.load(j)

    def load_occluded(self, i: int) -> np.ndarray:
        f, j = self._at(i)
        return f.load_occluded(j)

    def seeds(self) -> list[int] | None:
        """Every folder's seeds in turn; `None` when any folder has none."""
        out = []
        for f in self.folders:
            s = f.seeds()
            if s is None:
                return None
            out += s
        return out


def open_folders(paths: str | os.PathLike | list, target: str = "labels") -> FolderUnion:
    """`open_folder` for one path or a list of them, read as one dataset.

    Examples
    --------
    >>> open_folders([])
    Traceback (most recent call last):
    ...
    skyroute.errors.SkyrouteError: no dataset folder given
    """
    items = [paths] if isinstance(paths, str | os.PathLike) else list(paths)
    if not items:
        raise SkyrouteError("no dataset folder given")
    return FolderUnion(tuple(open_folder(p, target) for p in items))
