"""Where may a road be hidden? The paper's automated mask, manual masks, random training masks.

The automated mask follows Sharma & Tokekar (2021), Sec. III-A: binarise the lane-marking
class, dilate it with a square kernel wide enough to cover the road, and AND the result with
the occluder class (buildings; optionally tree canopy). What is left are the occluder pixels
that lie over a road, the only places where inpainting can give the planner new road.

The kernel size depends on the UAV altitude: `kernel_from_camera` derives it from the
pinhole geometry (see docs/occlusion.md for the derivation). Two additions, both measured
there: the mask can be built from a Bayesian segmentation's class probabilities (so that
unsure occluder edges count), and with a camera a building counts only in the band its
lean can cover (`lean_band`).
"""

from __future__ import annotations

import math
import os
from typing import Any

import cv2
import numpy as np

from skyroute.camera import Camera
from skyroute.classes import NUM_CLASSES, id_of
from skyroute.errors import SkyrouteError
from skyroute.io.files import read_input
from skyroute.io.images import open_checked

#: How far from a lane marking hidden road may lie, metres: half the widest road of the
#: synthetic city (15 m kerb to kerb) plus 5 m for markings off the road's centre or broken
#: up in a segmentation. With `LEAN_HEIGHT_M`, chosen on validation scenes (reach 7.5-15 m,
#: lean 15-40 m: the highest recall at precision >= 0.55; docs/occlusion.md).
MARKING_REACH_M = 12.5
#: Height whose lean bounds where a building can hide ground (`lean_band`), metres. The
#: city's buildings are 5-40 m tall, most of them low.
LEAN_HEIGHT_M = 25.0
#: With class probabilities, a pixel counts as a lane marking / an occluder above these.
LANE_P = 0.2
OCCLUDER_P = 0.05
#: Kernel used when neither a kernel nor a camera is given: the paper's large kernel.
PAPER_KERNEL = 151


def _camera(camera: Any) -> Camera:
    """A `Camera` from a Camera, or from anything with `altitude_m`, `size` and
    `metres_per_pixel` (a dict or an object), so that the lean geometry lives in one place."""
    if isinstance(camera, Camera):
        return camera
    get = camera.get if isinstance(camera, dict) else lambda k, d=None: getattr(camera, k, d)
    try:
        return Camera.from_gsd(float(get("altitude_m")), float(get("metres_per_pixel")),
                               int(get("size")))
    except (TypeError, ValueError):
        raise SkyrouteError(
            "camera needs altitude_m, size and metres_per_pixel for the mask geometry"
        ) from None


def _check_height(height_m: float) -> float:
    if not height_m >= 0:
        raise SkyrouteError(f"lean height must be >= 0 metres, got {height_m}")
    return float(height_m)


def kernel_from_camera(
    camera: Any,
    *,
    reach_m: float = MARKING_REACH_M,
    lean_height_m: float = 0.0,
) -> int:
    """Odd side (pixels) of the square dilation kernel for a camera's geometry.

    Every pixel over a road lies within about half a road width of the lane marking at its
    centre, however far the occluder leans: the lean decides how much of a building covers
    the road, not where the road is. The square kernel's half side is therefore a reach in
    metres turned into pixels, `reach_m / metres_per_pixel` (which is how the kernel
    depends on altitude: twice as high, half as many pixels).

    `lean_height_m` > 0 adds the largest lean of something that tall (at the image
    corner, `rho * h / (A - h)`) for cities whose markings hide under long leans; on the
    synthetic city this costs far more precision than it gains recall (docs/occlusion.md).

    Parameters
    ----------
    camera
        Anything with `altitude_m`, `size` and `metres_per_pixel` (a
        `skyroute.world.Camera`, or a dict of the same keys).
    reach_m
        Farthest distance of hidden road from its marking, metres.
    lean_height_m
        Height whose lean is added to the half side, metres (default 0: none).
    """
    cam = _camera(camera)
    if not reach_m > 0:
        raise SkyrouteError(f"reach must be > 0 metres, got {reach_m}")
    lean_px = cam.max_lean_px(_check_height(lean_height_m))
    half = math.ceil(reach_m / cam.metres_per_pixel + lean_px - 1e-9)
    return 2 * half + 1


