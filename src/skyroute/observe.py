"""Observations: the ground that a robot's sensors saw, or an operator painted, put into
a perception.

An observed cell is known: its label is the observed class, with probability 1 and no
uncertainty (U = 0, entropy 0). Every risk measure then gives it the class cost (Eq. 1:
`C(label) + λ·0`; the expected cost of a certain label; CVaR of one outcome), so a
route planned on the observed perception sees exactly what was observed, and everything
built from it (cost map, route files, pictures) carries it. The viewer's
`POST /api/observe` and the drive simulation (`experiments.drive`, which puts the same
costs into a `planning.Replanner`) both follow this rule.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np

from skyroute.classes import NAMES, NUM_CLASSES
from skyroute.errors import SkyrouteError

#: No observation marked in an observation map.
NONE = -1


def class_ids(classes: Sequence[str]) -> np.ndarray:
    """`(N,)` uint8 class ids of class names (`skyroute.classes`); one clear error naming
    the first unknown one.

    Examples
    --------
    >>> class_ids(["road", "building"]).tolist()
    [0, 5]
    """
    index = {n: i for i, n in enumerate(NAMES)}
    out = np.empty(len(classes), np.uint8)
    for i, name in enumerate(classes):
        if not isinstance(name, str) or name not in index:
            shown = repr(name)[:40]
            raise SkyrouteError(f"unknown class {shown} at position {i}; known: "
                                f"{', '.join(NAMES)}")
        out[i] = index[name]
    return out


def observation_map(shape: tuple[int, int], cells: np.ndarray, ids: np.ndarray,
                    before: np.ndarray | None = None) -> np.ndarray:
    """`int16 (H, W)`: the class id observed at each cell, `NONE` elsewhere; `cells`
    `(N, 2)` and `ids` `(N,)` laid over `before` (a later observation of a cell wins,
    also within one call).

    Examples
    --------
    >>> m = observation_map((2, 3), np.array([[0, 1], [0, 1]]), np.array([5, 0]))
    >>> m.tolist()
    [[-1, 0, -1], [-1, -1, -1]]
    """
    cells = np.asarray(cells, np.int64).reshape(-1, 2)
    ids = np.asarray(ids)
    if len(cells) != len(ids):
        raise SkyrouteError(f"{len(cells)} cells but {len(ids)} classes")
    h, w = shape
    if len(cells) and (cells.min() < 0 or (cells[:, 0] >= h).any() or (cells[:, 1] >= w).any()):
        raise SkyrouteError(f"an observed cell is outside the {h}x{w} image")
    if len(ids) and (ids.min() < 0 or ids.max() >= NUM_CLASSES):
        raise SkyrouteError(f"class ids are 0..{NUM_CLASSES - 1}")
    out = np.full(shape, NONE, np.int16) if before is None else np.array(before, np.int16)
    flat = cells[:, 0] * w + cells[:, 1]
    # the last of repeated cells wins: keep each cell's last position
    last = len(flat) - 1 - np.unique(flat[::-1], return_index=True)[1]
    out.reshape(-1)[flat[last]] = ids[last]
    return out


def observed_prediction(prediction: Any, observed: np.ndarray) -> Any:
    """A copy of `prediction` that is certain of the observed cells (`observation_map`):
    one-hot probabilities (also in every kept MC sample), their labels, U, entropy and
    mutual information 0. The prediction itself is not changed.

    Examples
    --------
    >>> from skyroute.perception.prediction import Prediction
    >>> k, h, w = NUM_CLASSES, 2, 2
    >>> p = Prediction(np.full((k, h, w), 1 / k, np.float32), np.zeros((h, w), np.uint8),
    ...                np.ones((h, w), np.float32), np.ones((h, w), np.float32),
    ...                np.ones((h, w), np.float32))
    >>> seen = observed_prediction(p, np.array([[5, -1], [-1, -1]], np.int16))
    >>> int(seen.labels[0, 0]), float(seen.uncertainty[0, 0]), float(p.uncertainty[0, 0])
    (5, 0.0, 1.0)
    """
    rr, cc = np.nonzero(observed != NONE)
    if rr.size == 0:
        return prediction
    ids = observed[rr, cc].astype(np.int64)

    def one_hot(probs: np.ndarray) -> np.ndarray:
        out = np.array(probs, copy=True)
        out[..., rr, cc] = 0.0
        out[..., ids, rr, cc] = 1.0
        return out

    labels = np.array(prediction.labels, copy=True)
    labels[rr, cc] = ids
    zero = {}
    for name in ("uncertainty", "entropy", "mutual_information"):
        arr = np.array(getattr(prediction, name), copy=True)
        arr[rr, cc] = 0.0
        zero[name] = arr
    samples = prediction.sample_probs
    if samples is not None:
        samples = np.array(samples, copy=True)
        samples[:, :, rr, cc] = 0.0
        samples[:, ids, rr, cc] = 1.0
    return dataclasses.replace(prediction, mean_probs=one_hot(prediction.mean_probs),
                               labels=labels, sample_probs=samples, **zero)


def observed_perception(perception: Any, observed: np.ndarray) -> Any:
    """A copy of a `pipeline.PerceptionResult` whose prediction is certain of the
    observed cells (`observed_prediction`); the perception itself is not changed."""
    if observed.shape != tuple(perception.prediction.labels.shape):
        raise SkyrouteError(f"observations of shape {observed.shape} for an image of "
                            f"{tuple(perception.prediction.labels.shape)}")
    return dataclasses.replace(perception,
                               prediction=observed_prediction(perception.prediction, observed))
