"""Colour-coded mask datasets (real labelled aerial photos), read through a mapping file.

Real labelled sets draw their classes as colours, and their classes are often coarser than
skyroute's (one "vegetation" colour for trees and grass). A mapping file says, for each
colour, which skyroute classes it may stand for; a pixel's target is then a *set* of
classes, stored as a bit mask (bit k = class id k; 0 = ignore), and the network is trained
on it with the partial-label loss (`training.losses.partial_label_loss`).

Layout::

    ROOT/[GROUP/]IMAGES/NAME.jpg    photos (.png, .jpg, .jpeg, .tif, .tiff, .bmp)
    ROOT/[GROUP/]MASKS/NAME.png     colour masks, same NAME and size (palette PNGs are fine)

A GROUP is one area (the Dubai set's `tile1` … `tile8`); split training and validation by
group, never by image, or neighbouring parts of one area leak between them. IMAGES and
MASKS are folder names from the mapping file (default `images`, `masks`).

Mapping file (TOML; `dubai` names the one shipped for ../shared/realdata/dubai)::

    name = "my-set"
    credit = "who made the photos and labels, and their licence"
    images = "images"
    masks = "masks"
    [colours]
    "#3C1098" = "building"
    "#6EC1E4" = ["road", "lane_marking"]
    "#9B9B9B" = "ignore"

A mask colour that the mapping does not list is an error naming it (say "ignore" for it).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from skyroute.classes import NAMES, NUM_CLASSES, id_of
from skyroute.datasets.folder import check_dataset_folder
from skyroute.errors import SkyrouteError
from skyroute.io.files import parse_toml
from skyroute.io.images import IMAGE_SUFFIXES, open_checked, read_image

MAPPINGS_DIR = Path(__file__).resolve().parent.parent / "mappings"
IGNORE = "ignore"


@dataclass(frozen=True)
class ColourMapping:
    """What each mask colour stands for: `sets[(r, g, b)]` is a bit mask of class ids."""

    name: str
    images: str
    masks: str
    sets: dict[tuple[int, int, int], int]
    labels: dict[tuple[int, int, int], str]  # the coarse label as written, for reports
    credit: str = ""  # whom a model trained on the set must credit (its model card says)


def _colour(key: str, where: str) -> tuple[int, int, int]:
    s = key.strip().lstrip("#")
    if len(s) != 6:
        raise SkyrouteError(f"{where}: colour {key!r} must be written #RRGGBB")
    try:
        return int(s[0:2], 16), int(s[2:4], 16), int(s[4:6], 16)
    except ValueError:
        raise SkyrouteError(f"{where}: colour {key!r} must be written #RRGGBB") from None


def read_mapping(source: str | os.PathLike) -> ColourMapping:
    """A mapping file by path, or the name of a shipped one (`dubai`).

    Examples
    --------
    >>> m = read_mapping("dubai")
    >>> m.sets[(60, 16, 152)] == 1 << id_of("building")
    True
    >>> m.sets[(155, 155, 155)]  # ignored
    0
    """
    path = Path(source)
    if not path.suffix and os.sep not in str(source) and "/" not in str(source):
        path = MAPPINGS_DIR / f"{source}.toml"
        if not path.is_file():
            known = ", ".join(sorted(p.stem for p in MAPPINGS_DIR.glob("*.toml")))
            raise SkyrouteError(f"no shipped mapping named {str(source)!r} (known: {known}); "
                                "or give a path to a .toml mapping file")
    where = str(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise SkyrouteError(f"mapping file not found: {where}") from None
    except (OSError, UnicodeDecodeError) as e:
        raise SkyrouteError(f"cannot read mapping file {where}: {e}") from None
    doc = parse_toml(text, where)
    colours = doc.get("colours")
    if not isinstance(colours, dict) or not colours:
        raise SkyrouteError(f'{where}: needs a [colours] table ("#RRGGBB" = "class")')
    sets, labels = {}, {}
    for key, value in colours.items():
        rgb = _colour(key, where)
        names = [value] if isinstance(value, str) else value
        if not isinstance(names, list) or not names or \
                not all(isinstance(n, str) for n in names):
            raise SkyrouteError(f"{where}: {key} must name a class, a list of classes or "
                                f"{IGNORE!r}, got {value!r}")
        if rgb in sets:
            raise SkyrouteError(f"{where}: colour {key} is listed twice")
        if names == [IGNORE]:
            bits = 0
        else:
            try:
                bits = sum(1 << id_of(n) for n in set(names))
            except SkyrouteError as e:
                raise SkyrouteError(f"{where}: {e}") from None
        sets[rgb], labels[rgb] = bits, "+".join(names)
    folders = {k: str(doc.get(k, k)) for k in ("images", "masks")}
    for k, v in folders.items():
        if not v or "/" in v or "\\" in v or v in (".", ".."):
            raise SkyrouteError(f"{where}: {k} must be a plain folder name, got {v!r}")
    credit = doc.get("credit", "")
    if not isinstance(credit, str):
        raise SkyrouteError(f"{where}: credit must be a string, got {credit!r}")
    return ColourMapping(str(doc.get("name", path.stem)), folders["images"], folders["masks"],
                         sets, labels, credit)


def masks_to_sets(mask: np.ndarray, mapping: ColourMapping, name: str = "mask") -> np.ndarray:
    """`(H,W)` uint16 class-set bit masks (0 = ignore) from an `(H,W,3)` uint8 colour mask.

    Examples
    --------
    >>> m = read_mapping("dubai")
    >>> mask = np.array([[[60, 16, 152], [155, 155, 155]]], np.uint8)
    >>> masks_to_sets(mask, m).tolist() == [[1 << id_of("building"), 0]]
    True
    """
    if mask.ndim != 3 or mask.shape[2] != 3 or mask.dtype != np.uint8:
        raise SkyrouteError(f"{name}: a colour mask must be (H,W,3) uint8")
    code = (mask[..., 0].astype(np.int32) << 16) | (mask[..., 1].astype(np.int32) << 8) \
        | mask[..., 2]
    keys = np.array([(r << 16) | (g << 8) | b for r, g, b in mapping.sets], np.int32)
    vals = np.array(list(mapping.sets.values()), np.uint16)
    order = np.argsort(keys)
    keys, vals = keys[order], vals[order]
    pos = np.clip(np.searchsorted(keys, code), 0, len(keys) - 1)
    known = keys[pos] == code
    if not known.all():
        bad, count = np.unique(code[~known], return_counts=True)
        top = bad[np.argsort(-count)][:3]
        listed = ", ".join(f"#{int(c):06X}" for c in top)
        raise SkyrouteError(f"{name}: {int((~known).sum())} pixels have colours the mapping "
                            f"{mapping.name!r} does not list ({listed}); map them, or to "
                            f"{IGNORE!r}")
    return vals[pos]


def sets_of_labels(labels: np.ndarray) -> np.ndarray:
    """Class ids `(H,W)` as one-class sets (the form fine labels take beside coarse ones).

    Examples
    --------
    >>> sets_of_labels(np.array([0, 2], np.uint8)).tolist()
    [1, 4]
    """
    return (np.uint16(1) << np.asarray(labels, np.uint16)).astype(np.uint16)


@dataclass(frozen=True)
class ColourMaskDataset:
    """A colour-mask dataset: `len`, `names` (GROUP/NAME), `groups`, `load(i)`."""

    root: Path
    mapping: ColourMapping
    names: tuple[str, ...]
    groups: tuple[str, ...]  # the group of each item
    image_paths: tuple[Path, ...]
    mask_paths: tuple[Path, ...]

    def __len__(self) -> int:
        return len(self.names)

    def load(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """`(image (H,W,3) uint8, class sets (H,W) uint16)`; sizes must agree."""
        image = read_image(self.image_paths[i])
        with open_checked(self.mask_paths[i], name=str(self.mask_paths[i]), what="mask") as im:
            mask = np.asarray(im.convert("RGB"), dtype=np.uint8)
        if image.shape[:2] != mask.shape[:2]:
            raise SkyrouteError(f"{self.names[i]}: image is {image.shape[1]}x{image.shape[0]} "
                                f"but its mask is {mask.shape[1]}x{mask.shape[0]}")
        return image, masks_to_sets(mask, self.mapping, str(self.mask_paths[i]))


def group_folders(root: Path, images: str) -> list[Path]:
    """The folders of a colour-mask dataset's groups: ROOT itself when it holds `images`/,
    else its sub-folders that do.

    Examples
    --------
    >>> import tempfile
    >>> root = Path(tempfile.mkdtemp())
    >>> (root / "tile1" / "images").mkdir(parents=True)
    >>> [g.name for g in group_folders(root, "images")]
    ['tile1']
    """
    if (root / images).is_dir():
        return [root]
    return sorted(p for p in root.iterdir() if p.is_dir() and (p / images).is_dir())


def open_colour_dataset(root: str | os.PathLike, mapping: str | os.PathLike | ColourMapping,
                        groups: list[str] | None = None) -> ColourMaskDataset:
    """Open a colour-mask dataset, optionally only some groups; clear errors for gaps.

    Examples
    --------
    >>> open_colour_dataset("/no/such/set", "dubai")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    skyroute.errors.SkyrouteError: ...
    """
    m = mapping if isinstance(mapping, ColourMapping) else read_mapping(mapping)
    root = Path(root)
    check_dataset_folder(root)
    found = group_folders(root, m.images)
    if not found:
        raise SkyrouteError(f"{root} has no {m.images}/ folder, nor groups holding one")
    by_name = {("." if g == root else g.name): g for g in found}
    if groups is not None:
        unknown = [g for g in groups if g not in by_name]
        if unknown:
            raise SkyrouteError(f"{root} has no group {unknown[0]!r} (groups: "
                                f"{', '.join(by_name)})")
        by_name = {g: by_name[g] for g in groups}
    names, grp, imgs, masks = [], [], [], []
    for g, folder in by_name.items():
        for p in sorted((folder / m.images).iterdir()):
            if p.suffix.lower() not in IMAGE_SUFFIXES or not p.is_file():
                continue
            mp = folder / m.masks / f"{p.stem}.png"
            if not mp.is_file():
                raise SkyrouteError(f"{p} has no mask {mp}")
            names.append(p.stem if g == "." else f"{g}/{p.stem}")
            grp.append(g)
            imgs.append(p)
            masks.append(mp)
    if not names:
        raise SkyrouteError(f"no images in {root} (looked for {', '.join(IMAGE_SUFFIXES)})")
    return ColourMaskDataset(root, m, tuple(names), tuple(grp), tuple(imgs), tuple(masks))


def coarse_groups() -> tuple[tuple[str, np.ndarray], ...]:
    """The coarse classes real labels are compared in: `(name, (K,) bool member classes)`.

    Road and lane marking are road; vegetation and tree are vegetation; building, water and
    bare ground are themselves. Sidewalk and vehicle belong to none (a prediction of them
    counts against every coarse class).

    Examples
    --------
    >>> [name for name, _ in coarse_groups()][:2]
    ['road', 'building']
    """
    spec = (("road", ("road", "lane_marking")), ("building", ("building",)),
            ("vegetation", ("vegetation", "tree")), ("water", ("water",)),
            ("bare_ground", ("bare_ground",)))
    out = []
    for name, members in spec:
        m = np.zeros(NUM_CLASSES, bool)
        m[[NAMES.index(c) for c in members]] = True
        out.append((name, m))
    return tuple(out)


def coarse_truth(sets: np.ndarray) -> np.ndarray:
    """Coarse class index of each pixel's class set: the group holding all of the set's
    classes; `len(coarse_groups())` for an ignored set or one no group holds.

    Examples
    --------
    >>> coarse_truth(np.array([1 << id_of("road"), 0], np.uint16)).tolist()
    [0, 5]
    """
    groups = coarse_groups()
    s = np.asarray(sets).astype(np.int64)
    out = np.full(s.shape, len(groups), np.int64)
    for gi, (_, members) in enumerate(groups):
        bits = sum(1 << int(k) for k in np.flatnonzero(members))
        out[(s != 0) & ((s & ~bits) == 0)] = gi
    return out


def coarse_confusion(sets: np.ndarray, pred: np.ndarray) -> np.ndarray:
    """`(G+1, G+1)` confusion of coarse classes (rows truth, columns prediction; the last
    index is "none of them"), over pixels whose set is not ignored.

    A pixel's true coarse class is the group holding all of its set's classes (a one-class
    set from synthetic labels falls in its class's group).

    Examples
    --------
    >>> road, tree = 1 << id_of("road"), 1 << id_of("tree")
    >>> sets = np.array([[road, tree, 0]], np.uint16)
    >>> pred = np.array([[id_of("lane_marking"), id_of("building"), 0]], np.uint8)
    >>> cm = coarse_confusion(sets, pred)
    >>> int(cm[0, 0]), int(cm[2, 1]), int(cm.sum())
    (1, 1, 2)
    """
    groups = coarse_groups()
    g_of_class = np.full(NUM_CLASSES, len(groups), np.int64)
    for gi, (_, members) in enumerate(groups):
        g_of_class[members] = gi
    s = np.asarray(sets).ravel()
    p = g_of_class[np.asarray(pred).astype(np.int64).ravel()]
    t = coarse_truth(s)
    keep = s != 0
    n = len(groups) + 1
    return np.bincount(t[keep] * n + p[keep], minlength=n * n).reshape(n, n)