def lean_band(occluder: np.ndarray, camera: Any, height_m: float = LEAN_HEIGHT_M) -> np.ndarray:
    """The occluder pixels under which ground may be hidden: those near its outer edge.

    Seen from a camera above, a building's roof leans away from the image centre, so it hides
    ground only in a band along its outer side; the rest of it stands over its own
    footprint. A pixel is kept when a point `height_m` tall standing there would lean off
    the occluder (or out of the image): walking outward from it for the length of that lean
    leaves the occluder. Buildings up to `height_m` tall are then fully covered; taller
    ones lose the far end of their lean.
    """
    occluder = np.asarray(occluder, bool)
    cam = _camera(camera)
    h, w = occluder.shape
    if (h, w) != (cam.size, cam.size):
        raise SkyrouteError(
            f"the camera is for {cam.size}x{cam.size} images, the labels are {w}x{h}")
    idx = np.flatnonzero(occluder)
    if idx.size == 0 or _check_height(height_m) == 0:
        return np.zeros_like(occluder)
    r0, c0 = np.divmod(idx, w)
    dr, dc = cam.lean_px(height_m, r0, c0)  # how far a point that tall leans, per pixel
    length = np.hypot(dr, dc)
    ur, uc = dr / np.maximum(length, 1e-9), dc / np.maximum(length, 1e-9)
    out_of = np.zeros(idx.size, bool)
    for step in range(1, int(np.ceil(length.max())) + 1):
        live = np.flatnonzero(~out_of & (length >= step - 0.5))
        if live.size == 0:
            break
        r = np.rint(r0[live] + step * ur[live]).astype(np.int64)
        c = np.rint(c0[live] + step * uc[live]).astype(np.int64)
        inside = (r >= 0) & (r < h) & (c >= 0) & (c < w)
        off = np.ones(live.size, bool)
        off[inside] = ~occluder[r[inside], c[inside]]
        out_of[live[off]] = True
    band = np.zeros_like(occluder)
    band.flat[idx[out_of]] = True
    return band


def _check_labels(labels: np.ndarray) -> np.ndarray:
    labels = np.asarray(labels)
    if labels.ndim == 3:
        if labels.shape[0] != NUM_CLASSES or not np.issubdtype(labels.dtype, np.floating):
            raise SkyrouteError(
                f"class probabilities must be float ({NUM_CLASSES},H,W), got {labels.dtype} "
                f"{labels.shape}")
        if not np.isfinite(labels).all():
            raise SkyrouteError("class probabilities hold NaN or infinite values")
        return labels
    if labels.ndim != 2:
        raise SkyrouteError(f"labels must be a 2-D (H,W) class-id map or ({NUM_CLASSES},H,W) "
                            f"probabilities, got shape {labels.shape}")
    if not np.issubdtype(labels.dtype, np.integer):
        raise SkyrouteError(f"labels must be integer class ids, got dtype {labels.dtype}")
    if labels.size and (labels.min() < 0 or labels.max() >= NUM_CLASSES):
        raise SkyrouteError(f"labels hold ids outside 0..{NUM_CLASSES - 1}")
    return labels


def _class_maps(labels: np.ndarray, names: tuple[str, ...], threshold: float) -> np.ndarray:
    """Where any of `names` is the label, or (probabilities) their sum exceeds `threshold`."""
    ids = [id_of(n) for n in names]
    if labels.ndim == 3:
        return labels[ids].sum(axis=0) > threshold
    return np.isin(labels, ids)


