"""MC-dropout prediction: numpy image in, probabilities and uncertainty maps out.

The trunk runs once per image (or tile); only the dropout branch is drawn n times, in one
batch, and its coarse logits are fused with the trunk's at full resolution one sample at a
time in one pass per pixel (`_moments.fused_moments`), so that memory stays at a few
`(K,H,W)` arrays. The network itself runs on a `protocols.NetRuntime`: ONNX Runtime where it is
installed (no torch import: `skyroute plan` starts seconds sooner), else torch.

`Segmenter` and `TrunkPass` live here; the result (`Prediction`) and the step that makes
it from moments in `prediction`, the tiles and their blending in `tiles`, the memory
estimates in `memory`, and loading a shipped or trained segmenter in `load`.
"""

from __future__ import annotations

import os
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

from skyroute.errors import SkyrouteError
from skyroute.io.images import check_image_array
from skyroute.limits import check_memory
from skyroute.perception.card import card_gsd_range
from skyroute.perception.memory import check_predict_memory, trunk_pass_bytes
from skyroute.perception.netconfig import STRIDE, NetConfig, image_centre, input_array
from skyroute.perception.noise import NoiseField
from skyroute.perception.ood import FeatureGaussian, OODScore, window_features
from skyroute.perception.prediction import Prediction, moments_to_maps
from skyroute.perception.tiles import OVERLAP, TILE, blend_tiles, tile_starts

if TYPE_CHECKING:
    from skyroute.perception.network import SegNet
    from skyroute.protocols import NetRuntime

#: Resampling into a network's GSD range enlarges a photo at most this much, and shrinks
#: none below this side (pixels).
MAX_UPSAMPLE = 2.0
MIN_RESAMPLED_SIDE = 64

#: A visible head's maps come from the first this many of the MC samples: its labels need
#: few (the shipped amodal network's visible head on validation seeds 100000-100019, n = 20:
#: mIoU 0.8934 from 2 of the samples, 0.8942 from all 20), and each sample costs a pass
#: over every pixel (0.14 s of the 0.16 s that 20 cost at 512², one-off timing).
VISIBLE_SAMPLES = 2


def as_rgb(image: np.ndarray) -> np.ndarray:
    """Validate an image and return it as `(H,W,3)` uint8 RGB (`io.images.check_image_array`
    with grey and RGBA accepted: both are common for drone frames read with other tools)."""
    return check_image_array(image, min_side=1, any_channels=True)


