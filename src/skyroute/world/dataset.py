"""Dataset folders: write synthetic scenes as PNG + JSON, read them (or users' own data) back.

Layout (`NAME` is the same in every folder)::

    classes.json            the class table (ids and names must match skyroute's)
    images/NAME.png         RGB drone image (the input)
    labels/NAME.png         8-bit class ids of what is seen in the image
    # synthetic datasets add, aligned on the ground:
    ortho_images/NAME.png   top-down RGB without lean
    ortho_labels/NAME.png   top-down class ids
    ground_labels/NAME.png  class ids of the ground under everything
    occluded/NAME.png       0/255: the ground at this pixel is hidden from the camera
    heights/NAME.png        16-bit, centimetres above the ground
    scenes/NAME.json        camera, seed, style (written last: a scene is complete once it exists)

Users' own drone data need only `images/`, `labels/` and `classes.json`.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image

from skyroute.classes import NUM_CLASSES, check_classes_file, classes_json
from skyroute.errors import SkyrouteError
from skyroute.io.atomic import atomic_path, write_text
from skyroute.world.camera import Camera

VIEWS_RGB = ("images", "ortho_images")
VIEWS_LABEL = ("labels", "ortho_labels", "ground_labels")
OPTIONAL = ("ortho_images", "ortho_labels", "ground_labels", "occluded", "heights")
FIELD_OF = {"images": "image", "labels": "labels", "ortho_images": "ortho_image",
            "ortho_labels": "ortho_labels", "ground_labels": "ground_labels",
            "occluded": "occluded", "heights": "heights"}


def scene_name(seed: int) -> str:
    """File stem of a synthetic scene: the seed, zero-padded so names sort by seed."""
    return f"{int(seed):07d}"


def _save_png(path: Path, arr: np.ndarray) -> None:
    with atomic_path(path) as tmp:
        Image.fromarray(arr).save(tmp, format="PNG", compress_level=3)


def _jsonable(options: dict) -> dict:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in sorted(options.items())}


def write_scene(root: str | os.PathLike, scene, name: str | None = None,
                options: dict | None = None, style_asked: str | None = None) -> str:
    """Write every view of one scene into a dataset folder; returns its name. `options`
    (the make_scene options used) are recorded beside the camera and seed, and so are the
    scene's style and the style asked for (`random` draws one per scene)."""
    root = Path(root)
    name = scene_name(scene.seed) if name is None else name
    for d in ("images", "labels", *OPTIONAL, "scenes"):
        (root / d).mkdir(parents=True, exist_ok=True)
    _save_png(root / "images" / f"{name}.png", scene.image)
    _save_png(root / "labels" / f"{name}.png", scene.labels)
    _save_png(root / "ortho_images" / f"{name}.png", scene.ortho_image)
    _save_png(root / "ortho_labels" / f"{name}.png", scene.ortho_labels)
    _save_png(root / "ground_labels" / f"{name}.png", scene.ground_labels)
    _save_png(root / "occluded" / f"{name}.png", scene.occluded.astype(np.uint8) * 255)
    cm = np.clip(np.rint(np.asarray(scene.heights, np.float64) * 100), 0, 65535)
    _save_png(root / "heights" / f"{name}.png", cm.astype(np.uint16))
    meta = {"name": name, "seed": int(scene.seed), "camera": scene.camera.to_dict(),
            "style": scene.style, "style_asked": style_asked or scene.style}
    if options:
        meta["options"] = _jsonable(options)
    write_text(root / "scenes" / f"{name}.json", json.dumps(meta, indent=2))
    return name


def make_dataset(out: str | os.PathLike, seeds: Iterable[int], size: int = 512,
                 progress: bool = True, style: str = "classic", **options) -> list[str]:
    """Render and write the scenes of `seeds` in `style` (see `make_scene`); scenes
    already complete with the same size, options and style are kept (resumable).

    Writes `classes.json` first and `dataset.json` (seeds, size, style, options) when
    done.
    """
    from tqdm import tqdm

    from skyroute.io.files import make_folder
    from skyroute.world.scene import make_scene
    from skyroute.world.style import check_style

    check_style(style)
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise SkyrouteError("count must be >= 1")
    out = make_folder(out, "dataset folder")
    write_text(out / "classes.json", classes_json())
    names = []
    for s in tqdm(seeds, desc=f"scenes → {out}", unit="scene", disable=not progress):
        name = scene_name(s)
        meta_path = out / "scenes" / f"{name}.json"
        if meta_path.exists():
            try:
                meta = json.loads(meta_path.read_text())
                if (meta.get("seed") == s and meta["camera"]["size"] == size
                        and meta.get("options", {}) == _jsonable(options)
                        and meta.get("style_asked", "classic") == style):
                    names.append(name)
                    continue
            except (ValueError, KeyError):
                pass
        write_scene(out, make_scene(s, size, style=style, **options), name, options, style)
        names.append(name)
    manifest = {"seeds": [seeds[0], seeds[-1]], "count": len(seeds), "size": size,
                "style": style, "options": _jsonable(options)}
    write_text(out / "dataset.json", json.dumps(manifest, indent=2))
    return names