def auto_mask(
    labels: np.ndarray,
    *,
    kernel: int | None = None,
    camera: Any = None,
    trees: bool = False,
    vehicles: bool = False,
    lean_height_m: float | None = LEAN_HEIGHT_M,
) -> np.ndarray:
    """The paper's automated mask: occluder pixels within a square kernel of a lane marking.

    Parameters
    ----------
    labels
        `(H,W)` class ids of the perspective image (a segmentation, or ground truth), or
        the segmenter's `(K,H,W)` mean class probabilities. With probabilities a pixel is
        a marking where P(lane_marking) > `LANE_P` and an occluder where the occluders'
        summed probability is > `OCCLUDER_P`, so that occluder edges the network is unsure
        of are masked too (on validation scenes this is what lifts recall from a
        segmentation to that from true labels).
    kernel
        Side of the square dilation kernel in pixels (the paper used 121 and 151). `None`:
        derived from `camera` by `kernel_from_camera`, or the paper's 151 without one.
    camera
        Camera of the image: the kernel when `kernel` is `None`, and the lean band.
    trees
        Count tree canopy as an occluder too (the paper names forests as a case).
    vehicles
        Count vehicles as occluders too (a car hides the road beside it; paired-trained
        `pconv` redraws the car where it stands).
    lean_height_m
        With a camera, keep only the buildings' outer band (`lean_band` for this height);
        `None` or 0 keeps whole buildings, as the paper does. Trees and vehicles are kept
        whole: a canopy or a car hides the ground right under it.

    Returns
    -------
    `(H,W)` bool, True where a road may be hidden (the pixels to inpaint).

    Examples
    --------
    A building beside a lane marking is masked; one far from every marking is not.

    >>> from skyroute.classes import id_of
    >>> labels = np.full((9, 20), id_of("road"), np.uint8)
    >>> labels[4, :3] = id_of("lane_marking")
    >>> labels[3:6, 3:5] = labels[3:6, 16:18] = id_of("building")
    >>> m = auto_mask(labels, kernel=5)
    >>> bool(m[3:6, 3:5].all()), bool(m[3:6, 16:18].any())
    (True, False)
    """
    labels = _check_labels(labels)
    if kernel is None:
        kernel = kernel_from_camera(camera) if camera is not None else PAPER_KERNEL
    if isinstance(kernel, bool) or not isinstance(kernel, (int, np.integer)) or kernel < 1:
        raise SkyrouteError(f"kernel must be a positive integer (pixels), got {kernel!r}")
    kernel = int(kernel)
    lanes = _class_maps(labels, ("lane_marking",), LANE_P).astype(np.uint8)
    near_road = _dilate_square(lanes, kernel)
    occluder = _class_maps(labels, ("building",), OCCLUDER_P)
    if camera is not None and lean_height_m:
        occluder = lean_band(occluder, camera, lean_height_m)
    others = ("tree",) * trees + ("vehicle",) * vehicles
    if others:
        occluder |= _class_maps(labels, others, OCCLUDER_P)
    return near_road & occluder


