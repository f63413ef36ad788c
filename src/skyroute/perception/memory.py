"""Memory estimates of segmenting an image, checked before any network runs."""

from __future__ import annotations

from skyroute.limits import check_memory
from skyroute.perception.netconfig import NetConfig
from skyroute.perception.tiles import TILE

#: Peak memory per pixel of `predict`, measured with the default `NetConfig` (256² to
#: 1536², 1 to 400 samples; `ru_maxrss`): the trunk's features once per tile, the dropout
#: branch once per sample and tile pixel, the full-size output maps, and with
#: `keep_samples` the kept samples (twice: tiled blending, CVaR's per-class weights).
TRUNK_BYTES_PER_PX = 1000
SAMPLE_BYTES_PER_PX = 12


def predict_bytes(shape: tuple[int, int], samples: int, keep_samples: bool = False,
                  config: NetConfig | None = None, tile: int = TILE) -> int:
    """Estimated peak memory (bytes) of segmenting an image of `shape` with `samples` MC
    samples; widths other than the default scale the measured figures linearly.

    Examples
    --------
    >>> predict_bytes((512, 512), 20) // 2**20, predict_bytes((512, 512), 2) // 2**20
    (322, 268)
    """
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
    """Refuse (`SkyrouteError`) a segmentation that would not fit in the memory left.

    Examples
    --------
    >>> check_predict_memory((512, 512), 20)  # a few hundred MB: fits
    """
    check_memory(predict_bytes(shape, samples, keep_samples, config, tile),
                 f"segmenting {shape[1]}x{shape[0]} pixels with {samples} MC samples",
                 "use fewer samples (--samples) or a smaller image")


def trunk_pass_bytes(tiles: list[tuple[int, int, int, int]],
                     config: NetConfig | None = None) -> int:
    """Estimated memory (bytes) a `TrunkPass` holds and needs to build: each tile's fine
    logits (float32, K per pixel) and its 1/8 and 1/16 features (overlaps counted in every
    tile that holds them), and the largest tile's trunk while it runs.

    Examples
    --------
    >>> trunk_pass_bytes([(0, 0, 512, 512)]) // 2**20
    261
    """
    cfg = config or NetConfig()
    px = [(r1 - r0) * (c1 - c0) for r0, c0, r1, c1 in tiles]
    held = sum(px) * 4 * (cfg.outputs + cfg.widths[3] / 64 + cfg.widths[4] / 256)
    trunk = max(px) * TRUNK_BYTES_PER_PX * cfg.widths[0] / NetConfig().widths[0]
    return int(held + trunk)
