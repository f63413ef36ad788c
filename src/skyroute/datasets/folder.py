"""Dataset folders: the one module that knows the layout, its writer and its one reader.

Layout (`NAME` is the same in every folder)::

    classes.json            the class table (ids and names must match skyroute's)
    images/NAME.png         RGB drone image, the input (a user's own may also be .jpg,
                            .jpeg, .tif, .tiff or .bmp)
    labels/NAME.png         8-bit class ids of what is seen in the image
    # synthetic datasets add, aligned on the ground:
    ortho_images/NAME.png   top-down RGB without lean
    ortho_labels/NAME.png   top-down class ids
    ground_labels/NAME.png  class ids of the ground under everything
    occluded/NAME.png       0/255: the ground at this pixel is hidden from the camera
    heights/NAME.png        16-bit, centimetres above the ground
    scenes/NAME.json        seed, camera, style (written last: a scene is complete once it
                            exists)

A user's own drone data need only `images/`, `labels/` and `classes.json`. Every reader
(`evaluate inpaint|mask` and `train inpaint` through `Dataset.load`, training and
`evaluate segment` through `datasets.segmentation.open_folder`) goes through `read_dataset`,
so all of them list the same samples and refuse the same faults.
"""

from __future__ import annotations

import json
import os
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image

from skyroute.camera import Camera
from skyroute.classes import CLASSES, NUM_CLASSES
from skyroute.errors import SkyrouteError
from skyroute.ground import hidden_ground
from skyroute.io.atomic import atomic_path, write_text
from skyroute.io.files import parse_json
from skyroute.io.images import IMAGE_SUFFIXES, open_checked, read_image

#: The folders beside `images/` and the `Sample` field each one fills.
VIEWS = {"labels": "labels", "ortho_images": "ortho_image", "ortho_labels": "ortho_labels",
         "ground_labels": "ground_labels", "occluded": "occluded", "heights": "heights"}
#: Folders of class-id PNGs; every one is checked the same way.
LABEL_FOLDERS = ("labels", "ortho_labels", "ground_labels")
#: Pillow modes of a single-channel PNG (a colour picture of labels cannot be read back).
SINGLE_CHANNEL = ("1", "L", "P", "I", "I;16", "I;16B", "I;16L")
_WHAT = {"labels": "labels", "ortho_labels": "labels", "ground_labels": "labels",
         "occluded": "occlusion mask", "heights": "heights"}


def check_dataset_folder(root: Path) -> None:
    """A clear error unless `root` is a folder (a file there is named as such)."""
    if root.is_dir():
        return
    if root.exists():
        raise SkyrouteError(f"{root} is a file, not a dataset folder")
    raise SkyrouteError(f"dataset folder not found: {root}")


def scene_name(seed: int) -> str:
    """File stem of a synthetic scene: the seed, zero-padded so names sort by seed.

    Examples
    --------
    >>> scene_name(42), sorted([scene_name(100000), scene_name(7)])
    ('0000042', ['0000007', '0100000'])
    """
    return f"{int(seed):07d}"


def record_options(options: dict) -> dict:
    """`make_scene` options as `scenes/NAME.json` records them (tuples as lists, sorted).

    Examples
    --------
    >>> record_options({"size": 512, "gsd": (0.2, 0.3)})
    {'gsd': [0.2, 0.3], 'size': 512}
    """
    return {k: list(v) if isinstance(v, tuple) else v for k, v in sorted(options.items())}


def _save_png(path: Path, arr: np.ndarray) -> None:
    with atomic_path(path) as tmp:
        Image.fromarray(arr).save(tmp, format="PNG", compress_level=3)


def write_scene(root: str | os.PathLike, scene, name: str | None = None,
                options: dict | None = None, style_asked: str | None = None) -> str:
    """Write every view of one scene into a dataset folder; returns its name.

    `options` (the `make_scene` options used) are recorded beside the camera and seed, and
    so are the scene's style and the style asked for (`random` draws one per scene). Every
    file is written atomically and `scenes/NAME.json` last, so a reader never lists a
    half-written scene.
    """
    root = Path(root)
    name = scene_name(scene.seed) if name is None else name
    for d in ("images", *VIEWS, "scenes"):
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
        meta["options"] = record_options(options)
    write_text(root / "scenes" / f"{name}.json", json.dumps(meta, indent=2))
    return name


def _decode(path: Path, folder: str) -> np.ndarray:
    """One file of the layout as the array its folder stands for."""
    if folder in ("images", "ortho_images"):
        return read_image(path)
    with open_checked(path, name=str(path), what=_WHAT[folder]) as im:
        if im.mode not in SINGLE_CHANNEL:
            raise SkyrouteError(
                f"{path}: {folder} must be a single-channel PNG, got mode {im.mode} (a colour "
                "picture cannot be read back reliably)")
        arr = np.asarray(im.convert("L") if folder == "occluded" else im)
    if folder == "occluded":
        return arr > 127
    if folder == "heights":
        return (arr.astype(np.float32) / 100.0).astype(np.float32)
    if arr.size and int(arr.max()) >= NUM_CLASSES:  # a PNG holds no negative values
        raise SkyrouteError(f"{path}: class id {int(arr.max())} in {folder}; ids must be "
                            f"< {NUM_CLASSES}")
    return arr.astype(np.uint8)