def _dilate_square(image: np.ndarray, side: int) -> np.ndarray:
    """Bool dilation by a `side`² square (OpenCV's anchor: the centre, or right of it when
    `side` is even). A square that reaches past every edge from every pixel marks the
    whole image wherever anything is set: that case needs no `side`² kernel in memory
    (a camera high up or a wide --kernel can ask for millions of pixels)."""
    reach = min(side // 2, side - 1 - side // 2)  # the shorter arm of the square
    if reach >= max(image.shape) - 1:
        return np.full(image.shape, bool(image.any()))
    return cv2.dilate(image, np.ones((side, side), np.uint8)) > 0


def read_mask(path: str | os.PathLike, shape: tuple[int, ...]) -> np.ndarray:
    """A hand-drawn mask from an image file: any non-black pixel is to be inpainted.

    Grey, colour, palette or 16-bit; an alpha channel, if present, is ignored. `shape` is
    the image's `(H,W)` (or `(H,W,3)`); a mask of another size is an error rather than
    resized, since a stretched mask would cover the wrong pixels. The size is checked from
    the header before any pixel is decoded, so a huge file is refused cheaply. The file is
    read as an image file is (`io.files.read_input`): a pipe or /dev/stdin works, a stream
    without end such as /dev/zero is refused at the size cap.

    Examples
    --------
    >>> read_mask("/dev/zero", (64, 64))
    Traceback (most recent call last):
    ...
    skyroute.errors.SkyrouteError: mask file is too large (over 268435456 bytes): /dev/zero
    """
    want = tuple(int(s) for s in shape[:2])
    data = read_input(path, "mask file")
    with open_checked(data, name=str(path), what="mask") as img:
        if (img.height, img.width) != want:
            raise SkyrouteError(
                f"mask {path} is {img.width}x{img.height} pixels, the image is "
                f"{want[1]}x{want[0]}"
            )
        if img.mode in ("RGBA", "LA", "PA") or "transparency" in img.info:
            img = img.convert("RGBA").convert("RGB")
        data = np.asarray(img.convert("I") if img.mode.startswith("I") else img.convert("RGB"))
    if data.ndim == 3:
        data = data.max(axis=2)
    return data > 0


# --- random irregular masks for training -------------------------------------------------


def _strokes(mask: np.ndarray, rng: np.random.Generator) -> None:
    h, w = mask.shape
    for _ in range(int(rng.integers(1, 5))):
        r, c = rng.uniform(0, h), rng.uniform(0, w)
        width = int(rng.integers(max(2, h // 40), max(3, h // 8)))
        angle = rng.uniform(0, 2 * np.pi)
        for _ in range(int(rng.integers(2, 8))):
            angle += rng.normal(0, 0.8)
            length = rng.uniform(h / 16, h / 3)
            r2, c2 = r + length * np.sin(angle), c + length * np.cos(angle)
            cv2.line(mask, (int(c), int(r)), (int(c2), int(r2)), 1, width)
            r, c = float(np.clip(r2, 0, h - 1)), float(np.clip(c2, 0, w - 1))


def _blobs(mask: np.ndarray, rng: np.random.Generator) -> None:
    h, w = mask.shape
    for _ in range(int(rng.integers(1, 4))):
        centre = (int(rng.uniform(0, w)), int(rng.uniform(0, h)))
        axes = (int(rng.uniform(h / 20, h / 5)), int(rng.uniform(h / 20, h / 5)))
        cv2.ellipse(mask, centre, axes, rng.uniform(0, 180), 0, 360, 1, -1)


def _buildings(mask: np.ndarray, rng: np.random.Generator) -> None:
    """Leaning boxes: a rectangular footprint swept outward, like a building in perspective."""
    h, w = mask.shape
    for _ in range(int(rng.integers(1, 4))):
        cr, cc = rng.uniform(0, h), rng.uniform(0, w)
        bh, bw = rng.uniform(h / 12, h / 3, size=2)
        corners = np.array([[-bw, -bh], [bw, -bh], [bw, bh], [-bw, bh]]) / 2 + [cc, cr]
        # The lean points away from the image centre, as a camera looking down sees it.
        lean = np.array([cc - w / 2, cr - h / 2]) * rng.uniform(0.05, 0.5)
        pts = np.vstack([corners, corners + lean])
        hull = cv2.convexHull(pts.astype(np.int32))
        cv2.fillConvexPoly(mask, hull, 1)


_SHAPES = {"strokes": _strokes, "blobs": _blobs, "buildings": _buildings}


def random_mask(
    shape: tuple[int, int],
    rng: np.random.Generator,
    *,
    kinds: tuple[str, ...] = ("strokes", "blobs", "buildings"),
    coverage: tuple[float, float] = (0.05, 0.5),
) -> np.ndarray:
    """An irregular hole for training: strokes, blobs and leaning-building shapes.

    A target share is drawn uniformly in `coverage` and shapes are added until the hole
    covers it; a shape that would push it past `coverage[1]` is dropped and another
    drawn, so training sees holes of every size in the range.
    """
    for name in kinds:
        if name not in _SHAPES:
            raise SkyrouteError(f"unknown mask kind {name!r}; known: {', '.join(_SHAPES)}")
    lo, hi = coverage
    if not 0 <= lo <= hi <= 1:
        raise SkyrouteError(f"coverage must be 0 <= low <= high <= 1, got {coverage}")
    target = rng.uniform(lo, hi)
    mask = np.zeros((int(shape[0]), int(shape[1])), np.uint8)
    for _ in range(200):
        if mask.mean() >= target:
            break
        grown = mask.copy()
        _SHAPES[kinds[int(rng.integers(len(kinds)))]](grown, rng)
        if grown.mean() <= hi:
            mask = grown
    return mask.astype(bool)
