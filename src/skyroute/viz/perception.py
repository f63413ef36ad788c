"""The segmentation figure of `skyroute evaluate segment --figure`."""

from __future__ import annotations

from typing import Any

import numpy as np

from skyroute.classes import NUM_CLASSES, colorize
from skyroute.datasets.colourmasks import coarse_groups, coarse_truth


def segmentation_figure(image: np.ndarray, labels: np.ndarray, prediction: Any) -> np.ndarray:
    """One RGB picture: image | true labels | predicted labels, then errors (red) | U | MI.

    `prediction` is what `Segmenter.predict` returned for `image`. U and the mutual
    information are drawn on a log scale (1e-5 … their 99.5th percentile) so that both the
    faint noise on confident pixels and the bright boundaries show.
    """
    p = prediction

    def heat(m: np.ndarray) -> np.ndarray:
        u = np.log10(np.maximum(m, 1e-5))
        hi = max(float(np.quantile(u, 0.995)), -4.9)
        u8 = (np.clip((u + 5.0) / (hi + 5.0), 0, 1) * 255).astype(np.uint8)
        return np.stack([u8, (u8.astype(np.float32) ** 2 / 255).astype(np.uint8),
                         np.zeros_like(u8)], axis=2)

    wrong = p.labels != labels
    err = np.where(wrong[..., None], np.array([255, 40, 40], np.uint8), image // 3)
    gap = np.full((image.shape[0], 6, 3), 255, np.uint8)
    top = np.concatenate([image, gap, colorize(labels), gap, colorize(p.labels)], axis=1)
    bottom = np.concatenate([err.astype(np.uint8), gap, heat(p.uncertainty), gap,
                             heat(p.mutual_information)], axis=1)
    hgap = np.full((6, top.shape[1], 3), 255, np.uint8)
    return np.concatenate([top, hgap, bottom], axis=0)


def real_photos_figure(images: list[np.ndarray], sets: list[np.ndarray],
                       predictions: list[Any], width: int = 384) -> np.ndarray:
    """Rows of photo | labels | prediction | uncertainty, one row per real photo (each
    scaled to `width` pixels wide). `sets` are class-set bit masks
    (`datasets.colourmasks`): each set is drawn in the colour of its lowest class, and
    ignored pixels are grey, a set of classes from several coarse classes (a HOT "not a
    building") near-white."""
    import cv2

    rows = []
    for image, st, p in zip(images, sets, predictions, strict=True):
        low = np.zeros(st.shape, np.uint8)
        for k in range(NUM_CLASSES - 1, -1, -1):
            low[(st.astype(np.int64) >> k) & 1 == 1] = k
        truth = colorize(low)
        truth[st == 0] = 128
        # a set spanning coarse classes ("anything but a building") has no one colour
        truth[(st != 0) & (coarse_truth(st) == len(coarse_groups()))] = 235
        u = p.uncertainty / max(float(np.quantile(p.uncertainty, 0.995)), 1e-9)
        u8 = (np.clip(u, 0, 1) * 255).astype(np.uint8)
        heat = cv2.applyColorMap(u8, cv2.COLORMAP_INFERNO)[..., ::-1]
        h = round(image.shape[0] * width / image.shape[1])
        panels = [cv2.resize(a, (width, h), interpolation=cv2.INTER_AREA if k == 0
                             else cv2.INTER_NEAREST)
                  for k, a in enumerate((image, truth, colorize(p.labels), heat))]
        gap = np.full((h, 6, 3), 255, np.uint8)
        rows.append(np.concatenate([panels[0], gap, panels[1], gap, panels[2], gap,
                                    panels[3]], axis=1))
        rows.append(np.full((6, rows[-1].shape[1], 3), 255, np.uint8))
    return np.concatenate(rows[:-1], axis=0)
