"""Tiled perception: overlapping tiles as Dask tasks, blended into disk-backed maps.

The client (this process) cuts the spooled image into the same overlapping tiles as
`Segmenter.predict` (`tile_starts`), sends each tile's pixels with its task, and blends
what comes back with the same linear ramps (`blend_ramp`) into raw arrays in a `Scratch`
folder: the mean probabilities, U, the mean per-sample entropy (for the entropy and the
mutual information) and the hidden-ground mask. Workers only compute: they
load the networks once (`ModelsPlugin`) and need no shared file system, so the same code
runs on a `LocalCluster` of this machine's cores or on a remote `distributed` cluster. At
most a few tiles are in flight per worker, so memory does not grow with the image.

Dropout masks are keyed to absolute image cells (`perception.noise.NoiseField`: the run's
seed and the tile's corner), so a tile gets the masks the untiled pass gets there, and the
result does not depend on which worker ran which tile or in which order. With a known
resolution each network resamples its tile into its GSD range and maps the result back to
the tile's pixels (`Segmenter.predict(..., resolution=)`), as the in-memory path does with
the whole photo.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from tqdm import tqdm

from skyroute.classes import NUM_CLASSES
from skyroute.errors import SkyrouteError
from skyroute.perception.netconfig import STRIDE
from skyroute.perception.ood import OODScore
from skyroute.perception.prediction import Prediction, moments_to_maps
from skyroute.perception.tiles import OVERLAP, blend_margin, blend_ramp, tile_starts
from skyroute.pipeline import (
    PerceptionResult,
    auto_choice,
    chosen_by_text,
    domain_check,
    perception_needs,
)
from skyroute.tiled.cluster import (  # noqa: F401 - dask_client: the API
    PLUGIN,
    _models_plugin,
    _worker_factor,
    _worker_ood,
    _worker_tile,
    dask_client,
)
from skyroute.tiled.store import Scratch, bands
from skyroute.tiled.task import weight_tile

#: Default tile side and overlap of the tiled path, in the network's pixels (a photo that
#: is resampled into the network's GSD range is cut in tiles that become these). 512²
#: tiles segment at about 4.4 µs per pixel on one core against 10 µs at 1024² (measured,
#: 20 samples), and keep each worker near 0.5 GB. The overlap and the discarded margin
#: (`perception.tiles.OVERLAP`, `MARGIN`, shared with the in-memory tiles) were chosen on
#: validation scenes (benchmarks/bench_tiled.py --parts seams, docs/pipeline.md).
TILE = 512
#: Largest tile side in input pixels when a fine photo is cut into tiles that the network
#: sees shrunk (the tile's maps come back at input pixels: 9 classes × 4 B per pixel).
MAX_INPUT_TILE = 2048
#: Tasks in flight per worker: enough to keep every worker busy while the client blends.
IN_FLIGHT_PER_WORKER = 2
#: Rows per band when the blended sums are normalised (fewer for very wide images: at
#: most `FINISH_PIXELS` per band).
FINISH_ROWS = 256
FINISH_PIXELS = 2**20
#: Modes the tiled path runs: those whose every stage is local to a tile. "inpaint" is
#: not among them: its auto mask dilates by ~150 px and its fill looks across the image.
#: "auto" is decided before the tiles run, from up to `AUTO_TILES` of them (`choose_mode`).
TILED_MODES = ("auto", "amodal", "raw")
#: Tiles, spread over the image, whose out-of-domain score decides "auto".
AUTO_TILES = 4


@dataclass(frozen=True)
class Window:
    """One tile: rows `r0:r1`, columns `c0:c1`."""

    r0: int
    r1: int
    c0: int
    c1: int


def tile_grid(shape: tuple[int, int], tile: int, overlap: int) -> list[Window]:
    """The tiles covering an image of `shape`, row-major, as `Segmenter.predict` cuts them."""

    h, w = shape
    return [Window(r0, min(r0 + tile, h), c0, min(c0 + tile, w))
            for r0 in tile_starts(h, tile, overlap) for c0 in tile_starts(w, tile, overlap)]


def network_pixels(shape: tuple[int, int], tile: int, overlap: int) -> float:
    """Pixels the networks see per pixel of an image of `shape` cut into `tile`² tiles
    that overlap by at least `overlap`: the tiled path's extra work over one pass.

    Examples
    --------
    >>> round(network_pixels((4096, 4096), 512, 192), 2), network_pixels((1024, 1024), 1024, 192)
    (2.64, 1.0)
    """
    grid = tile_grid(shape, tile, overlap)
    return sum((w.r1 - w.r0) * (w.c1 - w.c0) for w in grid) / (shape[0] * shape[1])


def coverage(size: int, tile: int, overlap: int, margin: int = 0) -> np.ndarray:
    """Sum of the tiles' 1-D ramps along one axis: the blend's normaliser is the outer
    product of the row and column coverage (tile weights are separable)."""

    out = np.zeros(size, np.float32)
    for s in tile_starts(size, tile, overlap):
        e = min(s + tile, size)
        out[s:e] += blend_ramp(e - s, overlap, margin)
    return out


def input_tiling(tile: int, overlap: int, margin: int, factor: float) -> tuple[int, int, int]:
    """Tile, overlap and margin in input pixels for a photo the network sees resampled by
    `factor` (`Segmenter.resample_factor`): tiles that become `tile` network pixels, on the
    16-grid, at most `MAX_INPUT_TILE`; overlap and margin scaled alike.

    Examples
    --------
    >>> input_tiling(512, 128, 32, 1.0), input_tiling(512, 128, 32, 0.5)
    ((512, 128, 32), (1024, 256, 64))
    """

    if factor == 1.0:
        return tile, overlap, margin
    t = min(MAX_INPUT_TILE, max(2 * STRIDE, round(tile / factor / STRIDE) * STRIDE))
    scale = t / tile
    ov = min(round(overlap * scale), t // 2 - 1)
    return t, ov, min(round(margin * scale), ov // 2)


def choose_mode(scratch: Scratch, shape: tuple[int, int], client: Any, *, seed: int,
                tile: int, overlap: int, resolution: float | None,
                nadir: tuple[float, float] | None) -> tuple[str, str, tuple[str, ...]]:
    """What "auto" runs on the whole image: `pipeline.auto_choice` of the segmenter's
    out-of-domain score of up to `AUTO_TILES` windows spread over it (the in-memory path
    scores the whole photo), so that every tile runs the same mode.

    Parameters
    ----------
    scratch, shape : the spooled "image" and its `(H, W)`.
    client : a `distributed.Client` whose workers run the amodal mode's plugin (it loads
        the segmenter too).
    seed, resolution, nadir : as for the tiles.
    tile, overlap : the tiling in network pixels. The scored windows are at least `TILE`
        network pixels on a side whatever `tile` is (in input pixels, `input_tiling` at the
        segmenter's resampling factor): a small window has too little context (a synthetic
        192² photo scores 0.96 times the threshold, each of its 64² tiles 1.25–1.5 times).

    Returns
    -------
    `(mode, why, notes)`, as `auto_choice`.
    """

    factor = client.submit(_worker_factor, "raw", resolution, pure=False).result()
    side, ov, _ = input_tiling(max(tile, TILE), min(overlap, max(tile, TILE) // 2 - 1), 0,
                               factor)
    grid = tile_grid(shape, side, ov)
    picks = sorted({int(i) for i in np.linspace(0, len(grid) - 1, min(AUTO_TILES, len(grid)))
                    .round()})
    futures = []
    for i in picks:
        win = grid[i]
        px = scratch.rows("image", win.r0, win.r1)
        pixels = np.array(px[:, win.c0:win.c1])
        del px
        futures.append(client.submit(_worker_ood, pixels, seed, (win.r0, win.c0), resolution,
                                     tile_nadir(nadir, win), pure=False))
    scores = [s for s in client.gather(futures) if s is not None]
    what = "the image" if len(picks) == 1 else f"the image ({len(picks)} windows of it)"
    return auto_choice(_combined_score(scores, {}), what)


def tile_nadir(nadir: tuple[float, float] | None, win: Window
               ) -> tuple[float, float] | None:
    """The image's nadir in a tile's own pixels (None stays None: orthographic).

    Examples
    --------
    >>> tile_nadir((511.5, 511.5), Window(384, 896, 0, 512))
    (127.5, 511.5)
    """
    return None if nadir is None else (nadir[0] - win.r0, nadir[1] - win.c0)


def perceive_tiled(scratch: Scratch, shape: tuple[int, int], client, *, mode: str,
                   samples: int, seed: int, tile: int = TILE, overlap: int | None = None,
                   margin: int | None = None, resolution: float | None = None,
                   nadir: tuple[float, float] | None = None, show_progress: bool = False):
    """Segment the spooled image "image" of `scratch` tile by tile on `client`.

    `nadir` is the image's nadir in its pixels for a network with a lean field (the
    image centre for one big perspective photo), None for an orthomosaic.

    `tile`, `overlap` (default `OVERLAP`) and `margin` (default `blend_margin(overlap)`) are in the
    network's pixels: with a `resolution` that the network resamples by a factor f, tiles
    are cut at `input_tiling`'s sizes.

    Writes "probs" `(H,K,W)` float32, "u", "entropy", "mi" `(H,W)` float32, "labels"
    `(H,W)` uint8 and "hidden" `(H,W)` bool into `scratch` and returns a
    `pipeline.PerceptionResult` whose arrays are read-only maps of those files, with the fields
    of the in-memory path's (the entropy and mutual information of the blended moments, as
    `Segmenter.predict` blends its own tiles).
    """

    overlap, margin = _check_tiling(mode, tile, overlap, margin)
    timings: dict[str, float] = {}
    t = time.perf_counter()
    asked = mode
    plugin_mode = "amodal" if "amodal" in perception_needs(mode) else mode
    client.register_plugin(_models_plugin(plugin_mode), name=PLUGIN)
    timings["load_models"] = time.perf_counter() - t
    chosen_by, notes = None, ()
    if mode == "auto":
        t = time.perf_counter()
        mode, why, notes = choose_mode(scratch, shape, client, seed=seed, tile=tile,
                                       overlap=overlap, resolution=resolution, nadir=nadir)
        timings["choose_mode"] = time.perf_counter() - t
        chosen_by = chosen_by_text(asked, mode, why)
    factor = client.submit(_worker_factor, mode, resolution, pure=False).result()
    tile, overlap, margin = input_tiling(tile, overlap, margin, factor)

    h, w = shape
    k = NUM_CLASSES
    scratch.create("probs", (h, k, w), np.float32)
    scratch.create("u", (h, w), np.float32)
    scratch.create("mi", (h, w), np.float32)  # the mean per-sample entropy until _finish
    if mode == "amodal":
        scratch.create("mask_sum", (h, w), np.float32)

    def submit(win: Window):
        px = scratch.rows("image", win.r0, win.r1)
        pixels = np.array(px[:, win.c0:win.c1])
        del px
        return client.submit(_worker_tile, pixels, mode, samples, seed, (win.r0, win.c0),
                             resolution, tile_nadir(nadir, win), overlap, margin,
                             key=f"skyroute-tile-{win.r0}-{win.c0}-{time.time_ns()}",
                             pure=False)

    t = time.perf_counter()
    cards, scores = _segment_tiles(scratch, client, tile_grid(shape, tile, overlap), submit,
                                   show_progress)
    timings["segment"] = time.perf_counter() - t
    t = time.perf_counter()
    _finish(scratch, shape, tile, overlap, mode, margin)
    timings["blend"] = time.perf_counter() - t

    labels = scratch.full("labels")
    hidden = scratch.full("hidden")
    pred = Prediction(mean_probs=scratch.full("probs").transpose(1, 0, 2), labels=labels,
                      uncertainty=scratch.full("u"), entropy=scratch.full("entropy"),
                      mutual_information=scratch.full("mi"),
                      ood=_combined_score(scores, cards))
    image = scratch.full("image")
    return PerceptionResult(image=image, mask=hidden, inpainted=image, prediction=pred,
                            masker="none", inpainter="none", samples=int(samples),
                            seed=int(seed), timings=timings, models=cards, perception=mode,
                            visible=None, ood=domain_check(pred.ood, mode, labels, hidden),
                            chosen_by=chosen_by, notes=notes, asked=asked)


def _check_tiling(mode: str, tile: int, overlap: int | None, margin: int | None
                  ) -> tuple[int, int]:
    """The tiled path's mode, tile, overlap (default `OVERLAP`) and margin (default
    `blend_margin(overlap)`), checked: `(overlap, margin)`."""

    overlap = OVERLAP if overlap is None else overlap
    if mode not in TILED_MODES:
        raise SkyrouteError(f"the tiled path runs perception {' or '.join(TILED_MODES)}, not "
                            f"{mode!r} (its mask and fill look across the whole image)")
    if tile < 2 * STRIDE or tile % STRIDE or not 0 <= overlap < tile // 2:
        raise SkyrouteError(f"--tile must be a multiple of {STRIDE} of at least {2 * STRIDE} "
                            f"and --overlap in [0, tile/2), got tile {tile}, overlap {overlap}")
    margin = blend_margin(overlap) if margin is None else margin
    if not 0 <= margin <= overlap // 2:
        raise SkyrouteError(f"the tile margin must be in [0, overlap/2], got {margin}")
    return overlap, margin


def _segment_tiles(scratch: Scratch, client: Any, grid: list[Window], submit: Any,
                   show_progress: bool) -> tuple[dict, list]:
    """Every tile of `grid` through `submit(win)` (a future of `_worker_tile`), at most
    `IN_FLIGHT_PER_WORKER` per worker at a time, each added into the running sums as it
    comes back: the model cards and the tiles' out-of-domain scores."""
    from distributed import as_completed

    nworkers = max(1, len(client.scheduler_info().get("workers", {})))
    pending = iter(grid)
    cards: dict = {}
    scores: list = []
    futures = {}
    for win in [next(pending) for _ in range(min(len(grid), IN_FLIGHT_PER_WORKER * nworkers))]:
        futures[submit(win)] = win
    done = as_completed(list(futures))
    bar = tqdm(total=len(grid), unit="tile", desc="skyroute: tiles", file=sys.stderr,
               disable=not show_progress, leave=False)
    try:
        for fut in done:
            win = futures.pop(fut)
            res = fut.result()
            fut.release()
            _add_tile(scratch, win, res)
            cards = cards or res["cards"]
            if res["ood"] is not None:
                scores.append(res["ood"])
            bar.update(1)
            nxt = next(pending, None)
            if nxt is not None:
                new = submit(nxt)
                futures[new] = nxt
                done.add(new)
    finally:
        bar.close()
        for fut in futures:
            fut.cancel()
    return cards, scores