@dataclass(frozen=True, eq=False)
class Sample:
    """One dataset item with the field names of `skyroute.world.Scene`; views a
    dataset lacks are `None` (`camera`, `seed` and `style` too, for users' own data)."""

    name: str
    image: np.ndarray
    labels: np.ndarray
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

        return hidden_ground(self.occluded, self.ground_labels)


@dataclass(frozen=True)
class Dataset:
    """A dataset folder, listed and checked once by `read_dataset`: `len(ds)`, `ds.names`,
    `ds.load(i) -> Sample`, `ds.pair(i, target) -> (image, labels)`, `ds.view(i, folder)`,
    `ds.seeds()`."""

    root: Path
    names: tuple[str, ...]
    image_paths: tuple[Path, ...]

    def __len__(self) -> int:
        return len(self.names)

    def __iter__(self) -> Iterator[Sample]:
        for i in range(len(self)):
            yield self.load(i)

    def _image_size(self, i: int) -> tuple[int, int]:
        path = self.image_paths[i]
        with open_checked(path, name=str(path)) as im:
            return im.height, im.width

    def view(self, i: int, folder: str) -> np.ndarray | None:
        """Sample `i` of one folder of the layout (`images` or a key of `VIEWS`), decoded:
        RGB `uint8 (H,W,3)`, class ids `uint8 (H,W)`, `occluded` bool, `heights` float32
        metres; `None` where the folder lacks it. Every view must have the image's size."""
        if folder == "images":
            return read_image(self.image_paths[i])
        if folder not in VIEWS:
            raise SkyrouteError(f"unknown dataset folder {folder!r}; known: images, "
                                f"{', '.join(VIEWS)}")
        path = self.root / folder / f"{self.names[i]}.png"
        if not path.is_file():
            return None
        arr, size = _decode(path, folder), self._image_size(i)
        if arr.shape[:2] != size:
            (h, w), (ih, iw) = arr.shape[:2], size
            raise SkyrouteError(f"{path} is {w}x{h} but its image is {iw}x{ih}; every view "
                                "must have the image's size")
        return arr

    def pair(self, i: int, target: str = "labels") -> tuple[np.ndarray, np.ndarray]:
        """`(image (H,W,3) uint8, class ids (H,W) uint8)` of sample `i`, the ids read from
        the label folder `target` (`labels` or `ground_labels`, say)."""
        if target not in LABEL_FOLDERS:
            raise SkyrouteError(f"unknown label folder {target!r}; known: "
                                f"{', '.join(LABEL_FOLDERS)}")
        image = self.view(i, "images")
        return image, self.required(i, target)

    def required(self, i: int, folder: str) -> np.ndarray:
        """`view(i, folder)`, with a clear error where the folder lacks it."""
        arr = self.view(i, folder)
        if arr is None:
            raise SkyrouteError(f"{self.root}: {folder}/{self.names[i]}.png is missing (a "
                                "synthetic dataset from 'skyroute dataset make' has it)")
        return arr

    def load(self, i: int) -> Sample:
        """Sample `i` with every view the folder holds, its camera, seed and style."""
        image, labels = self.pair(i)
        views = {field: self.view(i, folder) for folder, field in VIEWS.items()
                 if folder != "labels"}
        scene = self._scene(i)
        seed, camera, style = scene if scene is not None else (None, None, None)
        return Sample(name=self.names[i], image=image, labels=labels, camera=camera,
                      seed=seed, style=style, **views)

    def _scene(self, i: int) -> tuple[int, Camera | None, str] | None:
        """`(seed, camera, style)` from `scenes/NAME.json`; `None` without one."""
        path = self.root / "scenes" / f"{self.names[i]}.json"
        if not path.is_file():
            return None
        try:
            meta = json.loads(path.read_text())
            seed = int(meta["seed"])
            camera = Camera.from_dict(meta["camera"]) if "camera" in meta else None
            style = str(meta.get("style", "classic"))  # scenes made before styles: classic
        except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError,
                AttributeError, RecursionError) as e:
            raise SkyrouteError(f"{path}: not a readable scene record ({e})") from None
        return seed, camera, style

    def seeds(self) -> list[int] | None:
        """The scene seeds in the order of `names`, read from `scenes/NAME.json` without
        loading any image; `None` for a folder without `scenes/` (users' own data)."""
        if not (self.root / "scenes").is_dir():
            return None
        out = []
        for i in range(len(self)):
            scene = self._scene(i)
            if scene is None:  # listed as complete, gone since
                raise SkyrouteError(f"{self.root}: scenes/{self.names[i]}.json is missing")
            out.append(scene[0])
        return out


