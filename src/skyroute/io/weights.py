"""Shipped model weights: `.safetensors` plus a JSON model card that carries a checksum.

Never a pickle: safetensors holds only tensors, so an untrusted file cannot run code.
Weights live in `skyroute/weights/NAME.safetensors` with `NAME.json` beside them. The card's
checksum only catches a damaged file (a changed file with a changed card would pass), so
the checksum of every shipped file is also pinned here, in the code: `SHIPPED_SHA256`.
Retraining a shipped network means updating its entry.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import safetensors.numpy
from safetensors import SafetensorError

from skyroute.errors import SkyrouteError
from skyroute.io.atomic import atomic_path, check_writable, write_text
from skyroute.io.files import parse_json, sha256_of

WEIGHTS_DIR = Path(__file__).resolve().parent.parent / "weights"

#: SHA-256 of every shipped weight file, by name. Loading a shipped file checks it.
SHIPPED_SHA256: dict[str, str] = {
    "inpainter-auto": "74806dd6bf5799030f495e51f83b8bc9cf1cbeeec1047b9de6ca95482cbad75c",
    "inpainter-default": "88f1a342155daeeff2a0fc66c5f9f9efdaa1b71c22c69daa0d48f6dbf51476e3",
    "inpainter-random": "0ad4003478b3469131fadb53ae457457d6d9bebc93ad568b9ce1e513fa1f508e",
    "segmenter-amodal": "926956bea35f98c70b7d67ba2a8c1d87347cc3e106a99548a586d7663420373a",
    "segmenter-default": "402a3c56d1d43e638a0c7d183f1667f6e7f2f6a27c82a2bda3dfe0ca605316ef",
    "segmenter-default.ood": "360bd2b7a225cf31dde3ff8d87a035407aae2ef2549183efa931363fa9a5ab5f",
}
_HEX = frozenset("0123456789abcdef")


def resolve(name_or_path: str | os.PathLike) -> tuple[Path, Path]:
    """`(weights, card)` paths for a shipped name (e.g. "segmenter-default") or a file path."""
    p = Path(name_or_path)
    if p.suffix != ".safetensors":
        if p.suffix and p.is_file():  # a path to another kind of file, not a shipped name
            raise SkyrouteError(f"not a weights file (.safetensors): {p}")
        p = WEIGHTS_DIR / f"{p.name}.safetensors"
    return p, p.with_suffix(".json")


def shipped_sha256(path: str | os.PathLike) -> str | None:
    """The pinned checksum when `path` is one of the shipped weight files, else `None`."""
    p = Path(path).resolve()
    return SHIPPED_SHA256.get(p.stem) if p.parent == WEIGHTS_DIR else None


def check_weights_out(path: str | os.PathLike, what: str = "weights") -> Path:
    """Refuse, before any work, an output that `save_weights` would refuse (not a
    `.safetensors` name) or could not write (`io.atomic.check_writable`).

    Examples
    --------
    >>> check_weights_out("model.bin", "calibrated weights")
    Traceback (most recent call last):
    ...
    skyroute.errors.SkyrouteError: calibrated weights must be a .safetensors file: model.bin
    """
    path = Path(path)
    if path.suffix != ".safetensors":
        raise SkyrouteError(f"{what} must be a .safetensors file: {path}")
    return check_writable(path, what)


def save_weights(state: dict, path: str | os.PathLike, card: dict, *,
                 half: bool = False) -> Path:
    """Write tensors and a card (checksum added) atomically; returns the weights path.

    `half` stores the floats as float16 (half the bytes: what ships when a float32 file
    would be too large); `load_weights` gives float32 back either way."""
    import torch
    from safetensors.torch import save_file  # lazy: torch

    path = check_weights_out(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    dtype = torch.float16 if half else torch.float32
    tensors = {k: v.detach().to("cpu", dtype).contiguous() if v.is_floating_point()
               else v.detach().cpu().contiguous() for k, v in state.items()}
    with atomic_path(path) as tmp:
        save_file(tensors, str(tmp))
        card = {**card, "sha256": sha256_of(tmp), "file": path.name}
    write_text(path.with_suffix(".json"), json.dumps(card, indent=2, sort_keys=True) + "\n")
    return path


def load_weights(name_or_path: str | os.PathLike, framework: str = "torch"
                 ) -> tuple[dict, dict]:
    """Load `(tensors, card)`, verifying the card's checksum; clear errors for bad files.

    `framework` "torch" gives torch tensors, "numpy" numpy arrays (no torch import: what
    the ONNX runtime reads)."""
    if framework == "numpy":
        load_file = safetensors.numpy.load_file
    elif framework == "torch":
        from safetensors.torch import load_file  # lazy: torch
    else:
        raise SkyrouteError(f"framework must be 'torch' or 'numpy', got {framework!r}")

    path, card_path = resolve(name_or_path)
    if not path.is_file():
        raise SkyrouteError(f"weights file not found: {path}")
    if not card_path.is_file():
        raise SkyrouteError(f"model card not found beside the weights: {card_path}")
    try:
        text = card_path.read_text()
    except UnicodeDecodeError as e:
        raise SkyrouteError(f"model card {card_path} is not valid JSON: {e}") from None
    card = parse_json(text, f"model card {card_path}")
    if not isinstance(card, dict):
        raise SkyrouteError(f"model card {card_path} must hold a JSON object")
    expected = card.get("sha256")
    if not (isinstance(expected, str) and len(expected) == 64 and set(expected) <= _HEX):
        raise SkyrouteError(f"model card {card_path} has no valid sha256 checksum "
                            f"(64 hex digits), got {str(expected)[:70]!r}")
    actual = sha256_of(path)
    if actual != expected:
        raise SkyrouteError(
            f"checksum mismatch for {path.name}: file is corrupt or was changed "
            f"(expected {expected[:12]}…, got {actual[:12]}…)"
        )
    pinned = shipped_sha256(path)
    if pinned is not None and actual != pinned:
        raise SkyrouteError(
            f"{path.name} is not the shipped file (its SHA-256 {actual[:12]}… differs from "
            f"the {pinned[:12]}… pinned in skyroute.io.weights); reinstall skyroute, or "
            "update SHIPPED_SHA256 after retraining")
    try:
        try:
            tensors = load_file(str(path))
        except TypeError:
            if framework != "numpy":
                raise
            tensors = _numpy_through_torch(path)  # a dtype numpy lacks: bfloat16
    except (SafetensorError, OSError, ValueError, TypeError) as e:
        raise SkyrouteError(f"cannot read weights {path}: {e}") from None
    if framework == "numpy":  # float16, and bfloat16 as ml_dtypes reads it: float32
        return {k: v.astype(np.float32, copy=False) if v.dtype.kind == "f"
                or v.dtype.name == "bfloat16"
                else v for k, v in tensors.items()}, card
    return {k: v.float() if v.is_floating_point() else v for k, v in tensors.items()}, card


def _numpy_through_torch(path: Path) -> dict:
    """Arrays of a file that numpy cannot read as it is (bfloat16 tensors: torch reads them,
    floats become float32)."""
    from safetensors.torch import load_file  # lazy: torch

    return {k: (v.float() if v.is_floating_point() else v).numpy()
            for k, v in load_file(str(path)).items()}


def check_fits(build: Callable[[], Any], tensors: dict, what: str) -> None:
    """Refuse weights whose model card describes another network than the file holds.

    The network is built on torch's meta device (shapes only, no memory), so a card with
    absurd sizes is refused before anything is allocated; its tensor names and shapes must
    be those in the file.
    """
    import torch

    try:
        with torch.device("meta"):
            net = build()
    except (RuntimeError, ValueError, TypeError, OverflowError, IndexError) as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise SkyrouteError(f"{what}: the model card describes no valid network ({first})") \
            from None
    check_shapes({k: tuple(v.shape) for k, v in net.state_dict().items()},
                 {k: tuple(v.shape) for k, v in tensors.items()}, what)


def check_shapes(want: dict[str, tuple[int, ...]], got: dict[str, tuple[int, ...]],
                 what: str) -> None:
    """Refuse (`SkyrouteError`, naming the first bad tensor) tensor shapes `got` from a
    file that are not the network's `want`.

    Examples
    --------
    >>> check_shapes({"w": (2, 3)}, {"w": (2, 4)}, "weights")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    skyroute.errors.SkyrouteError: weights: ... (tensor 'w' is [2, 4] in the file, [2, 3] ...)
    """
    if want == got:
        return
    missing = sorted(set(want) - set(got))
    extra = sorted(set(got) - set(want))
    if missing or extra:
        name = (missing or extra)[0]
        why = "missing from the file" if missing else "not in the network"
        raise SkyrouteError(f"{what}: the weights do not fit the model card's network "
                            f"(tensor {name!r} {why})")
    name = next(k for k in want if want[k] != got[k])
    raise SkyrouteError(f"{what}: the weights do not fit the model card's network (tensor "
                        f"{name!r} is {list(got[name])} in the file, {list(want[name])} in "
                        "the network)")
