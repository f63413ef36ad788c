"""Segmentation datasets: the documented folder layout, read for training and evaluation.

Layout (the one `skyroute dataset make` writes, and the one a user's own drone data uses)::

    DIR/classes.json        the class table (ids and names must match skyroute's)
    DIR/images/NAME.png     RGB photos (.png, .jpg, .jpeg, .tif, .tiff or .bmp)
    DIR/labels/NAME.png     8-bit class ids, same size as the image, same NAME
    DIR/scenes/NAME.json    optional: synthetic-scene metadata (its "seed" is reported)
    DIR/ground_labels/, DIR/occluded/   synthetic only: the ground under everything and
                            where it is hidden (the amodal network's targets, `target=`)

Only images and one label folder are read here, so the reader works on any dataset in that
layout.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from skyroute.classes import NUM_CLASSES, check_classes_file
from skyroute.errors import SkyrouteError
from skyroute.io.images import open_checked

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp")


def read_image(path: str | os.PathLike) -> np.ndarray:
    """An image file as `(H,W,3)` uint8 RGB (grayscale, palette and RGBA are converted)."""
    with open_checked(path, name=str(path)) as im:
        return np.asarray(im.convert("RGB"), dtype=np.uint8).copy()


def read_labels(path: str | os.PathLike) -> np.ndarray:
    """A label PNG as `(H,W)` uint8 class ids; RGB colour pictures are refused."""
    with open_checked(path, name=str(path), what="labels") as im:
        if im.mode not in ("L", "P", "I", "I;16", "1"):
            raise SkyrouteError(
                f"labels {path} must be a single-channel PNG of class ids, got mode "
                f"{im.mode} (a colour picture of labels cannot be read back reliably)"
            )
        arr = np.asarray(im)
    if arr.size and int(arr.max()) >= NUM_CLASSES:
        raise SkyrouteError(
            f"labels {path} hold class id {int(arr.max())}; ids must be < {NUM_CLASSES}"
        )
    return arr.astype(np.uint8)


#: Label folders a network can be trained on: what the camera sees, or the ground under it.
TARGETS = ("labels", "ground_labels")


@dataclass(frozen=True)
class SegmentationFolder:
    """A dataset folder: `len`, `names`, `load(i) -> (image, labels)`, `seeds()`.

    `target` names the label folder read by `load`: "labels" (what the camera sees) or
    "ground_labels" (the ground under everything, synthetic datasets only).
    """

    root: Path
    names: tuple[str, ...]
    image_paths: tuple[Path, ...]
    target: str = "labels"

    def __len__(self) -> int:
        return len(self.names)

    def label_path(self, i: int) -> Path:
        return self.root / self.target / f"{self.names[i]}.png"

    def load_occluded(self, i: int) -> np.ndarray:
        """`(H,W)` bool: where the camera cannot see the ground (synthetic datasets)."""
        path = self.root / "occluded" / f"{self.names[i]}.png"
        with open_checked(path, name=str(path), what="occlusion mask") as im:
            return np.asarray(im.convert("L")) > 127

    def load(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """`(image (H,W,3) uint8, labels (H,W) uint8)`; sizes must agree."""
        image = read_image(self.image_paths[i])
        labels = read_labels(self.label_path(i))
        if image.shape[:2] != labels.shape:
            raise SkyrouteError(
                f"{self.names[i]}: image is {image.shape[1]}x{image.shape[0]} but labels are "
                f"{labels.shape[1]}x{labels.shape[0]}"
            )
        return image, labels

    def seeds(self) -> list[int] | None:
        """Scene seeds from `scenes/NAME.json` when every sample has one (synthetic data)."""
        seeds = []
        for name in self.names:
            p = self.root / "scenes" / f"{name}.json"
            try:
                seeds.append(int(json.loads(p.read_text())["seed"]))
            except (OSError, ValueError, KeyError, TypeError):
                return None
        return seeds


def open_folder(path: str | os.PathLike, target: str = "labels") -> SegmentationFolder:
    """Open and check a dataset folder; clear errors for anything missing.

    `target` is the label folder to read (`TARGETS`); "ground_labels" needs a synthetic
    dataset (`skyroute dataset make`).
    """
    if target not in TARGETS:
        raise SkyrouteError(f"unknown label target {target!r}; known: {', '.join(TARGETS)}")
    root = Path(path)
    if not root.is_dir():
        raise SkyrouteError(f"dataset folder not found: {root}")
    check_classes_file(root / "classes.json")
    img_dir, lab_dir = root / "images", root / target
    for d in (img_dir, lab_dir):
        if not d.is_dir():
            raise SkyrouteError(f"dataset {root} has no {d.name}/ folder")
    images = sorted(
        p for p in img_dir.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()
    )
    if not images:
        raise SkyrouteError(f"no images in {img_dir} (looked for {', '.join(IMAGE_SUFFIXES)})")
    stems = [p.stem for p in images]
    if len(set(stems)) != len(stems):
        raise SkyrouteError(f"{img_dir} holds two images with the same name and another suffix")
    missing = [s for s in stems if not (lab_dir / f"{s}.png").is_file()]
    if missing:
        more = f" and {len(missing) - 3} more" if len(missing) > 3 else ""
        raise SkyrouteError(
            f"{len(missing)} image(s) have no {target}/NAME.png: {', '.join(missing[:3])}{more}"
        )
    return SegmentationFolder(root, tuple(stems), tuple(images), target)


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
        out = []
        for f in self.folders:
            s = f.seeds()
            if s is None:
                return None
            out += s
        return out


def open_folders(paths: str | os.PathLike | list, target: str = "labels") -> FolderUnion:
    """`open_folder` for one path or a list of them, read as one dataset."""
    items = [paths] if isinstance(paths, str | os.PathLike) else list(paths)
    if not items:
        raise SkyrouteError("no dataset folder given")
    return FolderUnion(tuple(open_folder(p, target) for p in items))