class Segmenter:
    """A trained Bayesian segmentation network with its model card.

    Build one with `load_segmenter`; `predict` is a pure function of its arguments (no
    global RNG state is read or changed). `ood` holds the statistics of its training
    features (or None, with the reason in `ood_problem`); with them every prediction is
    scored for being out of domain, at no extra network pass.
    """

    def __init__(
        self, net: NetRuntime | SegNet, card: dict | None = None, *, tile: int = TILE,
        overlap: int = OVERLAP,
        ood: FeatureGaussian | None = None, ood_problem: str | None = None,
    ) -> None:
        if tile < STRIDE or tile % STRIDE or not 0 <= overlap < tile:
            raise SkyrouteError(
                f"tile must be a positive multiple of {STRIDE} and overlap in [0, tile), "
                f"got tile={tile}, overlap={overlap}"
            )
        if hasattr(net, "state_dict"):  # a torch SegNet
            from skyroute.perception.torch_runtime import TorchRuntime  # lazy: torch

            net = TorchRuntime(net)
        self.runtime = net
        self.card = dict(card or {})
        self.tile = tile
        self.overlap = overlap
        self.ood = ood
        self.ood_problem = ood_problem

    @property
    def config(self) -> NetConfig:
        return self.runtime.config

    @property
    def net(self) -> SegNet:
        """The network as a torch `SegNet` (imports torch; built from the ONNX runtime's
        weights when that runs it): for training-side code and tests."""
        return self.runtime.torch_module()

    @property
    def num_classes(self) -> int:
        return self.config.num_classes

    @property
    def reads_nadir(self) -> bool:
        """Whether `predict`'s `nadir` matters: a network with a lean field."""
        return bool(self.config.lean_field)

    def predict(
        self,
        image: np.ndarray,
        samples: int = 20,
        seed: int | None = None,
        keep_samples: bool = False,
        resolution: float | None = None,
        nadir: tuple[float, float] | str | None = "centre",
        offset: tuple[int, int] = (0, 0),
    ) -> Prediction:
        """Segment one image with `samples` MC-dropout draws.

        Parameters
        ----------
        image : (H,W,3) uint8 RGB (grayscale and RGBA are converted), any size; sides are
            padded to the network stride and images larger than `tile` are tiled with overlap.
        samples : number of MC samples n >= 1 (the paper uses 20).
        seed : same seed, same samples; None draws fresh randomness from the OS.
        keep_samples : also return the `(n,K,H,W)` sample probabilities.
        resolution : the photo's ground sampling distance in metres per pixel, if known.
            A photo finer or coarser than the network's `gsd_range` is resampled to its
            nearest end, segmented there, and the maps resampled back: the result always
            has the input's pixels. None (unknown) segments the photo as it is.
        nadir : where the photo's nadir (the image point below the camera) is: "centre"
            (a nadir photo), `(row, col)` in this image's pixels (whatever `offset` is:
            the offset only keys the dropout), or None for an orthographic image (an
            orthomosaic: nothing leans). Only a network with a lean field
            (`NetConfig.lean_field`, `reads_nadir`) reads it.
        offset : `(row, col)` of the image's top-left pixel in a larger image it was cut
            from (a tile). Dropout masks are keyed to absolute cells (`noise.NoiseField`),
            so with the same seed a tile gets the masks the whole image gets there (exactly
            when the offset is a multiple of 16, as `tile_starts` makes it).
        """
        rgb = as_rgb(image)
        nadir = _nadir(nadir, rgb.shape[:2])
        factor = self.resample_factor(resolution)
        if factor != 1.0:
            return self._predict_resampled(rgb, factor, samples, seed, keep_samples,
                                           nadir, offset)
        samples = _check_samples(samples)
        check_predict_memory(rgb.shape[:2], samples, keep_samples, self.config, self.tile)
        noise = _noise(seed, offset)
        windows: list[np.ndarray] = []
        x = rgb.transpose(2, 0, 1)[None]  # input_array makes the float copy
        # tile by tile, the trunk's outputs dropped as soon as the tile is sampled
        scored = windows if self.ood is not None else None
        trunks = ((t, self._trunk(x, t, nadir, scored)) for t in self._tiles(*rgb.shape[:2]))
        moments = self._draw(rgb.shape[:2], trunks, samples, noise, keep_samples)
        return _finish_heads(moments, self._score(windows))

    def trunk_pass(self, image: np.ndarray, resolution: float | None = None,
                   nadir: tuple[float, float] | str | None = "centre",
                   offset: tuple[int, int] = (0, 0)) -> TrunkPass:
        """Run the trunk over the photo once and keep its outputs: MC samples at any count
        are drawn from them later (`TrunkPass.predict`), and the out-of-domain score is known
        before any is drawn.

        Why: pipeline's "auto" needs the score to decide whether it wants a few samples
        (the visible labels beside the amodal network) or many (the photo segmented as it
        is); with one trunk pass it pays for the trunk once either way.
        `trunk_pass(image, r, nadir, offset).predict(n, seed, keep)` equals
        `predict(image, n, seed, keep, r, nadir, offset)`; it holds every tile's trunk
        outputs at once (`predict` holds one tile's).

        Examples
        --------
        >>> from skyroute.perception.network import SegNet
        >>> seg = Segmenter(SegNet())
        >>> image = np.zeros((32, 48, 3), np.uint8)
        >>> once = seg.trunk_pass(image)
        >>> few, many = once.predict(samples=2, seed=0), once.predict(samples=6, seed=0)
        >>> bool(np.allclose(many.mean_probs, seg.predict(image, 6, seed=0).mean_probs))
        True
        """
        rgb = as_rgb(image)
        h, w = rgb.shape[:2]
        nadir = _nadir(nadir, (h, w))
        factor = self.resample_factor(resolution)
        back = None
        if factor != 1.0:
            small, nadir, offset, back = _resampled(rgb, factor, nadir, offset)
            rgb = small
        tiles = self._tiles(*rgb.shape[:2])
        check_memory(trunk_pass_bytes(tiles, self.config),
                     f"keeping the trunk's outputs for {rgb.shape[1]}x{rgb.shape[0]} pixels",
                     "use a smaller image")
        windows: list[np.ndarray] = []
        x = rgb.transpose(2, 0, 1)[None]
        scored = windows if self.ood is not None else None
        trunks = [(t, self._trunk(x, t, nadir, scored)) for t in tiles]
        return TrunkPass(self, rgb.shape[:2], trunks, self._score(windows), tuple(offset),
                         back)

    def _score(self, windows: list[np.ndarray]) -> OODScore | None:
        """The out-of-domain score of a photo's feature windows (None without statistics)."""
        if self.ood is None or not windows:
            return None
        return self.ood.score(np.concatenate(windows).astype(np.float64))

    def _tiles(self, h: int, w: int) -> list[tuple[int, int, int, int]]:
        """`(r0, c0, r1, c1)` of each tile; one, the whole image, when it fits."""
        if h <= self.tile and w <= self.tile:
            return [(0, 0, h, w)]
        return [(r0, c0, min(r0 + self.tile, h), min(c0 + self.tile, w))
                for r0 in tile_starts(h, self.tile, self.overlap)
                for c0 in tile_starts(w, self.tile, self.overlap)]

    def _trunk(self, x: np.ndarray, tile: tuple[int, int, int, int],
               nadir: tuple[float, float] | None, windows: list | None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The trunk on one tile of `x` `(1,3,H,W)` (uint8-range); with `windows` (a list),
        the tile's feature windows are appended to it."""
        r0, c0, r1, c1 = tile
        fine, f3, f4 = self.runtime.trunk(
            input_array(x[..., r0:r1, c0:c1], self.config, nadir, (r0, c0)))
        if windows is not None:
            windows.append(window_features(f3, f4))
        return fine, f3, f4

    def _sample(self, trunk: tuple[np.ndarray, np.ndarray, np.ndarray],
                tile: tuple[int, int, int, int], n: int, noise: NoiseField, keep: bool
                ) -> tuple[tuple, ...]:
        """Per-pixel moments of one tile from its trunk outputs and `n` branch samples, one
        tuple per head (the ground's, then any visible head's).

        Each holds the mean of p, U (variance over samples, ddof=0, averaged over classes),
        the mean per-sample entropy and, with `keep` (first head only), the samples; a
        visible head's come from the first `VISIBLE_SAMPLES` samples. Tiles blend these
        linearly.
        """
        r0, c0, r1, c1 = tile
        h, w = r1 - r0, c1 - c0
        fine, f3, f4 = trunk
        coarse = self.runtime.branch(f3, f4, n, noise.shifted(r0, c0))
        # numba's import and kernel load are paid on `warm_planner_in_background`'s thread
        from skyroute.perception._moments import fused_moments  # lazy: numba

        k = self.config.num_classes
        heads = []
        for i in range(self.config.outputs // k):
            part = slice(i * k, (i + 1) * k)
            kept = keep and i == 0
            keep_buf = np.empty((n if kept else 0, k, h, w), np.float32)
            drawn = coarse[:, part] if i == 0 else coarse[:VISIBLE_SAMPLES, part]
            mean_p, u, ment = fused_moments(drawn, fine[0, part, :h, :w], keep_buf)
            heads.append((mean_p, u, ment, keep_buf if kept else None))
        return tuple(heads)

    def _draw(self, shape: tuple[int, int], trunks, n: int, noise: NoiseField, keep: bool
              ) -> tuple[tuple, ...]:
        """The whole image's moments, per head, from `(tile, trunk outputs)` pairs (a
        generator: `predict` runs each tile's trunk only when it is sampled)."""
        return blend_tiles(shape, ((t, self._sample(tr, t, n, noise, keep))
                                    for t, tr in trunks), self.overlap)

    @property
    def gsd_range(self) -> tuple[float, float]:
        """Ground sampling distances (m/px) the network was trained at: the card's
        `gsd_range_m`, else the synthetic camera's 0.25 m spread by the training's scale
        augmentation."""
        return card_gsd_range(self.card)

    def resample_factor(self, resolution: float | None) -> float:
        """Scale (output side / input side) that brings a photo of `resolution` m/px into
        `gsd_range`; 1 when unknown or already inside. A photo coarser than the range is
        enlarged at most `MAX_UPSAMPLE` times (more invents no detail and costs memory).

        Examples
        --------
        >>> from skyroute.perception.network import SegNet
        >>> seg = Segmenter(SegNet(), {"gsd_range_m": [0.2, 0.5]})
        >>> seg.resample_factor(0.1), seg.resample_factor(0.3), seg.resample_factor(1.0)
        (0.5, 1.0, 2.0)
        """
        if resolution is None:
            return 1.0
        r = float(resolution)
        if not (np.isfinite(r) and r > 0):
            raise SkyrouteError(f"resolution must be > 0 metres per pixel, got {resolution!r}")
        lo, hi = self.gsd_range
        return min(r / min(max(r, lo), hi), MAX_UPSAMPLE)

    def _predict_resampled(self, rgb: np.ndarray, factor: float, samples: int,
                           seed: int | None, keep: bool,
                           nadir: tuple[float, float] | None,
                           offset: tuple[int, int] = (0, 0)) -> Prediction:
        small, nadir, offset, back = _resampled(rgb, factor, nadir, offset)
        p = self.predict(small, samples=samples, seed=seed, keep_samples=keep, nadir=nadir,
                         offset=offset)
        return p if back is None else back(p)

    def features(self, image: np.ndarray,
                 nadir: tuple[float, float] | str | None = "centre") -> np.ndarray:
        """`(N, D)` float64 window vectors of the trunk's features (`ood.window_features`),
        tile by tile as `predict` computes them: what the out-of-domain statistics fit."""
        rgb = as_rgb(image)
        nadir = _nadir(nadir, rgb.shape[:2])
        out: list[np.ndarray] = []
        x = rgb.transpose(2, 0, 1)[None]
        for t in self._tiles(*rgb.shape[:2]):
            self._trunk(x, t, nadir, out)
        return np.concatenate(out).astype(np.float64)


class TrunkPass:
    """The trunk's outputs over every tile of one photo (`Segmenter.trunk_pass`), and the
    photo's out-of-domain score (`ood`): `predict` draws MC samples from them at any count
    without running the trunk again."""

    def __init__(self, segmenter: Segmenter, shape: tuple[int, int], trunks: list,
                 ood: OODScore | None, offset: tuple[int, int], back=None) -> None:
        self._seg = segmenter
        self._shape = shape
        self._trunks = trunks
        self._offset = offset
        self._back = back
        self.ood = ood

    def predict(self, samples: int = 20, seed: int | None = None,
                keep_samples: bool = False) -> Prediction:
        """What `Segmenter.predict` gives for the photo with these arguments."""
        samples = _check_samples(samples)
        check_predict_memory(self._shape, samples, keep_samples, self._seg.config,
                             self._seg.tile)
        moments = self._seg._draw(self._shape, self._trunks, samples,
                                  _noise(seed, self._offset), keep_samples)
        p = _finish_heads(moments, self.ood)
        return p if self._back is None else self._back(p)


def _check_samples(samples) -> int:
    if isinstance(samples, bool) or not isinstance(samples, int | np.integer) or samples < 1:
        raise SkyrouteError(f"samples must be an integer >= 1, got {samples!r}")
    return int(samples)


def _noise(seed: int | None, offset: tuple[int, int]) -> NoiseField:
    """The dropout masks' field for `seed` (None: fresh from the OS) at a tile's `offset`."""
    if seed is None:
        seed = int.from_bytes(os.urandom(8), "little") >> 1
    elif isinstance(seed, bool) or not isinstance(seed, int | np.integer):
        raise SkyrouteError(f"seed must be an integer or None, got {seed!r}")
    r_off, c_off = (int(v) for v in offset)
    return NoiseField(int(seed) % (1 << 63), r_off, c_off)


def _resampled(rgb: np.ndarray, factor: float, nadir: tuple[float, float] | None,
               offset: tuple[int, int]):
    """The photo resampled by `factor` for a network's GSD range, its nadir and offset
    there, and a function taking the small image's `Prediction` back to the photo's pixels
    (None when the factor changes no side)."""
    import cv2  # OpenCV: off the start-up path of `skyroute plan` until a photo is resampled

    h, w = rgb.shape[:2]
    factor = max(factor, min(1.0, MIN_RESAMPLED_SIDE / min(h, w)))
    sh, sw = max(1, round(h * factor)), max(1, round(w * factor))
    if (sh, sw) == (h, w):
        return rgb, nadir, offset, None
    small = cv2.resize(rgb, (sw, sh), interpolation=cv2.INTER_AREA if factor < 1
                       else cv2.INTER_LINEAR)
    if nadir is not None:  # pixel centres: x -> (x + 0.5) * f - 0.5
        nadir = ((nadir[0] + 0.5) * sh / h - 0.5, (nadir[1] + 0.5) * sw / w - 0.5)
    # a tile's place in the resampled image (on the 16-grid only if the factor allows)
    offset = (round(offset[0] * sh / h), round(offset[1] * sw / w))

    def resize(a: np.ndarray) -> np.ndarray:  # (..., sh, sw) -> (..., h, w), bilinear
        flat = a.reshape(-1, sh, sw)
        out = np.stack([cv2.resize(m, (w, h), interpolation=cv2.INTER_LINEAR)
                        for m in flat])
        return out.reshape(a.shape[:-2] + (h, w))

    def back(p: Prediction) -> Prediction:
        mp = resize(p.mean_probs)
        mp /= mp.sum(axis=0, keepdims=True)
        ment = resize(p.entropy - p.mutual_information)  # the mean per-sample entropy
        sp = None if p.sample_probs is None else resize(p.sample_probs)
        out = moments_to_maps(mp, resize(p.uncertainty), ment, sp, p.ood)
        return out if p.visible is None else replace(out, visible=back(p.visible))

    return small, nadir, offset, back


def _nadir(nadir: tuple[float, float] | str | None, shape: tuple[int, int]
           ) -> tuple[float, float] | None:
    """`predict`'s nadir argument as pixel coordinates (or None: orthographic)."""
    if nadir is None:
        return None
    if isinstance(nadir, str):
        if nadir != "centre":
            raise SkyrouteError(f"nadir must be 'centre', (row, col) or None, got {nadir!r}")
        return image_centre(shape)
    try:
        r, c = (float(v) for v in nadir)
    except (TypeError, ValueError):
        raise SkyrouteError(f"nadir must be 'centre', (row, col) or None, got {nadir!r}"
                            ) from None
    if not (np.isfinite(r) and np.isfinite(c)):
        raise SkyrouteError(f"nadir must be finite, got {nadir!r}")
    return r, c


def _finish_heads(heads: tuple[tuple, ...], ood: OODScore | None) -> Prediction:
    """The first head's `Prediction`, a second head's as its `visible`."""
    pred = moments_to_maps(*heads[0], ood)
    if len(heads) > 1:
        pred = replace(pred, visible=moments_to_maps(*heads[1], ood))
    return pred
