"""Held-out quality of a segmenter: IoU, calibration, how well uncertainty finds errors, speed.

Every figure comes from `Segmenter.predict` exactly as users call it (n MC samples), on the
perspective labels of a dataset folder that was never trained on.
"""

from __future__ import annotations

import sys
import time

import numpy as np
from tqdm import tqdm

from skyroute.classes import NAMES, NUM_CLASSES
from skyroute.datasets.colourmasks import (
    coarse_confusion,
    coarse_groups,
    coarse_truth,
    open_colour_dataset,
)
from skyroute.datasets.segmentation import open_folder
from skyroute.errors import SkyrouteError
from skyroute.perception.metrics import (
    CalibrationBins,
    auroc,
    confusion,
    iou_from_confusion,
    mean_iou,
    mean_iou_of_truth_classes,
)
from skyroute.perception.predict import Segmenter

GOALS = {"miou": 0.85, "road_iou": 0.90, "ece": 0.05, "auroc": 0.80, "ratio": 3.0}


def time_predict(
    seg: Segmenter, image: np.ndarray, samples: int = 20, repeats: int = 5
) -> dict:
    """Wall time of `predict` with n=1 and n=`samples` (interleaved; best of `repeats`).

    The best of several runs is the least disturbed by other processes on a shared machine.

    Examples
    --------
    >>> class Instant:
    ...     def predict(self, image, samples=1, seed=0):
    ...         return None
    >>> r = time_predict(Instant(), np.zeros((8, 8, 3), np.uint8), samples=4, repeats=2)
    >>> r["size"], r["samples"], sorted(k for k in r if k.startswith("n4"))
    ([8, 8], 4, ['n4_median_s', 'n4_s'])
    """
    seg.predict(image, samples=1, seed=0)  # warm-up (allocator, oneDNN kernels)
    t1, tn = [], []
    for r in range(repeats):
        t = time.perf_counter()
        seg.predict(image, samples=1, seed=r)
        t1.append(time.perf_counter() - t)
        t = time.perf_counter()
        seg.predict(image, samples=samples, seed=r)
        tn.append(time.perf_counter() - t)
    best1, bestn = min(t1), min(tn)
    return {
        "size": list(image.shape[:2]),
        "samples": samples,
        "n1_s": round(best1, 4),
        f"n{samples}_s": round(bestn, 4),
        "n1_median_s": round(float(np.median(t1)), 4),
        f"n{samples}_median_s": round(float(np.median(tn)), 4),
        "ratio": round(bestn / best1, 3),
        "ratio_median": round(float(np.median(tn) / np.median(t1)), 3),
    }


