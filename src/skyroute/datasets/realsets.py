"""Several real labelled sets in one training run, each split by its own groups.

Why. Real photos come in sets that label different things (the Dubai tiles label five
coarse classes, the HOT tiles only buildings) and are of very different sizes (45 Dubai
images against 1,700 HOT tiles). Drawn image by image, the large set would drown the small
one; so every real crop first draws a set, then an image of it. Each set validates on its
own groups and is scored apart (`coarse mIoU` per set), so a gain on one set cannot hide a
loss on another.

Layout: one colour-mask dataset per set (`colourmasks`: `ROOT/GROUP/IMAGES/NAME.jpg` and
`ROOT/GROUP/MASKS/NAME.png`, read with the set's mapping file), given as a list of roots
and one mapping per root; group names are unique across the sets, so a list of groups says
which set each comes from. A sample is `(image (H,W,3) uint8, class sets (H,W) uint16,
None)`.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from skyroute.classes import NAMES, NUM_CLASSES
from skyroute.datasets.colourmasks import group_folders, open_colour_dataset, read_mapping
from skyroute.errors import SkyrouteError

Sample = tuple[np.ndarray, np.ndarray, None]  # image, class sets, no hidden mask


@dataclass
class RealSet:
    """One real set: its name (the mapping's), the samples that train and that validate."""

    name: str
    root: str
    mapping: str
    groups: list[str]
    val_groups: list[str]
    credit: str = ""
    train: list[Sample] = field(default_factory=list)
    val: list[Sample] = field(default_factory=list)

    def summary(self) -> dict:
        return {"data": self.root, "mapping": self.mapping, "groups": self.groups,
                "val_groups": self.val_groups, "train_images": len(self.train),
                "val_images": len(self.val), "credit": self.credit}


def _as_list(value: str | os.PathLike | list | None) -> list[str]:
    if value is None:
        return []
    if isinstance(value, list | tuple):
        return [str(v) for v in value]
    return [v for v in str(value).split(",") if v]


def split_real_groups(roots: list[str], mappings: list[str], groups: list[str],
                      val_groups: list[str]) -> list[RealSet]:
    """Give each group name to the set that has it (group names must be unique across the
    sets); refuse a group in no set, or one that both trains and validates.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> for g in ("a/t1", "a/t2", "b/x"):
    ...     (d / g / "images").mkdir(parents=True)
    >>> sets = split_real_groups([str(d / "a"), str(d / "b")], ["dubai", "hot"],
    ...                          ["t1", "x"], ["t2"])
    >>> [(s.name, s.groups, s.val_groups) for s in sets]
    [('dubai', ['t1'], ['t2']), ('hot', ['x'], [])]
    """
    if len(mappings) == 1 and len(roots) > 1:
        mappings = mappings * len(roots)
    if len(mappings) != len(roots):
        raise SkyrouteError(f"give one mapping per real set: {len(roots)} sets, "
                            f"{len(mappings)} mappings")
    overlap = set(groups) & set(val_groups)
    if overlap:
        raise SkyrouteError(f"real group {sorted(overlap)[0]!r} both trains and validates")
    sets, owner = [], {}
    for root, mapping in zip(roots, mappings, strict=True):
        m = read_mapping(mapping)
        if not Path(root).is_dir():
            raise SkyrouteError(f"real set {root} is not a folder")
        names = [g.name for g in group_folders(Path(root), m.images)]
        for g in names:
            if g in owner:
                raise SkyrouteError(f"group {g!r} is in both {owner[g]} and {root}")
            owner[g] = root
        sets.append(RealSet(m.name, root, mapping, [g for g in groups if g in names],
                            [g for g in val_groups if g in names], m.credit))
    unknown = [g for g in groups + val_groups if g not in owner]
    if unknown:
        raise SkyrouteError(f"no real set has a group {unknown[0]!r}")
    return sets


def open_real_sets(real: str | os.PathLike | list, mapping: str | os.PathLike | list,
                   groups: list[str] | None, val_groups: list[str] | None,
                   amodal: bool = False, progress: bool = True) -> list[RealSet]:
    """Load every real set's training and validation samples (see the module docstring).
    `amodal`: targets for the ground under everything (under a canopy anything but a
    building may lie; canopy pixels are not scored).

    Examples
    --------
    >>> open_real_sets("/no/such/set", "dubai", ["tile1"], [])
    Traceback (most recent call last):
    ...
    skyroute.errors.SkyrouteError: real set /no/such/set is not a folder
    """
    sets = split_real_groups(_as_list(real), _as_list(mapping), list(groups or []),
                             list(val_groups or []))
    tree = np.uint16(1 << NAMES.index("tree"))
    for s in sets:
        for which, names in (("train", s.groups), ("val", s.val_groups)):
            if not names:
                continue
            ds = open_colour_dataset(s.root, s.mapping, names)
            samples = [(*ds.load(i), None) for i in
                       tqdm(range(len(ds)), desc=f"loading {s.name} ({which})",
                            disable=not progress, file=sys.stderr, mininterval=2.0,
                            leave=False)]
            if amodal and which == "train":
                samples = [(im, under_canopy(st), None) for im, st, _ in samples]
            elif amodal:
                samples = [(im, np.where(st & tree, np.uint16(0), st), None)
                           for im, st, _ in samples]
            setattr(s, which, samples)
    return [s for s in sets if s.train or s.val]


def under_canopy(sets: np.ndarray) -> np.ndarray:
    """Class sets of real labels as targets for the ground under everything (amodal): a set
    that allows a tree allows every class but building there, since the camera saw the
    canopy, not what is under it. Other labels are ground the camera saw, kept as they are.

    Examples
    --------
    >>> from skyroute.classes import id_of
    >>> s = under_canopy(np.array([1 << id_of("tree")], np.uint16))
    >>> bool(s[0] >> id_of("road") & 1), bool(s[0] >> id_of("building") & 1)
    (True, False)
    """
    tree = 1 << NAMES.index("tree")
    anything = (1 << NUM_CLASSES) - 1 - (1 << NAMES.index("building"))
    st = np.asarray(sets, np.uint16)
    return np.where(st & tree, np.uint16(anything), st).astype(np.uint16)


def draw_real(rng: np.random.Generator, sets: list[RealSet], n: int) -> list[Sample]:
    """`n` training samples: a set drawn uniformly among those that train, then an image.

    Examples
    --------
    >>> a = RealSet("a", "", "", ["g"], [], train=[("a", 0, None)] * 100)
    >>> b = RealSet("b", "", "", ["h"], [], train=[("b", 0, None)])
    >>> picks = draw_real(np.random.default_rng(0), [a, b], 1000)
    >>> 400 < sum(p[0] == "b" for p in picks) < 600
    True
    """
    training = [s for s in sets if s.train]
    out = []
    for si in rng.integers(0, len(training), n):
        s = training[int(si)]
        out.append(s.train[int(rng.integers(0, len(s.train)))])
    return out
