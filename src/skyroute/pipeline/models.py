"""The networks the pipeline runs: loaded once, reused by every call, loaded on demand.

`load_models` loads what a perception needs; `ensure_models` is what `perceive` calls: it
loads what a mode needs and `models` lacks, and times it.
"""

from __future__ import annotations

import importlib
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from skyroute.occlusion import load_inpainter
from skyroute.perception import load_segmenter
from skyroute.perception.load import pick_runtime
from skyroute.protocols import Inpainter, Segmenter

__all__ = ["Models", "ensure_models", "load_missing", "load_models", "pconv_weights"]


@dataclass
class Models:
    """The loaded networks, so that repeated calls do not reload weights. Load lazily with
    `load_models`; pass the same object to many `perceive`/`plan_route` calls.

    Examples
    --------
    >>> Models().cards()
    {}
    """

    segmenter: Segmenter | None = None
    inpainter: Inpainter | None = None
    amodal: Segmenter | None = None
    #: the networks' ONNX Runtime threads, for a network loaded later (on demand)
    threads: int | None = None

    def cards(self) -> dict[str, dict]:
        """Short model cards (name, version, checksum, …) for summary files."""
        out = {}
        for key, model in (("segmenter", self.segmenter), ("inpainter", self.inpainter),
                           ("amodal", self.amodal)):
            card = getattr(model, "card", None) if model is not None else None
            if isinstance(card, dict):
                out[key] = {k: v for k, v in card.items()
                            if isinstance(v, str | int | float | bool) or v is None}
        return out


def pconv_weights(masker: Any) -> str:
    """Which shipped pconv weights fill a mask: "auto" for an automated mask, "default" for a
    hand-drawn one.

    A hand-drawn mask marks hidden ground, and `inpainter-default` is trained on exactly that.
    An automated mask also covers roofs over their own footprints, where painting ground
    would open false shortcuts, and `inpainter-auto` is trained on both kinds of hole
    (docs/occlusion.md).

    Examples
    --------
    >>> pconv_weights("auto-trees"), pconv_weights(None)
    ('auto', 'default')
    """
    return "auto" if isinstance(masker, str) else "default"


def load_models(inpainter: str = "pconv", *, segmenter_name: str = "default",
                inpainter_name: str = "auto", amodal: bool = False,
                amodal_name: str = "amodal", threads: int | None = None) -> Models:
    """Load the segmenter, the pconv network when `inpainter` is "pconv" (by default the
    one for automated masks, `pconv_weights`), and the amodal network when `amodal`.
    `threads`: the networks' ONNX Runtime threads (None: every CPU this process may
    use).

    Examples
    --------
    >>> load_models("none").segmenter.card["name"]
    'segmenter-default'
    """
    return load_missing(Models(threads=threads), segmenter_name=segmenter_name,
                        inpainter=inpainter, inpainter_name=inpainter_name, amodal=amodal,
                        amodal_name=amodal_name, threads=threads)


def load_missing(models: Models, *, segmenter_name: str = "default",
                 inpainter: str = "none", inpainter_name: str = "auto",
                 amodal: bool = False, amodal_name: str = "amodal",
                 threads: int | None = None) -> Models:
    """Fill in the networks asked for that `models` lacks (networks already there stay).

    Examples
    --------
    >>> m = Models(segmenter="mine")
    >>> load_missing(m).segmenter
    'mine'
    """

    if models.segmenter is None:
        models.segmenter = load_segmenter(segmenter_name, threads=threads)
    if inpainter == "pconv" and models.inpainter is None:
        models.inpainter = load_inpainter(inpainter_name, threads=threads)
    if amodal and models.amodal is None:
        models.amodal = load_segmenter(amodal_name, threads=threads)
    return models


def ensure_models(models: Models | None, needs: frozenset[str], inpainter: str, masker: Any,
                  say: Callable[[str], None], timings: dict[str, float]) -> Models:
    """Load what a perception mode `needs` ("segmenter", "inpainter", "amodal") and
    `models` lacks (all of it when `models` is None), timed in `timings` ("load_models",
    and "import_runtime" for the network runtime's own import when nothing was loaded).

    Examples
    --------
    >>> timings = {}
    >>> m = ensure_models(Models(segmenter="mine"), frozenset({"segmenter"}), "none",
    ...                   "auto", print, timings)
    >>> m.segmenter, sorted(timings)
    ('mine', ['load_models'])
    """
    wanted = {"inpainter": inpainter if "inpainter" in needs else "none",
              "inpainter_name": pconv_weights(masker), "amodal": "amodal" in needs}
    t = time.perf_counter()
    if models is None:
        say("loading models")

        # the network runtime's own import, timed apart (torch's is seconds, onnxruntime's not)
        importlib.import_module("onnxruntime" if pick_runtime() == "onnx" else "torch")
        timings["import_runtime"] = time.perf_counter() - t
        t = time.perf_counter()
        models = load_models(**wanted)
    else:
        load_missing(models, **wanted)
    timings["load_models"] = time.perf_counter() - t
    return models