def evaluate_segmenter(
    seg: Segmenter,
    data: str,
    *,
    samples: int = 20,
    seed: int = 0,
    limit: int | None = None,
    auroc_pixels: int = 65536,
    timing: bool = True,
    progress: bool = True,
) -> dict:
    """Measure a segmenter on a dataset folder; returns a JSON-ready dict of figures.

    AUROC uses a seeded random subset of `auroc_pixels` pixels per image (all of the image
    when it is smaller), so the sort stays small; IoU and ECE use every pixel.

    Examples
    --------
    >>> evaluate_segmenter(None, "/no/such/folder")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    skyroute.errors.SkyrouteError: ...
    """
    folder = open_folder(data)
    n = len(folder) if limit is None else min(limit, len(folder))
    rng = np.random.default_rng(seed)
    cm = np.zeros((NUM_CLASSES, NUM_CLASSES), np.int64)
    cal = CalibrationBins()
    unc, ent, mi, conf, wrong = [], [], [], [], []
    first = None
    for i in tqdm(range(n), desc="evaluating", disable=not progress, file=sys.stderr,
                  mininterval=2.0):
        image, labels = folder.load(i)
        if first is None:
            first = image
        pred = seg.predict(image, samples=samples, seed=seed + i)
        cm += confusion(labels, pred.labels)
        cal.add(pred.mean_probs, labels)
        flat = labels.size
        idx = rng.choice(flat, min(auroc_pixels, flat), replace=False)
        unc.append(pred.uncertainty.ravel()[idx])
        ent.append(pred.entropy.ravel()[idx])
        mi.append(pred.mutual_information.ravel()[idx])
        conf.append(1.0 - pred.mean_probs.max(axis=0).ravel()[idx])
        wrong.append((pred.labels != labels).ravel()[idx])
    iou = iou_from_confusion(cm)
    err = np.concatenate(wrong)
    seeds = folder.seeds()
    result = {
        "data": str(data),
        "images": n,
        "seeds": seeds[:n] if seeds else None,
        "samples": samples,
        "seed": seed,
        "miou": round(mean_iou(cm), 4),
        # the goal's measure: the classes this split holds (see mean_iou_of_truth_classes)
        "miou_truth_classes": round(mean_iou_of_truth_classes(cm), 4),
        "absent_class_share": round(float(cm[:, cm.sum(1) == 0].sum() / max(cm.sum(), 1)), 6),
        "iou": {name: (None if np.isnan(v) else round(float(v), 4))
                for name, v in zip(NAMES, iou, strict=True)},
        "pixel_accuracy": round(float(np.trace(cm) / max(cm.sum(), 1)), 4),
        "ece": round(cal.ece(), 4),
        "error_rate": round(float(err.mean()), 4),
        "auroc_uncertainty": round(auroc(np.concatenate(unc), err), 4),
        "auroc_entropy": round(auroc(np.concatenate(ent), err), 4),
        "auroc_mutual_information": round(auroc(np.concatenate(mi), err), 4),
        "auroc_one_minus_confidence": round(auroc(np.concatenate(conf), err), 4),
    }
    if timing and first is not None:
        square = _square_512(first)
        result["timing"] = time_predict(seg, square, samples=samples)
    return result