def _add_tile(scratch: Scratch, win: Window, weighted: dict) -> None:
    """Add one weighted tile (`weight_tile`) into the running sums."""
    probs = scratch.rows("probs", win.r0, win.r1, write=True)
    probs[:, :, win.c0:win.c1] += weighted["probs"]
    del probs  # unmapped without a flush: the page cache holds the sums for the next
    # tile and `_finish`, and the kernel writes them back in its own time (a flush per tile
    # wrote every mapped full-width row: 0.12 s of the client's 0.2 s per tile at 2048²)
    names = ("u", "mi") + (("mask_sum",) if "mask_sum" in scratch else ())
    maps = weighted["maps"]
    if len(maps) != len(names):
        raise SkyrouteError(f"a worker returned {len(maps)} maps for the {len(names)} sums of "
                            "this perception: is the same skyroute installed on every worker?")
    for name, arr in zip(names, maps, strict=True):
        out = scratch.rows(name, win.r0, win.r1, write=True)
        out[:, win.c0:win.c1] += arr
        del out


def _blend(scratch: Scratch, win: Window, res: dict, overlap: int, margin: int = 0) -> None:
    """Add one tile's maps (`tile_prediction`'s), weighted by its ramps, into the running
    sums: what a worker and the client do between them."""
    _add_tile(scratch, win, weight_tile(res, overlap, margin))