@dataclass(frozen=True, eq=False)
class Sample:
    """One dataset item with the field names of `skyroute.world.Scene`; views a
    dataset lacks are `None` (`camera` and `seed` too, for users' own data)."""

    name: str
    image: np.ndarray
    labels: np.ndarray | None
    ortho_image: np.ndarray | None = None
    ortho_labels: np.ndarray | None = None
    ground_labels: np.ndarray | None = None
    occluded: np.ndarray | None = None
    heights: np.ndarray | None = None
    camera: Camera | None = None
    seed: int | None = None
    style: str | None = None

    @property
    def hidden_ground(self) -> np.ndarray | None:
        if self.occluded is None or self.ground_labels is None:
            return None
        from skyroute.ground import hidden_ground

        return hidden_ground(self.occluded, self.ground_labels)


class Dataset:
    """A dataset folder: `len(ds)`, `ds.names`, `ds.load(i) -> Sample`."""

    def __init__(self, root: str | os.PathLike):
        self.root = Path(root)
        if not (self.root / "images").is_dir():
            raise SkyrouteError(f"{self.root}: no images/ folder (see docs/world.md)")
        check_classes_file(self.root / "classes.json")
        names = sorted(p.stem for p in (self.root / "images").glob("*.png")
                       if not p.name.startswith("."))  # skip temp files of atomic writes
        if (self.root / "scenes").is_dir():  # synthetic: only complete scenes
            done = {p.stem for p in (self.root / "scenes").glob("*.json")}
            names = [n for n in names if n in done]
        self.names: list[str] = names

    def __len__(self) -> int:
        return len(self.names)

    def _read(self, folder: str, name: str) -> np.ndarray | None:
        path = self.root / folder / f"{name}.png"
        if not path.exists():
            return None
        from skyroute.io.images import open_checked

        with open_checked(path, name=str(path)) as im:
            if folder in VIEWS_RGB:
                return np.asarray(im.convert("RGB"))
            arr = np.asarray(im)
        if folder == "occluded":
            return arr > 127
        if folder == "heights":
            return (arr.astype(np.float32) / 100.0).astype(np.float32)
        if arr.ndim != 2:
            raise SkyrouteError(f"{path}: label PNGs must be single-channel class ids")
        return arr.astype(np.uint8)

    def load(self, i: int) -> Sample:
        """Read the `i`-th sample (all views present in the folder)."""
        name = self.names[i]
        views = {FIELD_OF[f]: self._read(f, name) for f in ("images", "labels", *OPTIONAL)}
        if views["image"] is None:
            raise SkyrouteError(f"{self.root}: images/{name}.png is missing")
        for key, arr in views.items():
            if arr is not None and arr.shape[:2] != views["image"].shape[:2]:
                raise SkyrouteError(f"{self.root}: {key} of {name} has shape {arr.shape[:2]}, "
                                    f"image has {views['image'].shape[:2]}")
        lab = views["labels"]
        if lab is not None and lab.size and int(lab.max()) >= NUM_CLASSES:
            raise SkyrouteError(f"{self.root}: labels/{name}.png has id {int(lab.max())}, "
                                f"ids must be < {NUM_CLASSES}")
        camera = seed = style = None
        meta_path = self.root / "scenes" / f"{name}.json"
        if meta_path.exists():
            meta = json.loads(meta_path.read_text())
            camera = Camera.from_dict(meta["camera"])
            seed = int(meta["seed"])
            style = str(meta.get("style", "classic"))  # scenes made before styles: classic
        return Sample(name=name, camera=camera, seed=seed, style=style, **views)

    def __iter__(self):
        for i in range(len(self)):
            yield self.load(i)

    def seeds(self) -> list[int]:
        """The scene seeds, in the order of `names` (read from scenes/NAME.json without
        loading any image); users' own data has none."""
        out = []
        for name in self.names:
            path = self.root / "scenes" / f"{name}.json"
            if not path.exists():
                continue
            try:
                out.append(int(json.loads(path.read_text())["seed"]))
            except (OSError, ValueError, KeyError, TypeError) as e:
                raise SkyrouteError(f"{path}: no readable seed ({e})") from None
        return out


def read_dataset(root: str | os.PathLike) -> Dataset:
    """Open a dataset folder (synthetic or a user's own images/ + labels/ + classes.json)."""
    return Dataset(root)
