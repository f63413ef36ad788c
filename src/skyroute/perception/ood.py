"""Is this photo like the ones the segmenter was trained on? An out-of-domain score from the
network's own features, and the sanity checks beside it.

Why. On a photo unlike its training data the segmenter can be confidently wrong (a lagoon
read as road, uncertainty near 0): MC dropout only measures doubt the network learnt to
have. Its deep features, though, still show that the photo is unusual.

How. The trunk's 1/8 and 1/16 features (`SegNet.trunk`: f3, f4) are averaged over windows of
`WINDOW_CELLS` f4 cells (128 px), one vector per window (`window_features`). A Gaussian
(mean and a covariance shrunk towards its average variance) is fitted to the windows of
training images (`fit_gaussian`); a photo's score is the mean over its windows of the
Mahalanobis distance, divided by √D so that it stays near 1 whatever the width. The
threshold is a high quantile of the scores of validation photos, one per photo size: a
small photo has few windows and so a noisier mean (`pick_thresholds`). Windows of 128 px, not
single positions: one position of a city (a patch of roof, of tree) looks like a patch of
anything, while the mix inside 128 px (a road beside roofs and trees) is what only aerial
photos share; measured in docs/perception.md.

The statistics are shipped beside the segmenter as `NAME.ood.safetensors` with a JSON card
(checksum, the segmenter's checksum, data, threshold, the command that reproduces them);
`skyroute train ood` fits them.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from skyroute.classes import navigable
from skyroute.errors import SkyrouteError
from skyroute.io.weights import load_weights, save_weights

#: f4 cells per window side: 8 cells of 16 px, a window of 128 px.
WINDOW_CELLS = 8
#: Shrinkage of the covariance towards its mean variance (chosen on validation photos).
SHRINK = 0.1
#: The threshold is this quantile of the validation photos' scores.
QUANTILE = 0.99
#: Sanity checks (shares of the image): a hidden-ground estimate (amodal perception) over
#: `MAX_HIDDEN_FRACTION`, an automated inpainting mask over `MAX_MASK_FRACTION`, or, in a
#: photo of at least `ROAD_CHECK_PIXELS`, less than `MIN_NAVIGABLE_FRACTION` predicted road
#: marks the photo as out of domain. On 40 synthetic validation scenes (seeds
#: 100000-100039) at 512² the hidden-ground estimate covered at most 25 % (29 % since the
#: amodal network's own visible head draws it; 31 % at 256², 44 % at 128²), the inpainting
#: mask at most 57 % (it dilates buildings by up to 151 px) and road at least 10 %; at 256²
#: one scene in 40, at 128² six, showed under 1 % road (a 32-64 m view may hold none), so
#: smaller photos skip that check (docs/perception.md).
MAX_HIDDEN_FRACTION = 0.5
MAX_MASK_FRACTION = 0.85
MIN_NAVIGABLE_FRACTION = 0.01
ROAD_CHECK_PIXELS = 512 * 512


def window_features(f3: np.ndarray, f4: np.ndarray) -> np.ndarray:
    """`(N, D)` float64: f4 and f3 averaged over windows of `WINDOW_CELLS` f4 cells.

    `f3 (B,C3,H/8,W/8)` and `f4 (B,C4,H/16,W/16)` from the network's trunk; windows at the
    right and bottom edges may be partial (they average the cells they hold, as torch's
    `avg_pool2d(ceil_mode=True)` does). Rows run batch-major, then row by row.

    Examples
    --------
    >>> f4 = np.arange(2 * 9, dtype=np.float32).reshape(1, 1, 2, 9)
    >>> window_features(np.zeros((1, 2, 4, 18), np.float32), f4)[:, 0].tolist()
    [8.0, 12.5]
    """
    w = WINDOW_CELLS
    a, b = _window_means(f4, w), _window_means(f3, 2 * w)
    h, wd = min(a.shape[2], b.shape[2]), min(a.shape[3], b.shape[3])
    v = np.concatenate([a[..., :h, :wd], b[..., :h, :wd]], axis=1)
    return v.transpose(0, 2, 3, 1).reshape(-1, v.shape[1])


def _window_means(x: np.ndarray, k: int) -> np.ndarray:
    """Means of `(B,C,H,W)` over k × k windows from the top left, partial ones at the
    right and bottom averaging what they hold."""
    hh, ww = x.shape[-2:]
    rows, cols = np.arange(0, hh, k), np.arange(0, ww, k)
    sums = np.add.reduceat(np.add.reduceat(np.asarray(x, np.float64), rows, axis=2),
                           cols, axis=3)
    count = (np.minimum(rows + k, hh) - rows)[:, None] * (np.minimum(cols + k, ww) - cols)
    return sums / count


def fit_gaussian(vectors: np.ndarray, shrink: float = SHRINK) -> tuple[np.ndarray, np.ndarray]:
    """Mean and precision of `(N, D)` feature vectors, the covariance shrunk towards
    `trace/D · I` by `shrink` (so that it stays well conditioned with few photos).

    Returns
    -------
    mean : (D,) float64
    precision : (D, D) float64, the inverse of the shrunk covariance
    """
    x = np.asarray(vectors, dtype=np.float64)
    if x.ndim != 2 or x.shape[0] < 2:
        raise SkyrouteError(f"need at least 2 feature vectors of shape (N, D), got {x.shape}")
    if not 0.0 < shrink <= 1.0:
        raise SkyrouteError(f"shrink must be in (0, 1], got {shrink}")
    mean = x.mean(axis=0)
    cov = np.cov(x, rowvar=False)
    d = cov.shape[0]
    avg = float(np.trace(cov)) / d
    shrunk = (1.0 - shrink) * cov + shrink * max(avg, 1e-12) * np.eye(d)
    return mean, np.linalg.inv(shrunk)


@dataclass(frozen=True)
class OODScore:
    """The feature score of one photo: mean window distance, and the threshold it is held to."""

    score: float
    threshold: float
    windows: int

    @property
    def in_domain(self) -> bool:
        return bool(self.score <= self.threshold)


@dataclass(frozen=True, eq=False)
class FeatureGaussian:
    """The fitted statistics of a segmenter's training windows, and the thresholds.

    `thresholds` holds `(windows, threshold)` pairs, fewest windows first: a photo with n
    windows is held to the threshold of the largest count <= n (the first one below it).
    """

    mean: np.ndarray
    precision: np.ndarray
    thresholds: tuple[tuple[int, float], ...]
    card: dict = field(default_factory=dict)

    @property
    def threshold(self) -> float:
        """The threshold of large photos (the most windows)."""
        return self.thresholds[-1][1]

    def threshold_for(self, windows: int) -> float:
        fit = [t for n, t in self.thresholds if n <= windows]
        return fit[-1] if fit else self.thresholds[0][1]

    def distances(self, vectors: np.ndarray) -> np.ndarray:
        """Mahalanobis distance / √D of each `(N, D)` window vector."""
        x = np.asarray(vectors, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != self.mean.shape[0]:
            raise SkyrouteError(f"feature vectors must be (N, {self.mean.shape[0]}), "
                                f"got {x.shape}")
        z = x - self.mean
        d2 = np.einsum("ij,jk,ik->i", z, self.precision, z)
        return np.sqrt(np.clip(d2, 0.0, None) / z.shape[1])

    def score(self, vectors: np.ndarray) -> OODScore:
        """The photo's score: the mean of its windows' distances."""
        d = self.distances(vectors)
        if d.size == 0:
            raise SkyrouteError("no feature windows to score")
        return OODScore(score=float(d.mean()), threshold=float(self.threshold_for(d.size)),
                        windows=int(d.size))


def pick_threshold(scores: np.ndarray, quantile: float = QUANTILE) -> float:
    """The `quantile` of validation scores: at most 1 - quantile of such photos flagged."""
    s = np.asarray(scores, dtype=np.float64)
    if s.size == 0 or not np.isfinite(s).all():
        raise SkyrouteError("need finite validation scores to pick a threshold")
    return float(np.quantile(s, quantile))


def pick_thresholds(scores: np.ndarray, windows: np.ndarray, quantile: float = QUANTILE
                    ) -> tuple[tuple[int, float], ...]:
    """One threshold per window count of the validation photos (`pick_threshold` of the
    photos with that many windows), never lower for fewer windows than for more."""
    s, n = np.asarray(scores, dtype=np.float64), np.asarray(windows)
    if s.shape != n.shape:
        raise SkyrouteError("need one window count per validation score")
    keys = sorted({int(k) for k in n})
    raw = [pick_threshold(s[n == k], quantile) for k in keys]
    steady = np.maximum.accumulate(raw[::-1])[::-1]  # fewer windows: at least as lenient
    return tuple((k, float(t)) for k, t in zip(keys, steady, strict=True))


# --------------------------------------------------------------------------- the check


@dataclass(frozen=True)
class DomainCheck:
    """Does the photo look like the training data? What `PerceptionResult.ood` holds.

    `in_domain` is False when the feature score is over its threshold or a sanity check
    fails, True when the score is under it and every check passes, and None when no
    statistics were fitted for the segmenter and every check passes (unknown). `reasons`
    says, in words, why it is out of domain.
    """

    in_domain: bool | None
    score: float | None
    threshold: float | None
    reasons: tuple[str, ...] = ()
    mask_fraction: float = 0.0
    navigable_fraction: float = 1.0

    def to_dict(self) -> dict:
        return {"in_domain": self.in_domain, "ood_score": self.score,
                "threshold": self.threshold, "reasons": list(self.reasons),
                "mask_fraction": self.mask_fraction,
                "navigable_fraction": self.navigable_fraction}

    def headline(self) -> str | None:
        """What is wrong, in one sentence, when the photo is out of domain; else None."""
        if self.in_domain is not False:
            return None
        return ("this photo looks unlike anything the models were trained on ("
                + "; ".join(self.reasons) + "): the route may be wrong where it looks sure")

    def warning(self) -> str | None:
        """One line for the user when the photo is out of domain (what and what to do)."""
        head = self.headline()
        if head is None:
            return None
        return (head + ". The models know drone photos of the synthetic city at about "
                "0.25 m per pixel and a few real ones: give --resolution (the photo is then "
                "resampled to what each network knows), --orthographic for an orthophoto, "
                "or train on your own labelled photos (docs/perception.md)")


def check_domain(score: OODScore | None, labels: np.ndarray, mask: np.ndarray | None,
                 *, what_mask: str = "mask", max_mask: float = MAX_MASK_FRACTION
                 ) -> DomainCheck:
    """The feature score plus the sanity checks on one perception.

    Parameters
    ----------
    score : the feature score of the photo, None when no statistics were fitted.
    labels : (H, W) predicted class ids of the ground the route is planned on.
    mask : (H, W) bool, the inpainting mask or hidden-ground estimate (None: no mask).
    what_mask : how to name the mask in a reason.
    max_mask : the largest share of the image the mask may cover in a photo like the
        training ones.
    """
    nav = float(navigable()[np.asarray(labels)].mean())
    masked = float(np.mean(mask)) if mask is not None else 0.0
    reasons = []
    if score is not None and not score.in_domain:
        reasons.append(f"out-of-domain score {score.score:.3f} > threshold {score.threshold:.3f}")
    if masked > max_mask:
        reasons.append(f"the {what_mask} covers {100 * masked:.0f}% of the image")
    if nav < MIN_NAVIGABLE_FRACTION and np.size(labels) >= ROAD_CHECK_PIXELS:
        reasons.append(f"only {100 * nav:.1f}% of the image is predicted road")
    if reasons:
        in_domain: bool | None = False
    else:
        in_domain = None if score is None else True
    return DomainCheck(in_domain=in_domain, score=None if score is None else score.score,
                       threshold=None if score is None else score.threshold,
                       reasons=tuple(reasons), mask_fraction=masked, navigable_fraction=nav)


# --------------------------------------------------------------------------- files


def stats_path(weights: str | os.PathLike) -> Path:
    """`NAME.ood.safetensors` beside a segmenter's `NAME.safetensors`."""
    p = Path(weights)
    return p.with_name(f"{p.stem}.ood.safetensors")


