"""Shared pieces of the experiments: the loaded networks and summary statistics.

The experiments score every stage on held-out synthetic scenes, where the ground under every
occluder is known; per-scene numbers are summarised as mean ± standard deviation over the
scenes (or over routes for planning), so that the spread is reported with the mean.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from skyroute.classes import id_of, navigable
from skyroute.errors import SkyrouteError
from skyroute.io.weights import WEIGHTS_DIR, resolve
from skyroute.occlusion import load_inpainter
from skyroute.perception.load import load_segmenter
from skyroute.pipeline import pconv_weights
from skyroute.protocols import Inpainter, Segmenter


@dataclass
class ExperimentModels:
    """The networks the experiments use, loaded once.

    Attributes
    ----------
    segmenter : the Bayesian segmenter (`Segmenter.predict` contract of docs/interfaces.md).
    inpainters : pconv networks by label, e.g. `{"pconv (auto)": ..., "pconv (random)":
        ...}`; the first one is what the pipeline fills automated masks with
        (`inpainter-auto`). May be empty, in which case the inpainted routes use `fallback`.
    fallback : classical inpainter used for "with inpainting" when no pconv weights exist.
    """

    segmenter: Segmenter
    inpainters: dict[str, Inpainter] = field(default_factory=dict)
    fallback: str = "telea"

    @property
    def planning_inpainter(self) -> str:
        """Label of the inpainter the pipeline (and the planning experiment) uses."""
        return next(iter(self.inpainters), self.fallback)

    def cards(self) -> dict[str, dict]:
        """Short model cards (scalar fields only) for the report."""
        out: dict[str, dict] = {}
        items = [("segmenter", self.segmenter), *self.inpainters.items()]
        for key, model in items:
            card = getattr(model, "card", None)
            if isinstance(card, dict):
                out[key] = {k: v for k, v in card.items()
                            if isinstance(v, str | int | float | bool) or v is None}
        return out


def inpainter_label(card: dict | None, name: str) -> str:
    """Report label of a pconv weight file: `pconv (NAME)`, e.g. `pconv (auto)`."""
    return f"pconv ({name})"


def load_experiment_models(threads: int | None = None) -> ExperimentModels:
    """The shipped segmenter and every shipped pconv inpainter (the pipeline's first),
    run by ONNX Runtime on `threads` (None: every CPU).

    A missing segmenter is an error (nothing can be measured without it); missing pconv
    weights only drop pconv from the comparison.
    """
    if not resolve("segmenter-default")[0].is_file():
        raise SkyrouteError(
            "the experiments need the trained segmenter: "
            f"{resolve('segmenter-default')[0]} is missing")
    models = ExperimentModels(segmenter=load_segmenter("default", threads=threads))
    first = f"inpainter-{pconv_weights('auto')}"  # what the pipeline fills its masks with
    names = [first] + sorted(p.stem for p in WEIGHTS_DIR.glob("inpainter-*.safetensors")
                             if p.stem != first)

    for name in names:
        if not resolve(name)[0].is_file():
            continue
        net = load_inpainter(name, threads=threads)
        label = inpainter_label(getattr(net, "card", None), name.removeprefix("inpainter-"))
        if label in models.inpainters:
            label = f"{label} [{name}]"
        models.inpainters[label] = net
    return models


# --------------------------------------------------------------------------- statistics


def finite(values: Iterable[float | None]) -> np.ndarray:
    """The finite values as float64 (None, NaN and inf dropped)."""
    arr = np.array([np.nan if v is None else float(v) for v in values], dtype=np.float64)
    return arr[np.isfinite(arr)]


def summarize(values: Iterable[float | None]) -> dict[str, float]:
    """Count, mean, sample sd, median, quartiles, min and max of the finite values.

    Non-finite values (undefined scores, e.g. precision of an empty mask) are left out and
    counted in `n_missing`, so a mean is never silently NaN.
    """
    raw = list(values)
    v = finite(raw)
    n = int(v.size)
    if n == 0:
        nan = float("nan")
        return {"n": 0, "n_missing": len(raw), "mean": nan, "sd": nan, "median": nan,
                "q1": nan, "q3": nan, "min": nan, "max": nan}
    q1, med, q3 = np.percentile(v, [25, 50, 75])
    return {"n": n, "n_missing": len(raw) - n, "mean": float(v.mean()),
            "sd": float(v.std(ddof=1)) if n > 1 else 0.0, "median": float(med),
            "q1": float(q1), "q3": float(q3), "min": float(v.min()), "max": float(v.max())}


def mean_sd(rows: Sequence[dict], key: str) -> tuple[float, float]:
    """Mean and sd of `rows[i][key]` over the rows (finite values only)."""
    s = summarize(r.get(key) for r in rows)
    return s["mean"], s["sd"]


def fmt(value: float | None, digits: int = 3) -> str:
    """A number for a table: fixed digits, `-` for missing, `inf` spelled out."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    if isinstance(value, float | np.floating) and math.isinf(value):
        return "inf" if value > 0 else "-inf"
    if isinstance(value, int | np.integer):
        return str(int(value))
    return f"{float(value):.{digits}f}"


def fmt_pm(mean: float, sd: float, digits: int = 3) -> str:
    """`mean ± sd` for a table cell."""
    if mean is None or not math.isfinite(mean):
        return "-"
    return f"{mean:.{digits}f} ± {sd:.{digits}f}"


def pick_points(scene, count: int, seed: int):
    """`count` well-spread route end points on visible road (farthest-point sampling).

    Visible road in both the ground truth and the perspective view, so a user looking at
    the photo would pick such points; away from the border.
    """
    nav = navigable()
    margin = max(4, scene.labels.shape[0] // 32)
    inner = np.zeros(scene.labels.shape, bool)
    inner[margin:-margin, margin:-margin] = True
    # visible road; else any road; else any open ground (a tiny scene may have no road)
    for ok in (nav[scene.ground_labels] & nav[scene.labels] & ~scene.occluded,
               nav[scene.ground_labels],
               scene.ground_labels != id_of("building")):
        rr, cc = np.nonzero(ok & inner)
        if len(rr) >= count:
            break
    else:
        raise SkyrouteError(f"scene {scene.seed} has too little open ground for {count} points")
    cand = np.stack([rr, cc], axis=1)
    rng = np.random.default_rng(seed)
    chosen = [int(rng.integers(len(cand)))]
    d = np.full(len(cand), np.inf)
    for _ in range(count - 1):
        d = np.minimum(d, ((cand - cand[chosen[-1]]) ** 2).sum(axis=1))
        chosen.append(int(np.argmax(d)))
    return [tuple(int(v) for v in cand[i]) for i in chosen]