def read_dataset(root: str | os.PathLike, *, need: tuple[str, ...] = ()) -> Dataset:
    """Open and check a dataset folder (synthetic, or a user's own images/ + labels/ +
    classes.json).

    Parameters
    ----------
    root : str or os.PathLike
        The dataset folder.
    need : tuple of str
        Folders that every sample must have besides `images/` and `labels/` (for example
        `("ground_labels",)` for the amodal network's targets).

    Returns
    -------
    Dataset
        The samples in the order of their names: every file in `images/` with an image
        suffix (`IMAGE_SUFFIXES`, any case) except hidden ones (the temporary files of
        atomic writes); where `scenes/` exists, only the complete scenes (those with
        `scenes/NAME.json`, written last).

    Raises
    ------
    SkyrouteError
        A missing folder, a `classes.json` that disagrees with skyroute's table, no
        images, two images of one name, or an image without its `labels/NAME.png` (or a
        `need` file). Faults inside a file (colour labels, ids out of range, sizes that
        differ) are found when the sample is read.

    Examples
    --------
    >>> import shutil, tempfile
    >>> from skyroute.classes import classes_json
    >>> from skyroute.io.images import write_png
    >>> root = Path(tempfile.mkdtemp())
    >>> for d in ("images", "labels"):
    ...     (root / d).mkdir()
    >>> _ = (root / "classes.json").write_text(classes_json())
    >>> write_png(root / "images" / "a.png", np.zeros((32, 32, 3), np.uint8))
    >>> write_png(root / "labels" / "a.png", np.zeros((32, 32), np.uint8))
    >>> ds = read_dataset(root)
    >>> ds.names, ds.seeds(), ds.load(0).labels.shape, ds.load(0).camera
    (('a',), None, (32, 32), None)
    >>> shutil.rmtree(root)
    """
    root = Path(root)
    check_dataset_folder(root)
    need = tuple(dict.fromkeys(("labels", *need)))
    for d in ("images", *need):
        if not (root / d).is_dir():
            raise SkyrouteError(f"dataset {root} has no {d}/ folder (see docs/world.md)")
    check_classes_file(root / "classes.json")
    images = sorted((p for p in (root / "images").iterdir()
                     if p.suffix.lower() in IMAGE_SUFFIXES and not p.name.startswith(".")
                     and p.is_file()), key=lambda p: (p.stem, p.suffix))
    if not images:
        raise SkyrouteError(f"no images in {root / 'images'} (looked for "
                            f"{', '.join(IMAGE_SUFFIXES)})")
    twice = [s for s, n in Counter(p.stem for p in images).items() if n > 1]
    if twice:
        raise SkyrouteError(f"{root / 'images'} holds two images named {min(twice)} (with "
                            "different suffixes)")
    if (root / "scenes").is_dir():  # synthetic: only complete scenes
        images = [p for p in images if (root / "scenes" / f"{p.stem}.json").is_file()]
        if not images:
            raise SkyrouteError(f"dataset {root} holds no complete scene (no images/NAME "
                                "with its scenes/NAME.json): re-run 'skyroute dataset make'")
    for d in need:
        missing = [p.stem for p in images if not (root / d / f"{p.stem}.png").is_file()]
        if missing:
            more = f" and {len(missing) - 3} more" if len(missing) > 3 else ""
            raise SkyrouteError(f"{len(missing)} image(s) in {root} have no {d}/NAME.png: "
                                f"{', '.join(missing[:3])}{more}")
    return Dataset(root, tuple(p.stem for p in images), tuple(images))


def check_classes_file(path: str | os.PathLike) -> None:
    """A dataset's `classes.json` must agree with skyroute's class table (a subset of it is
    fine): the check `read_dataset` makes of every dataset folder."""
    path = Path(path)
    if not path.is_file():
        raise SkyrouteError(f"dataset has no classes.json: {path} (see docs/world.md)")
    try:
        text = path.read_text()
    except (UnicodeDecodeError, OSError) as e:
        raise SkyrouteError(f"{path} is not valid JSON: {e}") from None
    table = parse_json(text, str(path))
    rows = table.get("classes") if isinstance(table, dict) else None
    if not isinstance(rows, list) or not rows:
        raise SkyrouteError(f'{path} must hold {{"classes": [{{"id": .., "name": ..}}, ...]}}')
    for row in rows:
        try:
            cid, name = int(row["id"]), str(row["name"])
        except (KeyError, TypeError, ValueError):
            raise SkyrouteError(f"{path}: bad class entry {row!r}") from None
        if not 0 <= cid < NUM_CLASSES or CLASSES[cid].name != name:
            known = ", ".join(f"{c.id}={c.name}" for c in CLASSES)
            raise SkyrouteError(
                f"{path}: class {cid}={name!r} does not match skyroute's table ({known}); "
                "relabel the dataset to these ids")
