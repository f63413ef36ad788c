"""What a segmentation network is and reads, without torch: its config and its input.

`NetConfig` (the architecture, stored in the model card) and `input_array` (the normalized,
padded photo with its lean field) are what every runtime of the network needs, the torch
module (`network.SegNet`, training) and ONNX Runtime (`onnx_runtime`, fast inference) alike,
so they live apart from torch.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from skyroute.classes import NUM_CLASSES
from skyroute.errors import SkyrouteError

STRIDE = 16  # the input side must be a multiple of this (predict pads)


@dataclass(frozen=True)
class NetConfig:
    """Architecture hyper-parameters, stored in the model card so that loading can rebuild it."""

    num_classes: int = NUM_CLASSES
    widths: tuple[int, int, int, int, int] = (24, 48, 96, 128, 160)  # at 1, 1/2, 1/4, 1/8, 1/16
    branch_width: int = 32
    dropout: float = 0.3
    #: dilated residual blocks on the 1/16 features before the context branch (dilations
    #: 1, 2, 4, …): a wider view, for labelling ground that only its surroundings reveal
    context_blocks: int = 0
    #: two more input channels: each pixel's offset from the photo's nadir (`lean_field`),
    #: which says which way and how far standing things lean, so what they hide
    lean_field: bool = False

    def to_dict(self) -> dict:
        d = asdict(self)
        d["widths"] = list(self.widths)
        for key in ("context_blocks", "lean_field"):  # cards without them stay as they were
            if not d[key]:
                d.pop(key)
        return d

    @property
    def in_channels(self) -> int:
        return 5 if self.lean_field else 3

    @classmethod
    def from_dict(cls, d: dict) -> NetConfig:
        try:
            cfg = cls(
                num_classes=int(d["num_classes"]),
                widths=tuple(int(w) for w in d["widths"]),
                branch_width=int(d["branch_width"]),
                dropout=float(d["dropout"]),
                context_blocks=int(d.get("context_blocks", 0)),
                lean_field=_flag(d.get("lean_field", False)),
            )
        except (KeyError, TypeError, ValueError) as e:
            raise SkyrouteError(f"model card has a bad network config {d!r}: {e}") from None
        if len(cfg.widths) != 5 or min(cfg.widths) < 1 or cfg.branch_width < 1 \
                or not 0 <= cfg.context_blocks <= 6:
            raise SkyrouteError(f"model card has a bad network config {d!r}")
        if not 0.0 <= cfg.dropout < 1.0:
            raise SkyrouteError(f"dropout must be in [0, 1), got {cfg.dropout}")
        return cfg


def _flag(value: object) -> bool:
    if not isinstance(value, bool):
        raise TypeError(f"lean_field must be true or false, got {value!r}")
    return value


#: Pixels of offset per unit of the lean field: about the half side of a training photo.
LEAN_SCALE = 256.0


def lean_field_array(shape: tuple[int, int], nadir: tuple[float, float] | None,
                     offset: tuple[int, int] = (0, 0)) -> np.ndarray:
    """`(1, 2, h, w)` float32: (column, row) offset of each pixel from the nadir, in units of
    `LEAN_SCALE` pixels, for a window at `offset` (row, col) of the photo.

    In a perspective photo everything standing leans away from the nadir (the image point
    below the camera) by an amount that grows with the distance from it; this is the one
    input that tells the network which side of a roof its footprint is on. `nadir` None
    (an orthographic image such as an orthomosaic: nothing leans) gives zeros.

    Examples
    --------
    >>> lean_field_array((1, 3), nadir=(0.0, 1.0)) * LEAN_SCALE
    array([[[[-1.,  0.,  1.]],
    <BLANKLINE>
            [[ 0.,  0.,  0.]]]], dtype=float32)
    """
    h, w = shape
    if nadir is None:
        return np.zeros((1, 2, h, w), np.float32)
    cols = (np.arange(w, dtype=np.float32) + np.float32(offset[1] - nadir[1])) \
        / np.float32(LEAN_SCALE)
    rows = (np.arange(h, dtype=np.float32) + np.float32(offset[0] - nadir[0])) \
        / np.float32(LEAN_SCALE)
    return np.stack([np.broadcast_to(cols[None, :], (h, w)),
                     np.broadcast_to(rows[:, None], (h, w))])[None]


def image_centre(shape: tuple[int, int]) -> tuple[float, float]:
    """Pixel-centre coordinates (row, col) of an image's centre: the nadir of a nadir
    photo (`Camera`'s optical axis).

    Examples
    --------
    >>> image_centre((512, 640))
    (255.5, 319.5)
    """
    return (shape[0] - 1) / 2.0, (shape[1] - 1) / 2.0


def input_array(images: np.ndarray, config: NetConfig,
                nadir: tuple[float, float] | None = None,
                offset: tuple[int, int] = (0, 0)) -> np.ndarray:
    """What the network reads for uint8-range images `(B,3,h,w)` (any real dtype), a window
    at `offset` of a photo whose nadir is `nadir` (None: orthographic): normalized to about
    [-1, 1], padded on the bottom and right to the network stride (mirrored; repeated when
    a side is too short to mirror) and, for a lean-field network, with the field of the
    padded window (it goes on linearly into the padding). float32, C-contiguous.

    Examples
    --------
    >>> x = np.zeros((1, 3, 20, 30))
    >>> input_array(x, NetConfig(lean_field=True), (9.5, 14.5)).shape
    (1, 5, 32, 32)
    """
    x = np.asarray(images, dtype=np.float32) * np.float32(1.0 / 127.5) - np.float32(1.0)
    h, w = x.shape[-2:]
    ph, pw = (-h) % STRIDE, (-w) % STRIDE
    if ph or pw:
        mode = "reflect" if ph < h and pw < w else "edge"
        x = np.pad(x, ((0, 0), (0, 0), (0, ph), (0, pw)), mode=mode)
    if config.lean_field:
        field = lean_field_array(tuple(x.shape[-2:]), nadir, offset)
        x = np.concatenate([x, np.broadcast_to(field, (x.shape[0],) + field.shape[1:])], 1)
    return np.ascontiguousarray(x, dtype=np.float32)
