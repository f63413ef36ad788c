"""Scoring a segmenter while it trains: whole-image logits, validation IoU, a temperature.

Used by the segmenter trainer (validation each epoch, the temperature at the end) and by
calibration (`image_logit_parts`). The network runs as the runtimes run it: a synthetic
photo's nadir is its centre, a real photo is taken as orthographic.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from skyroute.classes import NAMES, NUM_CLASSES, navigable
from skyroute.datasets.colourmasks import coarse_confusion, coarse_groups
from skyroute.perception.metrics import CalibrationBins, confusion, iou_from_confusion
from skyroute.perception.network import SegNet, image_centre, network_input
from skyroute.training.losses import mc_nll

BUILDING_ID = NAMES.index("building")

Sample = tuple[np.ndarray, np.ndarray, np.ndarray | None]  # image, labels, hidden mask


def image_logit_parts(
    net: SegNet, image: np.ndarray, samples: int, gen: torch.Generator | None,
    p: float | None = None, orthographic: bool = False,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The trunk's logits `(1,K,H,W)` and the branch's, upsampled, `(samples,K,H,W)` for one
    image, before the temperature (their sum is `SegNet.fuse`'s); a synthetic photo's nadir
    is its centre, a real photo is taken as `orthographic`. (2K channels for a network
    with a visible head, which training and calibration never get: `--init` drops the
    head, calibration refuses it.)

    Examples
    --------
    >>> from skyroute.perception.network import NetConfig
    >>> net = SegNet(NetConfig(widths=(4, 4, 8, 8, 8), branch_width=4)).eval()
    >>> fine, coarse = image_logit_parts(net, np.zeros((32, 48, 3), np.uint8), 2, None)
    >>> tuple(fine.shape) == (1, NUM_CLASSES, 32, 48), coarse.shape[0]
    (True, 2)
    """
    h, w = image.shape[:2]
    x = torch.from_numpy(image).permute(2, 0, 1)[None].float().contiguous()
    xp = network_input(x, net.config, None if orthographic else image_centre((h, w)))
    fine, f3, f4 = net.trunk(xp)
    coarse = F.interpolate(net.branch(f3, f4, samples, gen, p), size=fine.shape[-2:],
                           mode="bilinear")
    return fine[..., :h, :w], coarse[..., :h, :w]


def _image_logits(
    net: SegNet, image: np.ndarray, samples: int, gen: torch.Generator | None, p: float | None,
    orthographic: bool = False,
) -> torch.Tensor:
    """Full-resolution logits `(samples,K,H,W)` for one image (before the temperature)."""
    fine, coarse = image_logit_parts(net, image, samples, gen, p, orthographic)
    return coarse.add_(fine)


def validate(net: SegNet, samples: list[Sample], hidden: bool = False
             ) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Confusion matrix of the deterministic (dropout-averaged) network on whole images.

    With `hidden`, also the navigable-or-not confusion `(2,2)` on the hidden ground (the
    samples' hidden masks, building footprints left out): what an amodal network is for.

    Examples
    --------
    >>> from skyroute.perception.network import NetConfig
    >>> net = SegNet(NetConfig(widths=(4, 4, 8, 8, 8), branch_width=4)).eval()
    >>> samples = [(np.zeros((32, 32, 3), np.uint8), np.zeros((32, 32), np.uint8), None)]
    >>> int(validate(net, samples).sum()), validate(net, samples, hidden=True)[1].shape
    (1024, (2, 2))
    """
    was_training = net.training
    net.eval()
    cm = np.zeros((NUM_CLASSES, NUM_CLASSES), np.int64)
    nav_cm = np.zeros((2, 2), np.int64)
    nav = navigable()
    with torch.inference_mode():
        for image, labels, occ in samples:
            pred = _image_logits(net, image, 1, None, 0.0)[0].argmax(0).numpy()
            cm += confusion(labels, pred)
            if hidden and occ is not None:
                where = occ & (labels != BUILDING_ID)
                nav_cm += confusion(nav[labels[where]], nav[pred[where]], 2)
    net.train(was_training)
    return (cm, nav_cm) if hidden else cm


def validate_coarse(net: SegNet, samples: list[Sample]) -> dict[str, float]:
    """Coarse-class IoU (`colourmasks.coarse_groups`) of the deterministic network on real
    photos with class-set labels; classes absent from the truth are left out.

    Examples
    --------
    >>> from skyroute.perception.network import NetConfig
    >>> net = SegNet(NetConfig(widths=(4, 4, 8, 8, 8), branch_width=4)).eval()
    >>> sets = np.ones((32, 32), np.uint16)  # every pixel: road
    >>> list(validate_coarse(net, [(np.zeros((32, 32, 3), np.uint8), sets, None)]))
    ['road']
    """
    was_training = net.training
    net.eval()
    groups = coarse_groups()
    cm = np.zeros((len(groups) + 1,) * 2, np.int64)
    with torch.inference_mode():
        for image, sets, _ in samples:
            pred = _image_logits(net, image, 1, None, 0.0, orthographic=True)[0].argmax(0).numpy()
            cm += coarse_confusion(sets, pred)
    net.train(was_training)
    iou = iou_from_confusion(cm)
    return {name: float(iou[g]) for g, (name, _) in enumerate(groups) if cm[g].sum() > 0}


def fit_temperature(
    net: SegNet,
    samples: list[Sample],
    mc: int,
    seed: int,
    pixels: int = 4096,
) -> tuple[float, float, float]:
    """Temperature T minimising the NLL of the MC-mean probabilities on validation pixels.

    Returns `(T, ece_before, ece_after)` on those pixels. One scalar cannot overfit, and the
    arg-max (hence mIoU) is unchanged; it only makes `mean_probs` honest.

    Examples
    --------
    >>> from skyroute.perception.network import NetConfig
    >>> net = SegNet(NetConfig(widths=(4, 4, 8, 8, 8), branch_width=4)).eval()
    >>> samples = [(np.zeros((32, 32, 3), np.uint8), np.zeros((32, 32), np.uint8), None)]
    >>> t, before, after = fit_temperature(net, samples, 2, 0, pixels=64)
    >>> 0.4 <= round(t, 6) <= 3.0  # the grid tried
    True
    """
    rng = np.random.default_rng(seed)
    gen = torch.Generator().manual_seed(seed)
    net.eval()
    logit_rows, label_rows = [], []
    with torch.inference_mode():
        for image, labels, _ in samples:
            logits = _image_logits(net, image, mc, gen, None)  # (n,K,H,W)
            n, k = logits.shape[:2]
            flat = logits.reshape(n, k, -1)
            idx = torch.from_numpy(rng.choice(flat.shape[-1], min(pixels, flat.shape[-1]),
                                              replace=False))
            logit_rows.append(flat[:, :, idx])
            label_rows.append(torch.from_numpy(labels.reshape(-1)[idx.numpy()].astype(np.int64)))
    logits = torch.cat(logit_rows, dim=-1)  # (n,K,P)
    labels = torch.cat(label_rows)

    def mean_probs(t: float) -> torch.Tensor:
        return torch.softmax(logits / t, dim=1).mean(0)  # (K,P)

    def nll(t: float) -> float:
        return mc_nll(logits / t, labels)

    grid = np.exp(np.linspace(np.log(0.4), np.log(3.0), 61))
    best = min(grid, key=nll)

    def ece(t: float) -> float:
        cb = CalibrationBins()
        cb.add(mean_probs(t).numpy()[:, None, :], labels.numpy()[None, :])
        return cb.ece()

    return float(best), ece(1.0), ece(float(best))
