"""What one tile's task computes, on a Dask worker or in process: the tile through the
in-memory pipeline's `perceive`, and its maps weighted for the blend. Plain functions of
numpy arrays (networks in, numpy out), so the same code runs on this machine's cores or on
a remote `distributed` cluster.
"""

from __future__ import annotations

import numpy as np

from skyroute.errors import SkyrouteError
from skyroute.perception.tiles import blend_ramp
from skyroute.pipeline import perceive

__all__ = ["tile_prediction", "weight_tile"]


def tile_prediction(models, pixels: np.ndarray, mode: str, samples: int, seed: int,
                    offset: tuple[int, int] = (0, 0),
                    resolution: float | None = None,
                    nadir: tuple[float, float] | None = None) -> dict:
    """One tile through perception `mode`, the in-memory pipeline's `perceive` (pure:
    networks in, numpy out), its dropout keyed to the tile's `offset` in the image and,
    for a network with a lean field, the whole image's `nadir` in the tile's pixels (None:
    an orthomosaic, nothing leans), so a tile sees what the untiled pass sees there.

    Returns the tile's mean probabilities `(K,h,w)`, U `(h,w)`, the mean per-sample entropy
    `(h,w)` ("ment"), the hidden-ground mask (amodal; else None) and the segmenter's
    out-of-domain score of the tile.
    """
    if mode not in ("amodal", "raw"):  # "auto" is decided for the whole image first
        raise SkyrouteError(f"a tile runs perception amodal or raw, not {mode!r}")
    p = perceive(pixels, perception=mode, samples=samples, seed=seed, models=models,
                 resolution=resolution, offset=offset, nadir=nadir)
    pred = p.prediction
    seen = p.visible if mode == "amodal" else pred
    return {"probs": pred.mean_probs, "u": pred.uncertainty,
            "ment": pred.entropy - pred.mutual_information,
            "mask": p.mask if mode == "amodal" else None, "ood": seen.ood,
            "cards": models.cards()}


def weight_tile(res: dict, overlap: int, margin: int = 0) -> dict:
    """A tile's maps (`tile_prediction`'s) times its blend ramps, in the layout of the
    running sums: "probs" `(h,K,w)`, and "maps" `(2 or 3,h,w)` (U, the mean per-sample
    entropy and, for amodal, the hidden-ground mask), all float32.

    Dask workers run this, so that the client, which blends every tile in turn, only adds
    (measured: the weighting and transposing were most of the client's time per tile).

    Examples
    --------
    >>> res = {"probs": np.ones((2, 4, 4), np.float32), "u": np.ones((4, 4), np.float32),
    ...        "ment": np.zeros((4, 4), np.float32), "mask": None, "ood": 0.5}
    >>> out = weight_tile(res, overlap=0)
    >>> out["probs"].shape, out["maps"].shape, out["ood"]
    ((4, 2, 4), (2, 4, 4), 0.5)
    """
    h, w = res["u"].shape
    wt = np.outer(blend_ramp(h, overlap, margin), blend_ramp(w, overlap, margin))
    probs = np.multiply(np.asarray(res["probs"], np.float32).transpose(1, 0, 2),
                        wt[:, None, :], dtype=np.float32, order="C")
    maps = [res["u"], res["ment"]] + ([] if res["mask"] is None else [res["mask"]])
    weighted = np.stack([np.multiply(m, wt, dtype=np.float32) for m in maps])
    rest = {k: v for k, v in res.items() if k not in ("probs", "u", "ment", "mask")}
    return {**rest, "probs": probs, "maps": weighted}
