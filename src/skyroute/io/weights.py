"""Shipped model weights: `.safetensors` plus a JSON model card that carries a checksum.

Never a pickle: safetensors holds only tensors, so an untrusted file cannot run code.
Weights live in `skyroute/weights/NAME.safetensors` with `NAME.json` beside them.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

from skyroute.errors import SkyrouteError
from skyroute.io.atomic import atomic_path, write_text

WEIGHTS_DIR = Path(__file__).resolve().parent.parent / "weights"


def sha256_of(path: str | os.PathLike) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def resolve(name_or_path: str | os.PathLike) -> tuple[Path, Path]:
    """`(weights, card)` paths for a shipped name (e.g. "segmenter-default") or a file path."""
    p = Path(name_or_path)
    if p.suffix != ".safetensors":
        p = WEIGHTS_DIR / f"{p.name}.safetensors"
    return p, p.with_suffix(".json")


def save_weights(state: dict, path: str | os.PathLike, card: dict) -> Path:
    """Write tensors and a card (checksum added) atomically; returns the weights path."""
    import torch
    from safetensors.torch import save_file

    path = Path(path)
    if path.suffix != ".safetensors":
        raise SkyrouteError(f"weights file must end in .safetensors: {path}")
    path.parent.mkdir(parents=True, exist_ok=True)
    tensors = {k: v.detach().to("cpu", torch.float32).contiguous() if v.is_floating_point()
               else v.detach().cpu().contiguous() for k, v in state.items()}
    with atomic_path(path) as tmp:
        save_file(tensors, str(tmp))
        card = {**card, "sha256": sha256_of(tmp), "file": path.name}
    write_text(path.with_suffix(".json"), json.dumps(card, indent=2, sort_keys=True) + "\n")
    return path


def load_weights(name_or_path: str | os.PathLike) -> tuple[dict, dict]:
    """Load `(tensors, card)`, verifying the card's checksum; clear errors for bad files."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    path, card_path = resolve(name_or_path)
    if not path.is_file():
        raise SkyrouteError(f"weights file not found: {path}")
    if not card_path.is_file():
        raise SkyrouteError(f"model card not found beside the weights: {card_path}")
    try:
        card = json.loads(card_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise SkyrouteError(f"model card {card_path} is not valid JSON: {e}") from None
    if not isinstance(card, dict) or "sha256" not in card:
        raise SkyrouteError(f"model card {card_path} has no sha256 checksum")
    actual = sha256_of(path)
    if actual != card["sha256"]:
        raise SkyrouteError(
            f"checksum mismatch for {path.name}: file is corrupt or was changed "
            f"(expected {card['sha256'][:12]}…, got {actual[:12]}…)"
        )
    try:
        tensors = load_file(str(path))
    except (SafetensorError, OSError, ValueError) as e:
        raise SkyrouteError(f"cannot read weights {path}: {e}") from None
    return tensors, card
