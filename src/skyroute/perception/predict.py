"""MC-dropout prediction: numpy image in, probabilities and uncertainty maps out.

The trunk runs once per image (or tile); only the dropout branch is drawn n times, in one
batch, and its coarse logits are fused with the trunk's at full resolution one sample at a
time in one pass per pixel (`_moments.fused_moments`), so that memory stays at a few
`(K,H,W)` arrays. The network itself runs on a `protocols.NetRuntime`: ONNX Runtime where it is
installed (no torch import: `skyroute plan` starts seconds sooner), else torch.
"""

from __future__ import annotations

import importlib.util
import os
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from skyroute.classes import NAMES, NUM_CLASSES
from skyroute.errors import SkyrouteError
from skyroute.perception.netconfig import (
    STRIDE,
    NetConfig,
    check_tensors,
    grow_class_arrays,
    image_centre,
    input_array,
)
from skyroute.perception.noise import NoiseField
from skyroute.perception.ood import FeatureGaussian, OODScore, window_features

if TYPE_CHECKING:
    from skyroute.perception.network import SegNet
    from skyroute.protocols import NetRuntime

DEFAULT_WEIGHTS = "segmenter-default"
#: Resampling into a network's GSD range enlarges a photo at most this much, and shrinks
#: none below this side (pixels).
MAX_UPSAMPLE = 2.0
MIN_RESAMPLED_SIDE = 64
#: Ground sampling distance of the synthetic city's default camera (`world.scene`), m/px.
SYNTHETIC_GSD_M = 0.25
#: Tiles of at most this side are segmented at once (larger images are tiled with overlap).
TILE = 1024
#: Peak memory per pixel of `predict`, measured with the default `NetConfig` (256² to
#: 1536², 1 to 400 samples; `ru_maxrss`): the trunk's features once per tile, the dropout
#: branch once per sample and tile pixel, the full-size output maps, and with
#: `keep_samples` the kept samples (twice: tiled blending, CVaR's per-class weights).
TRUNK_BYTES_PER_PX = 1000
#: A visible head's maps come from the first this many of the MC samples: its labels need
#: few (the shipped amodal network's visible head on validation seeds 100000-100019, n = 20:
#: mIoU 0.8934 from 2 of the samples, 0.8942 from all 20), and each sample costs a pass
#: over every pixel (0.14 s of the 0.16 s that 20 cost at 512², one-off timing).
VISIBLE_SAMPLES = 2
SAMPLE_BYTES_PER_PX = 12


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


def as_rgb(image: np.ndarray) -> np.ndarray:
    """Validate an image and return it as `(H,W,3)` uint8 RGB (`io.images.check_image_array`
    with grey and RGBA accepted: both are common for drone frames read with other tools)."""
    from skyroute.io.images import check_image_array

    return check_image_array(image, min_side=1, any_channels=True)


