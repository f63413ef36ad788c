"""Fitting the out-of-domain statistics of a segmenter (`skyroute train ood`).

Training windows come from the segmenter's own training distribution: synthetic scenes of
the training seeds, rendered on the fly, plus any folders of photos it was trained on. The
threshold is a quantile of the scores of validation photos only (validation seeds, plus
any held-out photo folders); test seeds and the photos that measure the check are never
used (docs/perception.md).
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

import numpy as np

from skyroute.datasets.seeds import TRAIN, VAL
from skyroute.errors import SkyrouteError
from skyroute.io.images import IMAGE_SUFFIXES, read_image
from skyroute.perception.ood import (
    QUANTILE,
    SHRINK,
    WINDOW_CELLS,
    FeatureGaussian,
    fit_gaussian,
    pick_thresholds,
    save_gaussian,
)
from skyroute.world import make_scene

#: Sides of the validation scenes that pick the thresholds (1, 4 and 16 windows).
VAL_SIZES = (128, 256, 512)


def folder_images(folders: Sequence[str | Path]) -> list[Path]:
    """Every image file in the folders (sorted; not recursive); a folder without any is an
    error.

    Examples
    --------
    >>> folder_images(["/no/such/folder"])
    Traceback (most recent call last):
    ...
    skyroute.errors.SkyrouteError: image folder not found: /no/such/folder
    """
    out = []
    for folder in folders:
        p = Path(folder)
        if not p.is_dir():
            raise SkyrouteError(f"image folder not found: {p}")
        files = sorted(f for f in p.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES)
        if not files:
            raise SkyrouteError(f"no images ({', '.join(IMAGE_SUFFIXES)}) in {p}")
        out += files
    return out


def scene_images(seeds: Iterable[int], size: int) -> Iterable[np.ndarray]:
    """Perspective photos of synthetic scenes, rendered one at a time.

    Examples
    --------
    >>> next(iter(scene_images([3], 64))).shape
    (64, 64, 3)
    """
    for seed in seeds:
        yield make_scene(int(seed), size).image


def file_images(paths: Sequence[Path]) -> Iterable[np.ndarray]:
    """The photos in image files, read one at a time.

    Examples
    --------
    >>> list(file_images([]))
    []
    """
    for p in paths:
        yield read_image(p)


def fit_ood(segmenter, *, train_seeds: Sequence[int], val_seeds: Sequence[int],
            size: int = 512, val_sizes: Sequence[int] = VAL_SIZES,
            train_folders: Sequence[str | Path] = (),
            val_folders: Sequence[str | Path] = (), shrink: float = SHRINK,
            quantile: float = QUANTILE, command: str | None = None,
            progress: Callable[[str], None] | None = None) -> tuple[FeatureGaussian, dict]:
    """Fit the statistics on training photos (scenes at `size`) and pick the thresholds on
    validation photos: the validation scenes at each of `val_sizes` (one threshold per
    size, since small photos have noisier scores) and the photos in `val_folders`.

    Returns the statistics and their model card (without the checksum, which saving adds).

    Examples
    --------
    >>> fit_ood(None, train_seeds=[150_000], val_seeds=[100_000])  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    skyroute.errors.SkyrouteError: seeds must be training (0-99999) and validation ...
    """
    say = progress or (lambda _m: None)
    bad = [s for s in train_seeds if s not in TRAIN] + [s for s in val_seeds if s not in VAL]
    if bad:
        raise SkyrouteError(f"seeds must be training ({TRAIN.start}-{TRAIN.stop - 1}) and "
                            f"validation ({VAL.start}-{VAL.stop - 1}) seeds; got {bad[:3]}")
    if not train_seeds and not train_folders:
        raise SkyrouteError("need training photos: --train-scenes > 0 or --train-images")
    if not val_seeds and not val_folders:
        raise SkyrouteError("need validation photos: --val-scenes > 0 or --val-images")
    train_files, val_files = folder_images(train_folders), folder_images(val_folders)
    t0 = time.perf_counter()
    vectors = []
    photos = itertools.chain(scene_images(train_seeds, size), file_images(train_files))
    for i, image in enumerate(photos):
        vectors.append(segmenter.features(image))
        if (i + 1) % 20 == 0:
            say(f"training features: {i + 1} photos")
    x = np.concatenate(vectors)
    mean, precision = fit_gaussian(x, shrink)
    stats = FeatureGaussian(mean=mean, precision=precision, thresholds=((1, np.inf),))
    say(f"fitted on {len(x)} windows of {len(vectors)} photos; scoring validation photos")
    photos = itertools.chain(*(scene_images(val_seeds, s) for s in val_sizes),
                             file_images(val_files))
    scored = [stats.score(segmenter.features(im)) for im in photos]
    scores = np.array([s.score for s in scored])
    windows = np.array([s.windows for s in scored])
    thresholds = pick_thresholds(scores, _bucket(windows, val_sizes), quantile)
    threshold = thresholds[-1][1]
    card = {
        "name": f"{segmenter.card.get('name') or 'segmenter'}.ood",
        "kind": "ood-statistics",
        "description": "Gaussian of the segmenter's trunk features (f4 and f3 averaged over "
                       f"{16 * WINDOW_CELLS} px windows) on its training photos; a photo's "
                       "out-of-domain score is the mean Mahalanobis distance / sqrt(D) of its "
                       "windows, held to a threshold chosen on validation photos",
        "segmenter": segmenter.card.get("name"),
        "segmenter_sha256": segmenter.card.get("sha256"),
        "window_px": 16 * WINDOW_CELLS,
        "dims": int(x.shape[1]),
        "shrink": shrink,
        "quantile": quantile,
        "threshold": threshold,
        "thresholds_by_windows": {str(k): t for k, t in thresholds},
        "train": {"synthetic_seeds": _span(train_seeds), "size": size,
                  "folders": [str(f) for f in train_folders], "photos": len(vectors),
                  "windows": int(len(x))},
        "threshold_data": {"synthetic_seeds": _span(val_seeds), "sizes": list(val_sizes),
                           "folders": [str(f) for f in val_folders],
                           "photos": int(len(scores))},
        "val_scores": {"min": float(scores.min()), "median": float(np.median(scores)),
                       "max": float(scores.max())},
        "minutes": round((time.perf_counter() - t0) / 60, 2),
        "command": command,
    }
    return FeatureGaussian(mean=mean, precision=precision, thresholds=thresholds,
                           card=card), card


def _bucket(windows: np.ndarray, sizes: Sequence[int]) -> np.ndarray:
    """Each photo's window count rounded down to that of a square scene of one of `sizes`
    (photos with fewer windows than the smallest go with the smallest)."""
    keys = np.array(sorted({(-(-s // (16 * WINDOW_CELLS))) ** 2 for s in sizes}))
    idx = np.searchsorted(keys, windows, side="right") - 1
    return keys[np.clip(idx, 0, None)]


def save_ood(stats: FeatureGaussian, path: str | Path) -> Path:
    """Write fitted statistics and their card (see `ood.save_gaussian`)."""
    return save_gaussian(path, stats.mean, stats.precision, stats.card)


def _span(seeds: Sequence[int]) -> dict | None:
    seeds = list(seeds)
    if not seeds:
        return None
    return {"count": len(seeds), "min": int(min(seeds)), "max": int(max(seeds))}
