"""Score masks and inpainters on held-out synthetic scenes, where the ground truth is known.

Masks: recall of hidden navigable ground (road or lane marking under an occluder) and
precision (masked pixels whose ground really is hidden). Inpainters, inside the hole:
L1 and PSNR against the orthographic image, road IoU of the segmentation of the inpainted
image against the ground labels, and the segmenter's mean uncertainty inside versus
outside the hole. Sums are pooled over scenes (pixel-weighted), not averaged per scene.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from tqdm import tqdm

from skyroute import ground
from skyroute.classes import id_of, navigable
from skyroute.occlusion.api import INPAINTERS, inpaint
from skyroute.occlusion.inpainter import load_inpainter
from skyroute.occlusion.masks import LEAN_HEIGHT_M, auto_mask

BUILDING = id_of("building")
NAVIGABLE = navigable()


def hidden_ground(scene: Any) -> np.ndarray:
    """DESIGN.md's hidden ground of a scene (`skyroute.ground.hidden_ground`).

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> from skyroute.classes import id_of
    >>> scene = SimpleNamespace(occluded=np.array([True, True, False]),
    ...                         ground_labels=np.array([id_of("road"), id_of("building"), 0]))
    >>> hidden_ground(scene).tolist()  # a building's own footprint is not hidden ground
    [True, False, False]
    """
    return ground.hidden_ground(scene.occluded, scene.ground_labels)


@dataclass
class MaskScore:
    """Pooled pixel counts for one mask setting."""

    name: str
    hits: int = 0  # masked hidden navigable pixels
    targets: int = 0  # hidden navigable pixels
    true_masked: int = 0  # masked pixels over hidden ground
    masked: int = 0
    pixels: int = 0

    def add(self, mask: np.ndarray, scene: Any) -> None:
        hidden = hidden_ground(scene)
        target = hidden & NAVIGABLE[np.asarray(scene.ground_labels)]
        self.hits += int((mask & target).sum())
        self.targets += int(target.sum())
        self.true_masked += int((mask & hidden).sum())
        self.masked += int(mask.sum())
        self.pixels += mask.size

    def row(self) -> dict[str, Any]:
        return {
            "mask": self.name,
            "recall": self.hits / max(self.targets, 1),
            "precision": self.true_masked / max(self.masked, 1),
            "masked_frac": self.masked / max(self.pixels, 1),
        }


def evaluate_masks(
    scenes: Sequence[Any],
    kernels: Sequence[int | None],
    *,
    label_maps: Sequence[np.ndarray] | None = None,
    trees: bool = False,
    vehicles: bool = False,
    lean_height_m: float | None = LEAN_HEIGHT_M,
) -> list[dict[str, Any]]:
    """Recall/precision of `auto_mask` per kernel (`None` = derived from the camera).

    `label_maps` are what the mask is built from (a segmentation of each scene's
    perspective image: labels or mean class probabilities); without them, the scenes'
    ground-truth perspective labels.

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> flat = np.zeros((16, 16), np.uint8)
    >>> scene = SimpleNamespace(labels=flat, camera=None, occluded=np.zeros((16, 16), bool),
    ...                         ground_labels=flat)
    >>> [(r["mask"], r["masked_frac"]) for r in evaluate_masks([scene], [5])]
    [('5', 0.0)]
    """
    scores = [MaskScore("camera" if k is None else str(k)) for k in kernels]
    for i, scene in enumerate(scenes):
        labels = scene.labels if label_maps is None else label_maps[i]
        for k, score in zip(kernels, scores, strict=True):
            mask = auto_mask(labels, kernel=k, camera=scene.camera, trees=trees,
                             vehicles=vehicles, lean_height_m=lean_height_m)
            score.add(mask, scene)
    return [s.row() for s in scores]


@dataclass
class FillScore:
    """Pooled sums for one inpainting method."""

    name: str
    abs_sum: float = 0.0
    sq_sum: float = 0.0
    n: int = 0
    inter: int = 0
    union: int = 0
    inter_all: int = 0
    union_all: int = 0
    u_in: list[float] = field(default_factory=list)
    u_out: list[float] = field(default_factory=list)
    seconds: float = 0.0

    def add_fill(self, out: np.ndarray, ortho: np.ndarray, region: np.ndarray) -> None:
        d = out[region].astype(np.float64) / 255.0 - ortho[region].astype(np.float64) / 255.0
        self.abs_sum += float(np.abs(d).sum())
        self.sq_sum += float((d**2).sum())
        self.n += d.size

    def add_segmentation(self, pred_labels, uncertainty, scene, hole, region) -> None:
        pred = NAVIGABLE[pred_labels]
        true = NAVIGABLE[np.asarray(scene.ground_labels)]
        self.inter += int((pred & true & region).sum())
        self.union += int(((pred | true) & region).sum())
        self.inter_all += int((pred & true).sum())
        self.union_all += int((pred | true).sum())
        if hole.any() and (~hole).any():
            self.u_in.append(float(uncertainty[hole].mean()))
            self.u_out.append(float(uncertainty[~hole].mean()))

    def row(self) -> dict[str, Any]:
        mse = self.sq_sum / max(self.n, 1)
        seg = self.union > 0
        return {
            "method": self.name,
            "l1": self.abs_sum / max(self.n, 1),
            "psnr": float(10 * np.log10(1.0 / mse)) if mse > 0 else float("inf"),
            "road_iou": self.inter / self.union if seg else None,
            "road_iou_image": self.inter_all / self.union_all if self.union_all else None,
            "u_in": float(np.mean(self.u_in)) if self.u_in else None,
            "u_out": float(np.mean(self.u_out)) if self.u_out else None,
            "s_per_image": self.seconds,
        }


def evaluate_inpainters(
    scenes: Sequence[Any],
    methods: Sequence[str] = INPAINTERS,
    *,
    inpainter: Any = None,
    segmenter: Any = None,
    mask_source: str = "true",
    seg_samples: int = 8,
    pconv_samples: int = 4,
    seed: int = 0,
    progress: bool = False,
) -> list[dict[str, Any]]:
    """Score each method on each scene; rows as in the module docstring.

    `mask_source`: `"true"` fills the true hidden ground (isolates inpainting quality);
    `"auto"` fills the automated mask (camera kernel, trees and vehicles as occluders)
    built from the segmenter's labels (ground-truth labels without a segmenter). Scores are
    taken inside the hidden ground that the hole covers. Method `"none"` scores the
    unfilled perspective image; `"pconv-mc"` segments `pconv_samples` pconv fills and
    pools their samples (L1 and PSNR of the first fill).

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> flat = np.zeros((16, 16, 3), np.uint8)
    >>> scene = SimpleNamespace(image=flat, ortho_image=flat, occluded=np.zeros((16, 16), bool),
    ...                         ground_labels=np.zeros((16, 16), np.uint8))
    >>> [r["method"] for r in evaluate_inpainters([scene], ["none", "telea"])]
    ['none', 'telea']
    """
    scores = {m: FillScore(m) for m in methods}
    it = enumerate(scenes)
    if progress:
        it = tqdm(it, total=len(scenes), desc="evaluate", unit="scene")
    for i, scene in it:
        image = np.asarray(scene.image)
        hidden = hidden_ground(scene)
        if mask_source == "true":
            hole = hidden
        else:
            labels = scene.labels
            if segmenter is not None:
                labels = segmenter.predict(image, samples=seg_samples, seed=seed + i).mean_probs
            hole = auto_mask(labels, camera=scene.camera, trees=True, vehicles=True)
        region = hole & hidden
        for m in methods:
            t0 = time.perf_counter()
            if m == "pconv-mc":
                fills = inpaint_samples(image, hole, inpainter, pconv_samples, seed + i)
            elif m == "none" or not hole.any() or hole.all():
                fills = image[None]
            else:
                fills = inpaint(image, hole, m, seed=seed + i, inpainter=inpainter)[None]
            scores[m].seconds += (time.perf_counter() - t0) / len(scenes)
            scores[m].add_fill(fills[0], np.asarray(scene.ortho_image), region)
            if segmenter is not None:
                labels, unc = segment_fills(segmenter, fills, seg_samples, seed + i)
                scores[m].add_segmentation(labels, unc, scene, hole, region)
    return [s.row() for s in scores.values()]


def inpaint_samples(image, hole, inpainter, n: int, seed: int) -> np.ndarray:
    """`(n,H,W,3)` pconv fills that differ by its test-time dropout.

    Examples
    --------
    >>> image = np.zeros((8, 8, 3), np.uint8)
    >>> inpaint_samples(image, np.zeros((8, 8), bool), "unused", 4, 0).shape  # no hole
    (1, 8, 8, 3)
    """
    if inpainter is None:
        inpainter = load_inpainter()
    if not hole.any() or hole.all():
        return image[None]
    out = inpainter.inpaint(image, hole, seed=seed, samples=n)
    return out if n > 1 else out[None]


def segment_fills(segmenter, fills: np.ndarray, samples: int, seed: int):
    """Labels and uncertainty (Eq. 1's U) pooled over several fills' MC-dropout samples.

    With one fill this is the segmenter's own prediction; with several, the variance runs
    over fills and dropout together, so the inpainting's doubt reaches the planner.

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> class Flat:
    ...     def predict(self, image, samples, seed, keep_samples=False):
    ...         side = image.shape[:2]
    ...         return SimpleNamespace(labels=np.zeros(side, np.uint8), uncertainty=np.zeros(side))
    >>> labels, u = segment_fills(Flat(), np.zeros((1, 4, 4, 3), np.uint8), 8, 0)
    >>> labels.shape, float(u.max())
    ((4, 4), 0.0)
    """
    if len(fills) == 1:
        pred = segmenter.predict(fills[0], samples=samples, seed=seed)
        return pred.labels, pred.uncertainty
    per = max(1, samples // len(fills))
    probs = np.concatenate([
        segmenter.predict(f, samples=per, seed=seed + j, keep_samples=True).sample_probs
        for j, f in enumerate(fills)])
    mean = probs.mean(axis=0)
    return mean.argmax(axis=0).astype(np.uint8), probs.var(axis=0).mean(axis=0)


def inpaint_panels(
    scene: Any,
    methods: Sequence[str],
    *,
    inpainter: Any = None,
    segmenter: Any = None,
    mask_source: str = "true",
    seed: int = 0,
) -> tuple[list[tuple[str, np.ndarray]], list[np.ndarray] | None]:
    """What `viz.occlusion.inpaint_figure` draws for one scene: the titled pictures (the
    input with its hole tinted, each inpainter's fill, the orthographic truth) and, with a
    segmenter, the labels of each (4 MC samples; the ground labels under the truth).

    `mask_source="auto"` builds the hole as `evaluate_inpainters` does: from the
    segmenter's probabilities when there is a segmenter, else from the true labels.

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> flat = np.zeros((16, 16, 3), np.uint8)
    >>> scene = SimpleNamespace(image=flat, ortho_image=flat, occluded=np.eye(16, dtype=bool),
    ...                         ground_labels=np.zeros((16, 16), np.uint8))
    >>> panels, labels = inpaint_panels(scene, ["telea"])
    >>> [title for title, _ in panels], labels
    (['input + hole', 'telea', 'orthographic truth'], None)
    """
    image = np.asarray(scene.image)
    if mask_source == "true":
        hole = hidden_ground(scene)
    else:
        source = (scene.labels if segmenter is None
                  else segmenter.predict(image, samples=8, seed=seed).mean_probs)
        hole = auto_mask(source, camera=scene.camera, trees=True, vehicles=True)
    shown = np.where(hole[..., None], (0.5 * image + [127, 0, 0]).astype(np.uint8), image)
    panels = [("input + hole", shown)]
    panels += [(m, inpaint(image, hole, m, seed=seed, inpainter=inpainter))
               for m in methods if m in INPAINTERS]
    panels.append(("orthographic truth", np.asarray(scene.ortho_image)))
    if segmenter is None:
        return panels, None
    labels = [segmenter.predict(img, samples=4, seed=seed).labels for _, img in panels[:-1]]
    return panels, labels + [np.asarray(scene.ground_labels)]


def format_table(rows: list[dict[str, Any]], columns: Sequence[str]) -> str:
    """Plain-text table; floats with 3 decimals, missing values as `-`.

    Examples
    --------
    >>> table = format_table([{"mask": "camera", "recall": 0.9123}], ["mask", "recall"])
    >>> [line.split() for line in table.splitlines()]
    [['mask', 'recall'], ['------', '------'], ['camera', '0.912']]
    """
    def cell(v: Any) -> str:
        if v is None:
            return "-"
        if isinstance(v, float):
            if v != 0 and abs(v) < 0.01:
                return f"{v:.2e}"  # uncertainties are small: keep their digits
            return f"{v:.3f}" if abs(v) < 1000 else f"{v:.0f}"
        return str(v)

    body = [[cell(r.get(c)) for c in columns] for r in rows]
    widths = [max(len(c), *(len(b[j]) for b in body)) for j, c in enumerate(columns)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(columns, widths, strict=True))]
    lines.append("  ".join("-" * w for w in widths))
    lines += ["  ".join(v.ljust(w) for v, w in zip(b, widths, strict=True)) for b in body]
    return "\n".join(lines)
