"""The result of segmenting one image (`Prediction`), the step that turns per-pixel
moments into its maps (`moments_to_maps`: the in-memory tiles and the tiled path share
it), and the mixing of two networks' predictions (`fill_classes`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from skyroute.perception.ood import OODScore


@dataclass(frozen=True)
class Prediction:
    """What the segmenter says about one image (arrays follow DESIGN.md conventions).

    Attributes
    ----------
    mean_probs : (K,H,W) float32
        Mean over the n MC samples of the class probabilities.
    labels : (H,W) uint8
        Arg-max of `mean_probs`.
    uncertainty : (H,W) float32
        The paper's U: variance over samples (numpy's `var`, ddof=0) averaged over classes.
    entropy : (H,W) float32
        Predictive entropy of `mean_probs`, in nats.
    mutual_information : (H,W) float32
        Entropy minus the mean per-sample entropy (BALD), in nats: the model's own doubt.
    sample_probs : (n,K,H,W) float32 or None
        The samples themselves, kept only with `keep_samples=True`.
    ood : OODScore or None
        How unlike the training photos the image looks, from the network's own features
        (`skyroute.perception.ood`); None when no statistics were fitted for the network.
    visible : Prediction or None
        What the camera sees, from the network's second head (`NetConfig.visible_head`:
        an amodal network that also labels the photo), from the first `VISIBLE_SAMPLES`
        of the same MC samples (none kept); None for a network with one head.
    """

    mean_probs: np.ndarray
    labels: np.ndarray
    uncertainty: np.ndarray
    entropy: np.ndarray
    mutual_information: np.ndarray
    sample_probs: np.ndarray | None = None
    ood: OODScore | None = None
    visible: Prediction | None = None

    @property
    def samples(self) -> int | None:
        return None if self.sample_probs is None else int(self.sample_probs.shape[0])


def moments_to_maps(
    mp: np.ndarray, u: np.ndarray, ment: np.ndarray, sp: np.ndarray | None,
    ood: OODScore | None = None,
) -> Prediction:
    """Turn (blended) per-pixel moments into the public maps: `mp` the mean probabilities
    `(K,H,W)`, `u` the paper's U, `ment` the mean per-sample entropy, `sp` any kept samples.

    Examples
    --------
    >>> mp = np.array([[[0.75]], [[0.25]]], np.float32)
    >>> zero = np.zeros((1, 1), np.float32)
    >>> p = moments_to_maps(mp, zero, zero, None)
    >>> int(p.labels[0, 0]), round(float(p.entropy[0, 0]), 3)
    (0, 0.562)
    """
    from skyroute.perception._moments import labels_and_entropy  # lazy: numba

    uncertainty = u.astype(np.float32, copy=False)
    mp = mp.astype(np.float32, copy=False)
    labels, ent = labels_and_entropy(mp)
    mi = np.clip(ent - ment, 0.0, None).astype(np.float32)
    return Prediction(
        mean_probs=mp,
        labels=labels,
        uncertainty=uncertainty,
        entropy=ent,
        mutual_information=mi,
        sample_probs=sp,
        ood=ood,
    )


def fill_classes(pred: Prediction, other: Prediction, first_unknown: int) -> Prediction:
    """`pred` with the classes from id `first_unknown` on taken from `other`.

    For a network trained on an older, shorter class table (it gives those classes next
    to no probability): where `other` (a network that knows them) gives them mass m, `pred`'s
    own classes share 1 − m. The amodal network of the synthetic city knows no water, but
    water is flat ground that the camera sees, so the visible segmenter's word on it stands.
    `pred`'s own classes are renormalised first: its outputs for the classes it never learnt
    are small but not zero (more so at a higher temperature), and a mixture that summed to
    less than 1 would be refused by the risk measures. U and the mutual information mix the
    same way; the entropy is that of the result.

    Examples
    --------
    >>> import numpy as np
    >>> a = moments_to_maps(np.array([[[0.9]], [[0.1]], [[0.0]]], np.float32), *[np.zeros((1, 1),
    ...             np.float32)] * 2, None)
    >>> b = moments_to_maps(np.array([[[0.2]], [[0.2]], [[0.6]]], np.float32), *[np.zeros((1, 1),
    ...             np.float32)] * 2, None)
    >>> [round(float(v), 2) for v in fill_classes(a, b, 2).mean_probs[:, 0, 0]]
    [0.36, 0.04, 0.6]
    """
    m = other.mean_probs[first_unknown:].sum(axis=0)  # (H,W)
    keep = 1.0 - m
    own = pred.mean_probs[:first_unknown]
    mp = np.concatenate([own * (keep / np.maximum(own.sum(axis=0), 1e-12)),
                         other.mean_probs[first_unknown:]]).astype(np.float32)
    u = keep * pred.uncertainty + m * other.uncertainty
    mi = keep * pred.mutual_information + m * other.mutual_information
    sp = None
    if pred.sample_probs is not None:
        own_s = pred.sample_probs[:, :first_unknown]
        sp = np.concatenate([own_s * (keep / np.maximum(own_s.sum(axis=1), 1e-12))[:, None],
                             np.broadcast_to(other.mean_probs[first_unknown:],
                                             (pred.sample_probs.shape[0],)
                                             + other.mean_probs[first_unknown:].shape)],
                            axis=1).astype(np.float32)
        mp = sp.mean(axis=0)  # the mean of the samples, as everywhere
    out = moments_to_maps(mp, u.astype(np.float32), np.zeros_like(u, dtype=np.float32), sp,
                          pred.ood)
    return Prediction(mean_probs=out.mean_probs, labels=out.labels,
                      uncertainty=out.uncertainty, entropy=out.entropy,
                      mutual_information=np.clip(mi, 0.0, None).astype(np.float32),
                      sample_probs=sp, ood=pred.ood)
