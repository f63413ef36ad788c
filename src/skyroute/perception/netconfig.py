"""What a segmentation network is and reads, without torch: its config and its input.

`NetConfig` (the architecture, stored in the model card) and `input_array` (the normalized,
padded photo with its lean field) are what every runtime of the network needs, the torch
module (`network.SegNet`, training) and ONNX Runtime (`onnx_runtime`, fast inference) alike,
so they live apart from torch.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, replace

import numpy as np

from skyroute.classes import NUM_CLASSES
from skyroute.errors import SkyrouteError
from skyroute.io.weights import check_shapes
from skyroute.perception.lite import LITE0, adapters, encoder_shapes

STRIDE = 16  # the input side must be a multiple of this (predict pads)
ENCODERS = ("plain", LITE0)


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
    #: a second pair of heads on the same features (`vis_dec` and `vis_head` on the
    #: full-resolution decoder, `vis_ctx_head` on the context branch): an amodal network
    #: also labels what the camera sees, without a second network's pass.
    #: The trunk's and the branch's logits then hold `outputs` = 2K channels, the ground's
    #: K, then the visible labels' K.
    visible_head: bool = False
    #: the encoder: "plain" (five conv stages learnt from scratch) or "efficientnet-lite0"
    #: (`perception.lite`: ImageNet-pretrained, its stride 2-16 features projected to
    #: `widths[1:]` by 1x1 adapters; `widths[0]` stays a full-resolution stage)
    encoder: str = "plain"

    def to_dict(self) -> dict:
        d = asdict(self)
        d["widths"] = list(self.widths)
        for key in ("context_blocks", "lean_field", "visible_head"):  # older cards stay
            if not d[key]:
                d.pop(key)
        if d["encoder"] == "plain":
            d.pop("encoder")
        return d

    @property
    def in_channels(self) -> int:
        return 5 if self.lean_field else 3

    @property
    def outputs(self) -> int:
        """Logit channels of the trunk and the branch: K per head."""
        return self.num_classes * (2 if self.visible_head else 1)

    @classmethod
    def from_dict(cls, d: dict) -> NetConfig:
        try:
            cfg = cls(
                num_classes=int(d["num_classes"]),
                widths=tuple(int(w) for w in d["widths"]),
                branch_width=int(d["branch_width"]),
                dropout=float(d["dropout"]),
                context_blocks=int(d.get("context_blocks", 0)),
                lean_field=_flag(d.get("lean_field", False), "lean_field"),
                visible_head=_flag(d.get("visible_head", False), "visible_head"),
                encoder=str(d.get("encoder", "plain")),
            )
        except (KeyError, TypeError, ValueError) as e:
            raise SkyrouteError(f"model card has a bad network config {d!r}: {e}") from None
        if len(cfg.widths) != 5 or min(cfg.widths) < 1 or cfg.branch_width < 1 \
                or not 0 <= cfg.context_blocks <= 6:
            raise SkyrouteError(f"model card has a bad network config {d!r}")
        if cfg.encoder not in ENCODERS:
            raise SkyrouteError(f"model card has an unknown encoder {cfg.encoder!r} "
                                f"(known: {', '.join(ENCODERS)})")
        if not 0.0 <= cfg.dropout < 1.0:
            raise SkyrouteError(f"dropout must be in [0, 1), got {cfg.dropout}")
        return cfg


def _flag(value: object, name: str) -> bool:
    if not isinstance(value, bool):
        raise TypeError(f"{name} must be true or false, got {value!r}")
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


def normalize(images):
    """uint8-range images (numpy or torch, float) → roughly zero-mean unit-range input."""
    return images * (1.0 / 127.5) - 1.0


def check_input(shape: tuple[int, ...], config: NetConfig) -> None:
    """Refuse (`SkyrouteError`) a network input `(B, C, H, W)` of the wrong channels or
    sides that are not multiples of `STRIDE` (`input_array` pads them).

    Examples
    --------
    >>> check_input((1, 3, 24, 32), NetConfig())
    Traceback (most recent call last):
    ...
    skyroute.errors.SkyrouteError: network input must be a multiple of 16, got 24x32
    """
    if len(shape) != 4 or shape[1] != config.in_channels:
        raise SkyrouteError(f"network input must be (B, {config.in_channels}, H, W), "
                            f"got {tuple(shape)}")
    if shape[2] % STRIDE or shape[3] % STRIDE:
        raise SkyrouteError(f"network input must be a multiple of {STRIDE}, "
                            f"got {shape[2]}x{shape[3]}")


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
    x = normalize(np.asarray(images, dtype=np.float32))
    h, w = x.shape[-2:]
    ph, pw = (-h) % STRIDE, (-w) % STRIDE
    if ph or pw:
        mode = "reflect" if ph < h and pw < w else "edge"
        x = np.pad(x, ((0, 0), (0, 0), (0, ph), (0, pw)), mode=mode)
    if config.lean_field:
        field = lean_field_array(tuple(x.shape[-2:]), nadir, offset)
        x = np.concatenate([x, np.broadcast_to(field, (x.shape[0],) + field.shape[1:])], 1)
    return np.ascontiguousarray(x, dtype=np.float32)


#: Bias given to the output of a class a network was not trained on: its probability is
#: e^-30 of the others', 0 in float32 after the softmax.
ABSENT_CLASS_BIAS = -30.0


def _conv_bn_shapes(out: dict, prefix: str, cin: int, cout: int, k: int = 3) -> None:
    out[f"{prefix}.0.weight"] = (cout, cin, k, k)
    _bn_shapes(out, f"{prefix}.1", cout)


def _bn_shapes(out: dict, prefix: str, c: int) -> None:
    for name in ("weight", "bias", "running_mean", "running_var"):
        out[f"{prefix}.{name}"] = (c,)
    out[f"{prefix}.num_batches_tracked"] = ()


def param_shapes(config: NetConfig) -> dict[str, tuple[int, ...]]:
    """Names and shapes of `SegNet(config).state_dict()`, in its order, without torch: what
    weights must hold to be loaded (checked before any graph is built).

    Examples
    --------
    >>> shapes = param_shapes(NetConfig(num_classes=9))
    >>> len(shapes), shapes["head.weight"], shapes["temperature"]
    (97, (9, 24, 1, 1), ())
    """
    w0, w1, w2, w3, w4 = config.widths
    b, k = config.branch_width, config.num_classes
    out: dict[str, tuple[int, ...]] = {"temperature": ()}
    _conv_bn_shapes(out, "enc0", config.in_channels, w0)
    if config.encoder == LITE0:
        out.update(encoder_shapes("backbone"))
        for name, cin, cout in adapters(config.widths):
            _conv_bn_shapes(out, name, cin, cout, k=1)
    else:
        for i, (cin, cout) in enumerate(((w0, w1), (w1, w2), (w2, w3), (w3, w4)), start=1):
            _conv_bn_shapes(out, f"enc{i}.0", cin, cout)
            _conv_bn_shapes(out, f"enc{i}.1", cout, cout)
    for i in range(config.context_blocks):
        for j in (1, 2):
            out[f"context.{i}.conv{j}.weight"] = (w4, w4, 3, 3)
            _bn_shapes(out, f"context.{i}.bn{j}", w4)
    for name, cin, cout, dec in (("lat3d", w3, w2, "dec2"), ("lat2", w2, w1, "dec1"),
                                 ("lat1", w1, w0, "dec0")):
        out[f"{name}.weight"] = (cout, cin, 1, 1)
        out[f"{name}.bias"] = (cout,)
        _conv_bn_shapes(out, dec, cout, cout)
    out["head.weight"] = (k, w0, 1, 1)
    out["head.bias"] = (k,)
    _conv_bn_shapes(out, "ctx4", w4, b)
    out["lat3.weight"] = (b, w3, 1, 1)
    out["lat3.bias"] = (b,)
    _conv_bn_shapes(out, "ctx3", b, b)
    out["ctx_head.weight"] = (k, b, 1, 1)
    out["ctx_head.bias"] = (k,)
    if config.visible_head:
        out["vis_dec.weight"] = (w0, w0, 3, 3)
        out["vis_dec.bias"] = (w0,)
        out["vis_head.weight"] = (k, w0, 1, 1)
        out["vis_head.bias"] = (k,)
        out["vis_ctx_head.weight"] = (k, b, 1, 1)
        out["vis_ctx_head.bias"] = (k,)
    return out


def check_tensors(tensors: Mapping[str, np.ndarray], config: NetConfig) -> None:
    """Refuse (`SkyrouteError`, naming the first bad tensor) weights (numpy arrays or torch
    tensors) that are not `SegNet(config)`'s, or whose temperature is not a positive
    number: no network is built before they pass.

    Examples
    --------
    >>> cfg = NetConfig(num_classes=2, widths=(2, 2, 2, 2, 2), branch_width=2)
    >>> t = {k: np.zeros(s, np.float32) for k, s in param_shapes(cfg).items()}
    >>> t["head.bias"] = np.zeros(3, np.float32)
    >>> check_tensors(t, cfg)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    skyroute.errors.SkyrouteError: segmenter weights: ... (tensor 'head.bias' is [3] in the file...)
    """
    check_shapes(param_shapes(config), {k: tuple(np.shape(v)) for k, v in tensors.items()},
                 "segmenter weights")
    t = float(tensors["temperature"])
    if not (np.isfinite(t) and t > 0):
        raise SkyrouteError(f"segmenter weights: temperature must be > 0, got {t}")


def grow_class_arrays(tensors: Mapping[str, np.ndarray], config: NetConfig, num_classes: int,
                      bias: float = ABSENT_CLASS_BIAS
                      ) -> tuple[dict[str, np.ndarray], NetConfig]:
    """Arrays and config of the same network with output classes appended up to
    `num_classes`: the new classes get zero weights and a bias of `ABSENT_CLASS_BIAS` on
    the fine head (0 on the coarse one: it counts once in the fused logits), so the grown
    network predicts exactly what the old one did (ids are only ever appended to the class
    table). `network.grow_classes` is this on torch tensors; loaders call it before
    `OrtRuntime`, which takes the grown network.

    Examples
    --------
    >>> cfg = NetConfig(num_classes=2)
    >>> t = {k: np.zeros(s, np.float32) for k, s in param_shapes(cfg).items()}
    >>> t3, cfg3 = grow_class_arrays(t, cfg, 3)
    >>> cfg3.num_classes, t3["head.weight"].shape, t3["head.bias"].tolist()
    (3, (3, 24, 1, 1), [0.0, 0.0, -30.0])
    """
    old = config.num_classes
    if num_classes < old:
        raise SkyrouteError(f"network has {old} classes, cannot shrink to {num_classes}")
    if num_classes == old:
        return dict(tensors), config
    out = dict(tensors)
    extra = num_classes - old
    for name in head_names(config):
        w, b = np.asarray(tensors[f"{name}.weight"]), np.asarray(tensors[f"{name}.bias"])
        out[f"{name}.weight"] = np.concatenate([w, np.zeros((extra,) + w.shape[1:], w.dtype)])
        fill = bias if name in ("head", "vis_head") else 0.0
        out[f"{name}.bias"] = np.concatenate([b, np.full(extra, fill, b.dtype)])
    return out, replace(config, num_classes=num_classes)


def head_names(config: NetConfig) -> tuple[str, ...]:
    """The 1x1 output layers, one K-row weight and bias each: the fine and the coarse head
    of the ground, then, with a visible head, those of what the camera sees.

    Examples
    --------
    >>> head_names(NetConfig(visible_head=True))
    ('head', 'ctx_head', 'vis_head', 'vis_ctx_head')
    """
    return ("head", "ctx_head") + (("vis_head", "vis_ctx_head") if config.visible_head
                                   else ())


def without_visible_head(tensors: Mapping, config: NetConfig) -> tuple[dict, NetConfig]:
    """The same network with its visible head taken off (training the ground network on
    from it: the visible head is trained apart, on the finished network).

    Examples
    --------
    >>> cfg = NetConfig(num_classes=2, visible_head=True)
    >>> t = {k: np.zeros(s, np.float32) for k, s in param_shapes(cfg).items()}
    >>> t2, cfg2 = without_visible_head(t, cfg)
    >>> cfg2.visible_head, "vis_head.weight" in t2, len(t2) == len(param_shapes(cfg2))
    (False, False, True)
    """
    if not config.visible_head:
        return dict(tensors), config
    return ({k: v for k, v in tensors.items() if not k.startswith("vis_")},
            replace(config, visible_head=False))
