"""Training losses and scoring rules, shared by the trainers and calibration.

`partial_label_loss` (class sets from coarse real labels), `class_weights` (inverse
frequency), `mc_nll` (the NLL of MC-mean probabilities, which temperatures are fitted by)
and `navigable_loss` (a segmentation critic's navigable-or-not verdict).
"""

from __future__ import annotations

import math

import numpy as np
import torch

from skyroute.classes import NUM_CLASSES, navigable


def partial_label_loss(logits: torch.Tensor, sets: torch.Tensor, class_weights: torch.Tensor,
                       pixel_weights: torch.Tensor | None = None) -> torch.Tensor:
    """Weighted mean of `-log Σ_{k∈S} p_k` over pixels, S the pixel's set of allowed classes.

    `sets` `(B,H,W)` int64 holds bit masks (bit k = class k, 0 = ignored): a fine label is a
    one-class set, where this is the cross-entropy; a coarse label ("vegetation" for trees
    and grass) lets the network split its probability among the classes it stands for.
    A pixel weighs the mean class weight of its set (times `pixel_weights`).

    Examples
    --------
    >>> logits = torch.zeros(1, 3, 1, 2)
    >>> sets = torch.tensor([[[0b001, 0b011]]])  # class 0; class 0 or 1
    >>> loss = partial_label_loss(logits, sets, torch.ones(3))
    >>> round(loss.item(), 4) == round((math.log(3) + math.log(1.5)) / 2, 4)
    True
    """
    k = logits.shape[1]
    bits = ((sets[:, None] >> torch.arange(k, device=sets.device)[None, :, None, None]) & 1)
    bits = bits.bool()
    logp = torch.log_softmax(logits.float(), 1)
    valid = sets != 0
    ll = torch.logsumexp(logp.masked_fill(~bits, -math.inf), 1)
    ll = torch.where(valid, ll, torch.zeros_like(ll))
    w = (bits.float() * class_weights[None, :, None, None]).sum(1) \
        / bits.sum(1).clamp_min(1).float()
    if pixel_weights is not None:
        w = w * pixel_weights
    w = w * valid
    return -(ll * w).sum() / w.sum().clamp_min(1e-12)


def class_weights(labels: list[np.ndarray], power: float,
                  sets: list[np.ndarray] = ()) -> torch.Tensor:
    """Loss weight per class ∝ frequency^-power; a coarse set counts 1/|S| to each member.

    Classes no pixel allows weigh 0; the frequency-weighted mean weight is 1.

    Examples
    --------
    >>> w = class_weights([np.array([0, 0, 0, 1], np.uint8)], 1.0)
    >>> round(float(w[0]), 3), round(float(w[1]), 3), float(w[2])
    (0.667, 2.0, 0.0)
    """
    counts = np.zeros(NUM_CLASSES, np.float64)
    for lab in labels:
        counts += np.bincount(lab.ravel(), minlength=NUM_CLASSES)[:NUM_CLASSES]
    for st in sets:
        codes, n = np.unique(st, return_counts=True)
        for code, c in zip(codes.tolist(), n.tolist(), strict=True):
            members = [k for k in range(NUM_CLASSES) if code >> k & 1]
            for k in members:
                counts[k] += c / len(members)
    freq = counts / max(counts.sum(), 1.0)
    w = np.where(freq > 0, np.maximum(freq, 1e-4) ** -power, 0.0)
    w = w / max((w * freq).sum(), 1e-12)  # frequency-weighted mean 1: the loss scale stays
    return torch.tensor(w, dtype=torch.float32)


def mc_nll(logits: torch.Tensor, labels: torch.Tensor) -> float:
    """Mean NLL of the MC-mean probabilities: `logits` `(n, K, P)`, one row a sample
    (already divided by any temperature), `labels` `(P,)`.

    Examples
    --------
    >>> import math, torch
    >>> round(mc_nll(torch.zeros(2, 4, 3), torch.tensor([0, 1, 3])), 4) == round(math.log(4), 4)
    True
    """
    if labels.dtype == torch.bool:  # (K, P) members: a partial label's set of classes
        p = (torch.softmax(logits, 1).mean(0) * labels).sum(0)
    else:
        p = torch.softmax(logits, 1).mean(0).gather(0, labels[None])[0]
    return float(-torch.log(p.clamp_min(1e-12)).mean())


def navigable_loss(logits: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
    """Binary cross-entropy of the critic's P(navigable) against the labels' (255: ignored).

    The planner's cost depends on little more than whether a pixel is navigable, so this is
    the part of the critic's verdict that moves routes; the 7-class loss also asks for
    sidewalk against grass under a tree, which no route cares about.

    Examples
    --------
    >>> road = torch.zeros(1, 1, 1, dtype=torch.long)  # class 0, navigable
    >>> loss = navigable_loss(torch.zeros(1, NUM_CLASSES, 1, 1), road)
    >>> round(float(loss), 4) == round(-math.log(navigable().mean()), 4)
    True
    """
    nav = torch.from_numpy(navigable()[: logits.shape[1]])  # a critic from a shorter table
    seen = labels != 255
    log_p = torch.log_softmax(logits, 1)
    log_nav = torch.logsumexp(log_p[:, nav], 1)
    log_not = torch.logsumexp(log_p[:, ~nav], 1)
    truth = nav[labels.clamp(max=len(nav) - 1)]
    picked = torch.where(truth, log_nav, log_not)
    return -(picked[seen]).mean()