def _square_512(image: np.ndarray) -> np.ndarray:
    """A 512x512 view for timing (tiled if the image is smaller)."""
    reps = (-(-512 // image.shape[0]), -(-512 // image.shape[1]), 1)
    return np.ascontiguousarray(np.tile(image, reps)[:512, :512])


def format_report(r: dict) -> str:
    """Plain-text table of an evaluation, with the goals and whether each is met.

    Examples
    --------
    >>> r = dict(data="data/test", images=1, seeds=[200000], samples=4, seed=0,
    ...          iou={"road": 0.95}, miou_truth_classes=0.9, miou=0.9, absent_class_share=0.0,
    ...          pixel_accuracy=0.97, ece=0.02, auroc_uncertainty=0.85, error_rate=0.03,
    ...          auroc_entropy=0.8, auroc_mutual_information=0.7, auroc_one_minus_confidence=0.8)
    >>> format_report(r).splitlines()[0]
    'segmentation on data/test: 1 images (seeds 200000..200000), n=4 MC samples, seed 0'
    """
    def mark(ok: bool) -> str:
        return "met" if ok else "MISSED"

    seeds = r.get("seeds")
    seed_txt = f"seeds {min(seeds)}..{max(seeds)}" if seeds else "no scene seeds"
    lines = [
        f"segmentation on {r['data']}: {r['images']} images ({seed_txt}), "
        f"n={r['samples']} MC samples, seed {r['seed']}",
        "",
        f"{'class':<14}{'IoU':>8}",
    ]
    for name, v in r["iou"].items():
        lines.append(f"{name:<14}{'-' if v is None else f'{v:.4f}':>8}")
    road = r["iou"].get("road") or 0.0
    lines += [
        "",
        f"mIoU (classes in truth)  {r['miou_truth_classes']:.4f}   goal >= {GOALS['miou']}: "
        f"{mark(r['miou_truth_classes'] >= GOALS['miou'])}",
        f"mIoU (truth or predicted) {r['miou']:.4f}; pixels predicted as a class the "
        f"truth never holds: {100 * r['absent_class_share']:.3f} %",
        f"road IoU                 {road:.4f}   goal >= {GOALS['road_iou']}: "
        f"{mark(road >= GOALS['road_iou'])}",
        f"pixel accuracy           {r['pixel_accuracy']:.4f}",
        f"ECE of mean_probs        {r['ece']:.4f}   goal <= {GOALS['ece']}: "
        f"{mark(r['ece'] <= GOALS['ece'])}",
        f"AUROC uncertainty->error {r['auroc_uncertainty']:.4f}   goal >= {GOALS['auroc']}: "
        f"{mark(r['auroc_uncertainty'] >= GOALS['auroc'])}  (error rate {r['error_rate']:.4f})",
        f"  (entropy {r['auroc_entropy']:.4f}, mutual information "
        f"{r['auroc_mutual_information']:.4f}, 1-confidence "
        f"{r['auroc_one_minus_confidence']:.4f})",
    ]
    t = r.get("timing")
    if t:
        n = t["samples"]
        lines.append(
            f"time at {t['size'][0]}x{t['size'][1]}: n=1 {t['n1_s']:.3f} s, n={n} "
            f"{t[f'n{n}_s']:.3f} s, ratio {t['ratio']:.2f} (median ratio "
            f"{t['ratio_median']:.2f})   goal <= {GOALS['ratio']}: {mark(t['ratio'] <= 3.0)}"
        )
    return "\n".join(lines)


#: Goals for real photos (issue 13): IoU of the coarse road and building classes.
REAL_GOALS = {"road": 0.6, "building": 0.6}


def evaluate_real(
    seg: Segmenter,
    data: str,
    mapping: str = "dubai",
    *,
    groups: list[str] | None = None,
    samples: int = 4,
    seed: int = 0,
    progress: bool = True,
) -> dict:
    """Measure a segmenter on a colour-mask dataset of real photos, in coarse classes.

    Each photo is segmented as users call it (`predict(photo, samples=samples)` at its own
    resolution); classes are compared by name in coarse groups
    (`colourmasks.coarse_groups`: road + lane marking, building, vegetation + tree, water,
    bare ground). Returns per-class IoU over all pixels, the coarse mIoU over the classes
    the truth holds, the ECE of the coarse probabilities, and per-image IoU.

    Examples
    --------
    >>> evaluate_real(None, "/no/such/set")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    skyroute.errors.SkyrouteError: ...
    """
    ds = open_colour_dataset(data, mapping, groups)
    cg = coarse_groups()
    member = np.stack([m for _, m in cg])  # (G, K)
    cm = np.zeros((len(cg) + 1,) * 2, np.int64)
    cal = CalibrationBins()
    per_image = []
    by_group: dict[str, np.ndarray] = {}
    u_rows, err_rows = [], []
    rng = np.random.default_rng(seed)
    for i in tqdm(range(len(ds)), desc="evaluating", disable=not progress, file=sys.stderr,
                  mininterval=2.0):
        image, sets = ds.load(i)
        # real colour-mask photos are satellite or orthophotos: nothing leans (read only by
        # a network with a lean field; training gave them the same zero field)
        pred = seg.predict(image, samples=samples, seed=seed + i, nadir=None)
        c = coarse_confusion(sets, pred.labels)
        cm += c
        g = ds.groups[i]
        by_group[g] = by_group.get(g, 0) + c
        u, err = _uncertainty_errors(sets, pred, rng)
        u_rows.append(u)
        err_rows.append(err)
        truth = coarse_truth(sets)
        keep = truth < len(cg)
        probs = np.tensordot(member.astype(np.float32), pred.mean_probs, axes=1)  # (G,H,W)
        cal.add(probs[:, keep][:, None, :], truth[keep][None, :])
        iou = iou_from_confusion(c)
        per_image.append({"name": ds.names[i], "size": [int(image.shape[1]),
                                                        int(image.shape[0])],
                          **{n: (None if np.isnan(iou[g]) or c[g].sum() == 0
                                 else round(float(iou[g]), 4))
                             for g, (n, _) in enumerate(cg)}})
    if cm.sum() == 0:
        raise SkyrouteError(f"no labelled pixel to score in {data}: every mask colour is one "
                            "the mapping ignores")
    iou = iou_from_confusion(cm)
    present = [g for g in range(len(cg)) if cm[g].sum() > 0]
    u_all, err_all = np.concatenate(u_rows), np.concatenate(err_rows)
    return {
        "data": str(data),
        "mapping": str(mapping),
        "groups": sorted(set(ds.groups)),
        "images": len(ds),
        "samples": samples,
        "seed": seed,
        "iou": {n: (round(float(iou[g]), 4) if g in present else None)
                for g, (n, _) in enumerate(cg)},
        "coarse_miou": round(float(np.mean([iou[g] for g in present])), 4),
        "pixel_accuracy": round(float(np.trace(cm) / max(cm.sum(), 1)), 4),
        "ece": round(cal.ece(), 4),
        "auroc_uncertainty": round(auroc(u_all, err_all), 4)
        if 0 < err_all.sum() < err_all.size else None,
        "by_group": {g: {n: round(float(v), 4) for (n, _), v, row in
                         zip(cg, iou_from_confusion(c), c, strict=False) if row.sum() > 0}
                     for g, c in sorted(by_group.items())},
        "per_image": per_image,
    }


#: labelled pixels per photo scored for the AUROC of U (a seeded sample: a 2000² photo
#: would otherwise weigh 60 times a 256² tile)
AUROC_PIXELS = 20_000


def _uncertainty_errors(sets: np.ndarray, pred, rng: np.random.Generator
                        ) -> tuple[np.ndarray, np.ndarray]:
    """U and whether the label is wrong (its class not in the pixel's class set) at up to
    `AUROC_PIXELS` labelled pixels: partial labels count as they train."""
    s = np.asarray(sets).astype(np.int64).ravel()
    where = np.flatnonzero(s)
    if where.size > AUROC_PIXELS:
        where = np.sort(rng.choice(where, AUROC_PIXELS, replace=False))
    labels = np.asarray(pred.labels).astype(np.int64).ravel()[where]
    wrong = ((s[where] >> labels) & 1) == 0
    return np.asarray(pred.uncertainty, np.float64).ravel()[where], wrong


def format_real_report(r: dict) -> str:
    """Plain-text table of a real-photo evaluation, with the goals.

    Examples
    --------
    >>> r = dict(data="dubai", groups=["tile1"], images=2, mapping="dubai", samples=4, seed=0,
    ...          iou={"road": 0.7, "building": None}, coarse_miou=0.7, pixel_accuracy=0.8,
    ...          ece=0.05)
    >>> format_real_report(r).splitlines()[3].split()
    ['road', '0.7000', '>=', '0.6:', 'met']
    """
    lines = [f"real photos in {r['data']} (groups {', '.join(r['groups'])}): {r['images']} "
             f"images, mapping {r['mapping']}, n={r['samples']} MC samples, seed {r['seed']}",
             "", f"{'coarse class':<14}{'IoU':>8}   goal"]
    if r.get("perception"):  # the goals are the segmenter's; this measures a route's view
        lines.insert(1, f"labels of `plan --perception {r['perception']}` (the pipeline), "
                        "not the segmenter alone")
    for name, v in r["iou"].items():
        goal = REAL_GOALS.get(name)
        g = "" if goal is None or v is None else \
            f"   >= {goal}: {'met' if v >= goal else 'MISSED'}"
        lines.append(f"{name:<14}{'-' if v is None else f'{v:.4f}':>8}{g}")
    lines += ["", f"coarse mIoU              {r['coarse_miou']:.4f}",
              f"pixel accuracy           {r['pixel_accuracy']:.4f}",
              f"ECE (coarse classes)     {r['ece']:.4f}"]
    if r.get("auroc_uncertainty") is not None:
        lines.append(f"AUROC of U for errors    {r['auroc_uncertainty']:.4f}")
    if len(r.get("by_group") or {}) > 1:
        names = [n for n, _ in coarse_groups() if any(n in v for v in r["by_group"].values())]
        lines += ["", f"{'group':<14}" + "".join(f"{n:>12}" for n in names)]
        for g, v in r["by_group"].items():
            lines.append(f"{g:<14}" + "".join(
                f"{v[n]:>12.4f}" if n in v else f"{'-':>12}" for n in names))
    return "\n".join(lines)
