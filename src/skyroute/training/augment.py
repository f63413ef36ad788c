"""Augmentation of segmenter training crops: geometry, colour and sim-to-real photometry.

Every draw comes from the numpy Generator the trainer passes in, in a fixed order, so a
seed gives the same crops on every machine.
"""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F

from skyroute.perception.network import lean_field


def augment_crop(
    image: np.ndarray,
    labels: np.ndarray,
    crop: int,
    rng: np.random.Generator,
    scale: tuple[float, float] = (0.75, 1.33),
    extra: np.ndarray | None = None,
    photometric: float = 0.0,
    nadir: tuple[float, float] | None = None,
) -> tuple[torch.Tensor, ...]:
    """One augmented training crop: `(3,crop,crop)` float in [0,255] and `(crop,crop)` int64.

    Random scale (a window of crop/s pixels resized to crop), position, flips, 90° rotation
    (a drone photo has no preferred heading) and colour jitter (brightness, contrast,
    saturation, per-channel gain: sun, haze and cameras differ). `extra`, an `(H,W)`
    integer map aligned with the labels (the occlusion mask), gets the same geometry and is
    returned third; the random draws are the same with or without it. `photometric` > 0
    adds what separates a rendered city from a real photo (`photometric_jitter`); at 0 the
    draws are exactly those of earlier versions, so old training commands still reproduce.
    With `nadir` (row, col in the image), the crop's `(2,crop,crop)` lean field
    (`network.lean_field`) comes last: the same geometry, applied to where things lean.

    Examples
    --------
    >>> labels = np.zeros((40, 40), np.uint8)
    >>> image = np.zeros((40, 40, 3), np.uint8)
    >>> img, lab = augment_crop(image, labels, 16, np.random.default_rng(0))
    >>> tuple(img.shape), tuple(lab.shape), lab.dtype
    ((3, 16, 16), (16, 16), torch.int64)
    """
    h, w = labels.shape
    s = math.exp(rng.uniform(math.log(scale[0]), math.log(scale[1])))
    win = max(8, min(round(crop / s), h, w))
    r0 = int(rng.integers(0, h - win + 1))
    c0 = int(rng.integers(0, w - win + 1))
    img = torch.from_numpy(np.ascontiguousarray(image[r0 : r0 + win, c0 : c0 + win]))
    img = img.permute(2, 0, 1).float().contiguous()
    maps = [labels] if extra is None else [labels, extra]
    lab = torch.from_numpy(np.stack([m[r0 : r0 + win, c0 : c0 + win] for m in maps])
                           .astype(np.int64))
    # the nadir in crop pixels: moved by the window, scaled with it, then flipped and turned
    # with the image (pixel centres: x -> (x + 0.5) * f - 0.5)
    f = crop / win
    nr, nc = (None, None) if nadir is None else \
        ((nadir[0] - r0 + 0.5) * f - 0.5, (nadir[1] - c0 + 0.5) * f - 0.5)
    if win != crop:
        img = F.interpolate(img[None], size=(crop, crop), mode="bilinear",
                            antialias=win > crop)[0]
        lab = F.interpolate(lab[None].float(), size=(crop, crop), mode="nearest")[0]
        lab = lab.long()
    if rng.random() < 0.5:
        img, lab = img.flip(-1), lab.flip(-1)
        nc = None if nc is None else crop - 1 - nc
    k = int(rng.integers(0, 4))
    if k:
        img, lab = torch.rot90(img, k, (-2, -1)), torch.rot90(lab, k, (-2, -1))
        for _ in range(k if nr is not None else 0):  # rot90: (r, c) -> (crop - 1 - c, r)
            nr, nc = crop - 1 - nc, nr
    b, c, sat = rng.uniform(0.8, 1.2, size=3)
    gain = torch.from_numpy(rng.uniform(0.93, 1.07, size=(3, 1, 1)).astype(np.float32))
    gray = img.mean(0, keepdim=True)
    img = (img - gray) * float(sat) + gray
    mean = img.mean()
    img = ((img - mean) * float(c) + mean) * float(b) * gain
    img = img.clamp_(0.0, 255.0).contiguous()
    if photometric > 0:
        img = photometric_jitter(img, rng, photometric)
    out = (img, lab[0].contiguous()) + (() if extra is None else (lab[1].contiguous(),))
    if nadir is not None:
        out += (lean_field((crop, crop), (nr, nc))[0],)
    return out


def photometric_jitter(img: torch.Tensor, rng: np.random.Generator, strength: float = 1.0
                       ) -> torch.Tensor:
    """Sim-to-real photometric augmentation of a `(3,H,W)` float [0,255] crop.

    Hue rotation, gamma, haze (a veil towards a bright colour), Gaussian blur, sensor noise
    and JPEG compression, each drawn with a probability and an amount scaled by
    `strength`: real cameras, atmospheres and compressions differ far more than the
    renderer's one look.

    Examples
    --------
    >>> img = torch.full((3, 8, 8), 128.0)
    >>> out = photometric_jitter(img, np.random.default_rng(0))
    >>> tuple(out.shape), bool(out.min() >= 0 and out.max() <= 255)
    ((3, 8, 8), True)
    """
    import cv2  # OpenCV: loaded when a crop or a sample first needs it

    s = float(strength)
    x = img
    if rng.random() < 0.5 * min(s, 1.0):  # hue: rotate the chroma around the grey axis
        ang = rng.uniform(-0.35, 0.35) * s
        gray = x.mean(0, keepdim=True)
        d = x - gray
        cos, sin = math.cos(ang), math.sin(ang) / math.sqrt(3.0)
        r, g, b = d[0], d[1], d[2]
        d = torch.stack([cos * r + sin * (b - g), cos * g + sin * (r - b),
                         cos * b + sin * (g - r)])
        x = (gray + d).clamp(0.0, 255.0)
    if rng.random() < 0.5 * min(s, 1.0):
        gamma = math.exp(rng.uniform(-0.35, 0.35) * s)
        x = 255.0 * (x / 255.0).clamp_min(1e-6) ** gamma
    if rng.random() < 0.3 * min(s, 1.0):
        veil = torch.from_numpy(rng.uniform(170, 255, size=(3, 1, 1)).astype(np.float32))
        a = float(rng.uniform(0.0, 0.35 * s))
        x = x * (1 - a) + veil * a
    arr = x.permute(1, 2, 0).numpy().astype(np.float32)
    if rng.random() < 0.4 * min(s, 1.0):
        sigma = float(rng.uniform(0.3, 1.5 * s))
        arr = cv2.GaussianBlur(arr, (0, 0), sigma)
    if rng.random() < 0.4 * min(s, 1.0):
        arr = arr + rng.normal(0.0, rng.uniform(1.0, 6.0 * s), arr.shape).astype(np.float32)
    arr = np.clip(arr, 0.0, 255.0)
    if rng.random() < 0.5 * min(s, 1.0):
        q = int(rng.integers(max(10, int(90 - 60 * s)), 96))
        ok, enc = cv2.imencode(".jpg", arr.astype(np.uint8)[..., ::-1],
                               [cv2.IMWRITE_JPEG_QUALITY, q])
        if ok:
            arr = cv2.imdecode(enc, cv2.IMREAD_COLOR)[..., ::-1].astype(np.float32)
    return torch.from_numpy(np.ascontiguousarray(arr)).permute(2, 0, 1).contiguous()


