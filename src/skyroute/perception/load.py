"""Loading a segmenter: its weights file, the runtime that runs it, its checks."""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path

from skyroute.classes import NAMES, NUM_CLASSES
from skyroute.errors import SkyrouteError
from skyroute.io.weights import load_weights, resolve
from skyroute.perception.card import check_card
from skyroute.perception.netconfig import NetConfig, check_tensors, grow_class_arrays
from skyroute.perception.onnx_runtime import OrtRuntime
from skyroute.perception.ood import FeatureGaussian, load_gaussian, stats_path
from skyroute.perception.predict import Segmenter

DEFAULT_WEIGHTS = "segmenter-default"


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
    check_card(card)
    classes = card.get("classes")
    if classes is not None and list(classes) != list(NAMES[: len(classes)]):
        raise SkyrouteError(f"weights were trained for classes {classes}, not {list(NAMES)}")
    check_tensors(tensors, config)
    if runtime == "onnx":
        tensors, config = grow_class_arrays(tensors, config, NUM_CLASSES)
        return Segmenter(OrtRuntime(tensors, config, threads), card, ood=ood,
                         ood_problem=ood_problem)
    from skyroute.perception.network import SegNet, grow_classes  # lazy: torch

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