def _finish(scratch: Scratch, shape: tuple[int, int], tile: int, overlap: int,
            mode: str, margin: int = 0) -> None:
    """Divide the sums by the blend's weight band by band; labels, entropy and mutual
    information (`predict`'s own formulas, on the blended moments) and hidden ground."""

    h, w = shape
    cov_r, cov_c = coverage(h, tile, overlap, margin), coverage(w, tile, overlap, margin)
    scratch.create("labels", (h, w), np.uint8)
    scratch.create("hidden", (h, w), np.bool_)
    scratch.create("entropy", (h, w), np.float32)
    for r0, r1 in bands(h, max(1, min(FINISH_ROWS, FINISH_PIXELS // w))):
        norm = np.outer(cov_r[r0:r1], cov_c)
        probs = scratch.rows("probs", r0, r1, write=True)
        probs /= norm[:, None, :]
        u = scratch.rows("u", r0, r1, write=True)
        u /= norm
        mi = scratch.rows("mi", r0, r1, write=True)
        mi /= norm
        maps = moments_to_maps(probs.transpose(1, 0, 2), u, mi, None)
        lab = scratch.rows("labels", r0, r1, write=True)
        lab[:] = maps.labels
        ent = scratch.rows("entropy", r0, r1, write=True)
        ent[:] = maps.entropy
        mi[:] = maps.mutual_information
        ent.flush()
        mi.flush()
        del ent, mi, maps
        if mode == "amodal":
            m = scratch.rows("mask_sum", r0, r1)
            hid = scratch.rows("hidden", r0, r1, write=True)
            hid[:] = m / norm > 0.5
            hid.flush()
            del m, hid
        for arr in (probs, lab, u):
            arr.flush()
        del probs, lab, u


def _combined_score(scores: list, cards: dict):
    """The image's out-of-domain score from its tiles': the mean window distance over all
    windows (what one pass over the tiles gives), held to the threshold for that count."""
    if not scores:
        return None

    n = sum(s.windows for s in scores)
    mean = sum(s.score * s.windows for s in scores) / n
    # the threshold grows stricter with more windows; the tiles' largest count's threshold
    # is the one the tiles were held to, the image as a whole is held to at least that
    threshold = min(s.threshold for s in scores)
    return OODScore(score=float(mean), threshold=float(threshold), windows=int(n))