def tile_starts(size: int, tile: int, overlap: int) -> list[int]:
    """Start offsets of tiles of `tile` pixels covering `size` with at least `overlap`.

    Shared by `Segmenter.predict` (tiles in memory) and `skyroute.tiled` (tiles as Dask
    tasks), so both cut and blend an image the same way. Every start is a multiple of the
    network stride, so a tile's feature cells are the whole image's and its dropout masks
    (keyed to absolute cells, `noise.NoiseField`) are the same; the last tile therefore
    ends at the image's end up to `STRIDE` − 1 pixels short of `tile` (padded as the
    image's end is).

    Examples
    --------
    >>> tile_starts(1000, 512, 128)
    [0, 384, 496]
    """
    if size <= tile:
        return [0]
    step = max(STRIDE, (tile - overlap) // STRIDE * STRIDE)
    last = -(-(size - tile) // STRIDE) * STRIDE
    return sorted(set(range(0, last, step)) | {last})


#: Overlap of neighbouring tiles and the pixels at each inner tile edge left out of the
#: blend (weight `MARGIN_WEIGHT`: there the network saw the tile's border instead of the
#: image), for the in-memory tiles and the tiled path alike. Chosen on validation scenes
#: 100000-100004 with the shipped networks (benchmarks/bench_tiled.py --parts seams,
#: docs/pipeline.md): 192 and 64 kept all 40 routes within 0.16 % (128 and 32: 5.1 %).
OVERLAP = 192
MARGIN = 64


def blend_margin(overlap: int) -> int:
    """The margin blended away at each inner tile edge for an `overlap`: `MARGIN`, at most
    half the overlap (a user's smaller `--overlap` keeps a hard cut at its middle).

    Examples
    --------
    >>> blend_margin(192), blend_margin(16)
    (64, 8)
    """
    return min(MARGIN, overlap // 2)
#: Blend weight of a tile's discarded margin: not 0, so that the image's own borders
#: (which only one tile covers) still normalise.
MARGIN_WEIGHT = 1e-6


def blend_ramp(n: int, overlap: int, margin: int = 0) -> np.ndarray:
    """1-D blending weight: 1 inside, rising linearly over `overlap` − 2·`margin` pixels
    after a `margin` at each end that is all but discarded (weight `MARGIN_WEIGHT`: there
    the tile saw its own border, not the image). A tile's weight is the outer product of
    its row and column ramps."""
    i = np.arange(n, dtype=np.float32)
    r = max(overlap - 2 * margin, 1)
    ramp = np.minimum(1.0, np.minimum((i + 0.5 - margin) / r, (n - i - 0.5 - margin) / r))
    return np.maximum(ramp, MARGIN_WEIGHT).astype(np.float32)


def predict_bytes(shape: tuple[int, int], samples: int, keep_samples: bool = False,
                  config: NetConfig | None = None, tile: int = TILE) -> int:
    """Estimated peak memory (bytes) of segmenting an image of `shape` with `samples` MC
    samples; widths other than the default scale the measured figures linearly."""
    cfg = config or NetConfig()
    base = NetConfig()
    h, w = int(shape[0]), int(shape[1])
    tile_px = min(h, tile) * min(w, tile)
    k = cfg.num_classes
    trunk = TRUNK_BYTES_PER_PX * cfg.widths[0] / base.widths[0]
    per_sample = SAMPLE_BYTES_PER_PX * (cfg.branch_width + cfg.widths[4] / 4) \
        / (base.branch_width + base.widths[4] / 4)
    heads = cfg.outputs // k
    need = tile_px * (trunk + samples * per_sample) + heads * h * w * 4 * (k + 3)
    if keep_samples:
        need += 2 * samples * k * h * w * 4
    return int(need)


def check_predict_memory(shape: tuple[int, int], samples: int, keep_samples: bool = False,
                         config: NetConfig | None = None, tile: int = TILE) -> None:
    """Refuse (`SkyrouteError`) a segmentation that would not fit in the memory left."""
    from skyroute.limits import check_memory

    check_memory(predict_bytes(shape, samples, keep_samples, config, tile),
                 f"segmenting {shape[1]}x{shape[0]} pixels with {samples} MC samples",
                 "use fewer samples (--samples) or a smaller image")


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
            from skyroute.perception.torch_runtime import TorchRuntime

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
        from skyroute.limits import check_memory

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
        from skyroute.perception._moments import fused_moments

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
        return self._blend(shape, ((t, self._sample(tr, t, n, noise, keep))
                                   for t, tr in trunks))

    def _blend(self, shape: tuple[int, int], parts) -> tuple[tuple, ...]:
        """The whole image's moments, per head, from `(tile, heads' moments)` pairs: one
        tile is taken as it is; several are blended with overlap ramps (`blend_ramp`)."""
        h, w = shape
        sums = norm = None
        for tile, heads in parts:
            if tile == (0, 0, h, w):
                return heads
            if sums is None:  # per head: p, U, mean entropy, and any kept samples
                sums = [[None if a is None else np.zeros(a.shape[:-2] + (h, w), np.float32)
                         for a in moments] for moments in heads]
                norm = np.zeros((h, w), np.float32)
            r0, c0, r1, c1 = tile
            margin = blend_margin(self.overlap)
            wt = np.outer(blend_ramp(r1 - r0, self.overlap, margin),
                          blend_ramp(c1 - c0, self.overlap, margin))
            for into, moments in zip(sums, heads, strict=True):
                for acc, a in zip(into, moments, strict=True):
                    if acc is not None:
                        acc[..., r0:r1, c0:c1] += a * wt
            norm[r0:r1, c0:c1] += wt
        for into in sums:
            for acc in into:
                if acc is not None:
                    acc /= norm
        return tuple(tuple(into) for into in sums)

    @property
    def gsd_range(self) -> tuple[float, float]:
        """Ground sampling distances (m/px) the network was trained at: the card's
        `gsd_range_m`, else the synthetic camera's 0.25 m spread by the training's scale
        augmentation."""
        return _card_gsd_range(self.card)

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


def trunk_pass_bytes(tiles: list[tuple[int, int, int, int]],
                     config: NetConfig | None = None) -> int:
    """Estimated memory (bytes) a `TrunkPass` holds and needs to build: each tile's fine
    logits (float32, K per pixel) and its 1/8 and 1/16 features (overlaps counted in every
    tile that holds them), and the largest tile's trunk while it runs."""
    cfg = config or NetConfig()
    px = [(r1 - r0) * (c1 - c0) for r0, c0, r1, c1 in tiles]
    held = sum(px) * 4 * (cfg.outputs + cfg.widths[3] / 64 + cfg.widths[4] / 256)
    trunk = max(px) * TRUNK_BYTES_PER_PX * cfg.widths[0] / NetConfig().widths[0]
    return int(held + trunk)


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
    import cv2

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
        out = _finish(mp, resize(p.uncertainty), ment, sp, p.ood)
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


def _finish(
    mp: np.ndarray, u: np.ndarray, ment: np.ndarray, sp: np.ndarray | None,
    ood: OODScore | None = None,
) -> Prediction:
    """Turn (blended) per-pixel moments into the public maps."""
    from skyroute.perception._moments import labels_and_entropy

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


def _finish_heads(heads: tuple[tuple, ...], ood: OODScore | None) -> Prediction:
    """The first head's `Prediction`, a second head's as its `visible`."""
    pred = _finish(*heads[0], ood)
    if len(heads) > 1:
        pred = replace(pred, visible=_finish(*heads[1], ood))
    return pred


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
    >>> a = _finish(np.array([[[0.9]], [[0.1]], [[0.0]]], np.float32), *[np.zeros((1, 1),
    ...             np.float32)] * 2, None)
    >>> b = _finish(np.array([[[0.2]], [[0.2]], [[0.6]]], np.float32), *[np.zeros((1, 1),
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
    out = _finish(mp, u.astype(np.float32), np.zeros_like(u, dtype=np.float32), sp, pred.ood)
    return Prediction(mean_probs=out.mean_probs, labels=out.labels,
                      uncertainty=out.uncertainty, entropy=out.entropy,
                      mutual_information=np.clip(mi, 0.0, None).astype(np.float32),
                      sample_probs=sp, ood=pred.ood)


RUNTIMES = ("auto", "onnx", "torch")


def pick_runtime(runtime: str = "auto") -> str:
    """The runtime that will run a network: "onnx" (ONNX Runtime, no torch import) when
    asked for or, with "auto", when onnxruntime is installed; else "torch".

    Examples
    --------
    >>> pick_runtime("torch")
    'torch'
    """
    if runtime not in RUNTIMES:
        raise SkyrouteError(f"runtime must be one of {', '.join(RUNTIMES)}, got {runtime!r}")
    if runtime != "auto":
        if runtime == "onnx" and importlib.util.find_spec("onnxruntime") is None:
            raise SkyrouteError("runtime 'onnx' needs the onnxruntime package "
                                "(pip install onnxruntime)")
        return runtime
    return "onnx" if importlib.util.find_spec("onnxruntime") is not None else "torch"


def _check_card(card: dict) -> None:
    """Refuse a card whose fields `Segmenter` reads later are of the wrong kind (a card is
    a file: untrusted)."""
    classes = card.get("classes")
    if classes is not None and not (isinstance(classes, list)
                                    and all(isinstance(c, str) for c in classes)):
        raise SkyrouteError(f"model card: classes must be a list of class names, got {classes!r}")
    training = card.get("training")
    if training is not None and not isinstance(training, dict):
        raise SkyrouteError(f"model card: training must be an object, got {training!r}")
    _card_gsd_range(card)


def _card_gsd_range(card: dict) -> tuple[float, float]:
    """`Segmenter.gsd_range` from a card: its `gsd_range_m`, else the synthetic camera's
    GSD spread by the training's scale augmentation (0.75-1.33 unless the card says);
    a pair that is not two numbers 0 < low <= high is refused."""
    name, pair = "gsd_range_m", card.get("gsd_range_m")
    if pair is None:
        t = card.get("training") or {}
        name, pair = "training.scale_min/max", [t.get("scale_min", 0.75),
                                                t.get("scale_max", 1.33)]
    ok = (isinstance(pair, list) and len(pair) == 2
          and all(isinstance(v, int | float) and not isinstance(v, bool) for v in pair))
    if not (ok and all(np.isfinite(v) and v > 0 for v in pair) and pair[0] <= pair[1]):
        raise SkyrouteError(f"model card: {name} must be two numbers 0 < low <= high, "
                            f"got {pair!r}")
    lo, hi = float(pair[0]), float(pair[1])
    return (lo, hi) if name == "gsd_range_m" else (SYNTHETIC_GSD_M / hi, SYNTHETIC_GSD_M / lo)


def build_segmenter(tensors: dict, card: dict, *, ood: FeatureGaussian | None = None,
                    ood_problem: str | None = None, runtime: str = "torch",
                    threads: int | None = None) -> Segmenter:
    """A Segmenter from loaded tensors (torch tensors for `runtime` "torch", numpy arrays
    for "onnx") and their model card; clear errors on a mismatch. `threads`: ONNX
    Runtime's (None: every CPU this process may use; torch keeps its own setting)."""
    config = NetConfig.from_dict(card.get("config") or {})
    if config.num_classes > NUM_CLASSES:
        raise SkyrouteError(
            f"weights are for {config.num_classes} classes, skyroute has {NUM_CLASSES}"
        )
    _check_card(card)
    classes = card.get("classes")
    if classes is not None and list(classes) != list(NAMES[: len(classes)]):
        raise SkyrouteError(f"weights were trained for classes {classes}, not {list(NAMES)}")
    check_tensors(tensors, config)
    if runtime == "onnx":
        from skyroute.perception.onnx_runtime import OrtRuntime

        tensors, config = grow_class_arrays(tensors, config, NUM_CLASSES)
        return Segmenter(OrtRuntime(tensors, config, threads), card, ood=ood,
                         ood_problem=ood_problem)
    from skyroute.perception.network import SegNet, grow_classes

    # a network from an older, shorter class table: the appended classes get probability 0
    tensors, config = grow_classes(tensors, config, NUM_CLASSES)
    net = SegNet(config)
    try:
        net.load_state_dict(tensors, strict=True)
    except RuntimeError as e:
        first = str(e).strip().splitlines()[0:3]
        raise SkyrouteError(f"weights do not fit the network: {' '.join(first)}") from None
    return Segmenter(net, card, ood=ood, ood_problem=ood_problem)


def segmenter_file(name: str | os.PathLike) -> Path:
    """The weights file of a segmenter: a shipped name ("default", "amodal",
    "segmenter-default") or a path to a `.safetensors` file (which may not exist).

    Examples
    --------
    >>> segmenter_file("amodal").name, str(segmenter_file("runs/x.safetensors"))
    ('segmenter-amodal.safetensors', 'runs/x.safetensors')
    """
    from skyroute.io.weights import resolve

    ref = str(name)
    if not ref.endswith(".safetensors") and os.sep not in ref and "/" not in ref:
        ref = ref if ref.startswith("segmenter-") else f"segmenter-{ref}"
    elif not ref.endswith(".safetensors"):
        raise SkyrouteError(f"weights path must end in .safetensors: {name}")
    return resolve(ref)[0]


def load_segmenter(name: str | os.PathLike = "default", runtime: str = "auto",
                   threads: int | None = None) -> Segmenter:
    """Load a segmenter: a shipped name ("default") or a path to a `.safetensors` file.

    The checksum in the model card is verified before anything is read (never a pickle).
    The out-of-domain statistics beside the weights (`NAME.ood.safetensors`) are loaded
    too when they exist and were fitted to these weights; else `ood` is None and
    `ood_problem` says why. `runtime` (`pick_runtime`): what runs the network; "auto"
    takes ONNX Runtime where it is installed (the same numbers as torch to about 1e-5);
    `threads` its thread count (None: every CPU this process may use).
    """
    from skyroute.io.weights import load_weights
    from skyroute.perception.ood import load_gaussian, stats_path

    use = pick_runtime(runtime)
    target = segmenter_file(name)
    tensors, card = load_weights(target, framework="numpy" if use == "onnx" else "torch")
    stats = stats_path(target)
    ood, problem = None, None
    if stats.is_file():
        try:
            ood = load_gaussian(stats, card.get("sha256"))
        except SkyrouteError as e:
            problem = str(e)
    else:
        problem = (f"no out-of-domain statistics for {target.name} "
                   f"(fit them with `skyroute train ood`)")
    return build_segmenter(tensors, card, ood=ood, ood_problem=problem, runtime=use,
                           threads=threads)