def save_gaussian(path: str | os.PathLike, mean: np.ndarray, precision: np.ndarray,
                  card: dict) -> Path:
    """Write the statistics (float32 tensors) and their card atomically."""
    import torch

    state = {"mean": torch.from_numpy(np.asarray(mean, np.float32)),
             "precision": torch.from_numpy(np.asarray(precision, np.float32))}
    return save_weights(state, path, card)


def load_gaussian(path: str | os.PathLike, segmenter_sha256: str | None = None
                  ) -> FeatureGaussian:
    """Load statistics, checking their checksum and that they were fitted to the segmenter
    with `segmenter_sha256` (statistics of another network would mean nothing)."""
    tensors, card = load_weights(path, framework="numpy")
    try:
        mean = np.asarray(tensors["mean"], np.float64)
        precision = np.asarray(tensors["precision"], np.float64)
        table = card.get("thresholds_by_windows") or {"1": card["threshold"]}
        thresholds = tuple(sorted((int(k), float(v)) for k, v in table.items()))
    except (KeyError, TypeError, ValueError, AttributeError) as e:
        raise SkyrouteError(f"out-of-domain statistics {path} are incomplete: {e}") from None
    if mean.ndim != 1 or precision.shape != (mean.size, mean.size) or not thresholds \
            or not all(np.isfinite(t) for _, t in thresholds):
        raise SkyrouteError(f"out-of-domain statistics {path} have bad shapes or thresholds")
    fitted_to = card.get("segmenter_sha256")
    if segmenter_sha256 is not None and fitted_to != segmenter_sha256:
        raise SkyrouteError(
            f"out-of-domain statistics {Path(path).name} were fitted to another segmenter "
            f"({str(fitted_to)[:12]}…, this one is {segmenter_sha256[:12]}…); "
            "refit them with `skyroute train ood`")
    return FeatureGaussian(mean=mean, precision=precision, thresholds=thresholds, card=card)
