"""Teach a finished amodal network to label what the camera sees: a second head.

Why. The amodal network labels the ground under everything. The figures, the visible
labels a user checks against the photo, and the hidden-ground estimate (where the ground
differs from what is seen) also need the labels of what is seen. A second head on the same
features gives them in the same pass, where a second network would cost a second pass.

Only the head is trained (`vis_dec`, `vis_head` on the full-resolution decoder features,
`vis_ctx_head` on the dropout branch's): the network's features are frozen, so its ground
outputs stay exactly what they were, and the features are computed once per training image
and kept (in float16), which makes training minutes, not hours. The head's two
temperatures are then fitted by the NLL of the MC-mean probabilities on validation pixels
(`calibrate.fit_temperatures`) and folded into its weights.
"""

from __future__ import annotations

import os
import sys
from dataclasses import replace

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from skyroute.datasets.seeds import check_training_seeds, check_validation_seeds
from skyroute.datasets.segmentation import SegmentationFolder, open_folder
from skyroute.errors import SkyrouteError
from skyroute.io.weights import check_weights_out, load_weights, save_weights
from skyroute.limits import check_memory
from skyroute.perception.load import segmenter_file
from skyroute.perception.metrics import confusion, mean_iou_of_truth_classes
from skyroute.perception.netconfig import STRIDE, NetConfig, without_visible_head
from skyroute.perception.network import SegNet, image_centre, network_input
from skyroute.training.calibrate import fit_temperatures, reproduce_lines
from skyroute.training.loop import Best, Hooks, fit


def add_visible_head(net, seed: int = 0):
    """A copy of `net` (a `SegNet` without a visible head) with one: `vis_dec` drawn with
    `seed`, `vis_head` zero and `vis_ctx_head` the ground's `ctx_head`, so that it starts
    from the ground's coarse labels (much of the photo's ground is what is seen).

    Examples
    --------
    >>> big = add_visible_head(SegNet(NetConfig(num_classes=3)))
    >>> big.config.visible_head, tuple(big.vis_head.weight.shape)
    (True, (3, 24, 1, 1))
    """
    if net.config.visible_head:
        raise SkyrouteError("the network already has a visible head")
    out = SegNet(replace(net.config, visible_head=True))
    missing, unexpected = out.load_state_dict(net.state_dict(), strict=False)
    assert not unexpected and all(k.startswith("vis_") for k in missing)
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        w = out.vis_dec.weight
        fan_in = w.shape[1] * w.shape[2] * w.shape[3]
        w.copy_(torch.randn(w.shape, generator=g) * (2.0 / fan_in) ** 0.5)
        out.vis_dec.bias.zero_()
        out.vis_head.weight.zero_()
        out.vis_head.bias.zero_()
        out.vis_ctx_head.weight.copy_(net.ctx_head.weight)
        out.vis_ctx_head.bias.copy_(net.ctx_head.bias)
    return out.eval()


def _features(net, image: np.ndarray):
    """The frozen network's features of one synthetic photo (nadir at its centre, as in
    training): `(d0, f3, f4)`, float16."""
    h, w = image.shape[:2]
    x = torch.from_numpy(image).permute(2, 0, 1)[None].float().contiguous()
    d0, f3, f4 = net.features(network_input(x, net.config, image_centre((h, w))))
    return d0[..., :h, :w].half(), f3.half(), f4.half()


def _visible_logits(net, d0, f3, f4, gen, p: float | None = None):
    """`(fine, coarse upsampled)` visible logits, before any temperature; `p=0`: no
    dropout (one deterministic sample)."""
    c = net.branch_features(f3.float(), f4.float(), 1, gen, p)
    coarse = F.interpolate(net.vis_ctx_head(c), scale_factor=8.0, mode="bilinear")
    fine = net.visible_fine(d0.float())
    return fine, coarse[..., :fine.shape[-2], :fine.shape[-1]]


def _miou(net, cached) -> float:
    """Mean over images of the visible mIoU (classes the truth holds), no dropout."""
    out = []
    with torch.no_grad():
        for d0, f3, f4, lab in cached:
            fine, coarse = _visible_logits(net, d0, f3, f4, None, 0.0)
            labels = (fine + coarse)[0].argmax(0).numpy()
            out.append(mean_iou_of_truth_classes(confusion(lab.numpy(), labels)))
    return float(np.mean(out))


class VisibleHeadHooks(Hooks):
    """The visible head's part of `loop.fit`: Adam on the head's weights over random crops
    of the cached features (`batch` a step, the learning rate 0.3 times from half way), and
    the visible mIoU of the validation images (no dropout) as the score."""

    def __init__(self, net: SegNet, head: list, train: list, held: list,
                 rng: np.random.Generator, *, steps: int, crop: int, batch: int, lr: float,
                 seed: int):
        self.net, self.head, self.train, self.held = net, head, train, held
        self.steps, self.crop, self.batch, self.rng = steps, crop, batch, rng
        self.gen = torch.Generator().manual_seed(seed)
        for prm in head:
            prm.requires_grad_(True)
        self.opt = torch.optim.Adam(head, lr=lr)
        self.history: list[dict] = []
        self.loss = 0.0

    def train_step(self, step: int) -> None:
        crop, e = self.crop, STRIDE // 2
        loss = 0.0
        for _ in range(self.batch):
            d0, f3, f4, lab = self.train[int(self.rng.integers(len(self.train)))]
            r, c = (int(v) // STRIDE * STRIDE for v in
                    self.rng.integers(0, np.array(lab.shape) - crop + 1))
            fine, coarse = _visible_logits(
                self.net, d0[..., r:r + crop, c:c + crop],
                f3[..., r // e:(r + crop) // e, c // e:(c + crop) // e],
                f4[..., r // STRIDE:(r + crop) // STRIDE, c // STRIDE:(c + crop) // STRIDE],
                self.gen)
            target = lab[None, r:r + crop, c:c + crop].long()
            loss = loss + F.cross_entropy(fine + coarse, target)
        self.opt.zero_grad()
        (loss / self.batch).backward()
        self.opt.step()
        if step + 1 == self.steps // 2:
            for group in self.opt.param_groups:
                group["lr"] *= 0.3
        self.loss = round(float(loss.detach()) / self.batch, 4)

    def validate(self, step: int, epoch: int) -> float:
        score = round(_miou(self.net, self.held), 4)
        self.history.append({"step": step, "val_miou": score,
                             **({"loss": self.loss} if step else {})})
        return score

    def snapshot(self) -> list:
        return [p.detach().clone() for p in self.head]


def _amodal_network(weights: str | os.PathLike, crop: int, seed: int
                    ) -> tuple[SegNet, list, dict]:
    """The amodal network of `weights` with a new visible head (`add_visible_head`), all
    frozen; the head's six tensors; the input card."""
    source = segmenter_file(weights)
    tensors, card = load_weights(source, framework="torch")
    if card.get("target", "labels") != "ground_labels":
        raise SkyrouteError(f"{source.name} predicts {card.get('target', 'labels')}: a "
                            "visible head goes on an amodal network (ground_labels)")
    if crop < STRIDE or crop % STRIDE:
        raise SkyrouteError(f"crop must be a positive multiple of {STRIDE}, got {crop}")
    tensors, config = without_visible_head(tensors, NetConfig.from_dict(card["config"]))
    base = SegNet(config)
    base.load_state_dict(tensors, strict=True)
    net = add_visible_head(base.eval(), seed)
    for prm in net.parameters():
        prm.requires_grad_(False)
    head = [net.vis_dec.weight, net.vis_dec.bias, net.vis_head.weight, net.vis_head.bias,
            net.vis_ctx_head.weight, net.vis_ctx_head.bias]
    return net, head, card


def _open_sets(data, val, val_images: int) -> tuple[SegmentationFolder, SegmentationFolder,
                                                     list[int]]:
    """The training and validation folders (synthetic, seeds checked) and the validation
    seeds."""
    train_set, val_set = open_folder(data, "labels"), open_folder(val, "labels")
    seeds = val_set.seeds()
    for folder, held in ((data, train_set.seeds()), (val, seeds)):
        if held is None:  # a synthetic photo's nadir is its centre, what the network reads
            raise SkyrouteError(f"{folder} has no scenes/ records: use synthetic scenes "
                                "(skyroute dataset make)")
    check_training_seeds(train_set.seeds(), f"training data {data}")
    check_validation_seeds(seeds[:val_images], str(val))
    if len(train_set) == 0 or len(val_set) == 0:
        raise SkyrouteError("no training or no validation images")
    return train_set, val_set, seeds


def _cache(net: SegNet, folder: SegmentationFolder, indices, what: str, crop: int | None,
           progress: bool) -> list:
    """`(d0, f3, f4, labels)` of each image (`_features`); with `crop`, images smaller
    than it are refused."""
    kept = []
    with torch.no_grad():
        for i in tqdm(indices, desc=f"features ({what})", disable=not progress,
                      file=sys.stderr, mininterval=2.0):
            image, lab = folder.load(i)
            if crop is not None and min(lab.shape) < crop:
                raise SkyrouteError(f"crop {crop} is larger than an image "
                                    f"({lab.shape[1]}x{lab.shape[0]}) of {folder.root}")
            kept.append((*_features(net, image), torch.from_numpy(np.asarray(lab, np.uint8))))
    return kept


def train_visible_head(weights: str | os.PathLike, data: str | os.PathLike,
                       val: str | os.PathLike, out: str | os.PathLike, *,
                       images: int = 200, steps: int = 3000, crop: int = 256, batch: int = 4,
                       lr: float = 3e-3, val_images: int = 20, every: int = 250,
                       seed: int = 0, half: bool = False, command: str | None = None,
                       progress: bool = False) -> dict:
    """Train and calibrate a visible head on an amodal network's frozen features and
    write the network with it to `out` (card beside it).

    Parameters
    ----------
    weights : a shipped name ("amodal") or a `.safetensors` path of a network predicting
        `ground_labels`; a visible head it has already is replaced.
    data, val : synthetic dataset folders (`skyroute dataset make`): `images` training
        photos drawn with `seed`, and the first `val_images` validation photos, which
        choose the checkpoint (every `every` steps, by visible mIoU) and fit the
        temperatures. Test seeds are refused.
    steps, crop, batch, lr : Adam steps on random `crop`² crops, `batch` a step; the
        learning rate falls to 0.3 times at half way.
    half : store the floats as float16. command : appended to the card's `reproduce`.

    Returns
    -------
    dict : the card's `visible_head` record.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> train_visible_head("default", d, d, d / "x.safetensors")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    skyroute.errors.SkyrouteError: segmenter-default.safetensors predicts labels: a visible...
    """
    check_weights_out(out, "weights with a visible head")
    net, head, card = _amodal_network(weights, crop, seed)
    config = net.config
    train_set, val_set, seeds = _open_sets(data, val, val_images)
    rng = np.random.default_rng(seed)
    picked = sorted(rng.choice(len(train_set), min(images, len(train_set)),
                               replace=False).tolist())
    h, w = train_set.load(picked[0])[1].shape
    # float16 features at 1, 1/8 and 1/16 of the photo's side, uint8 labels
    per_image = h * w * (2 * (config.widths[0] + config.widths[3] / 64
                              + config.widths[4] / 256) + 1)
    check_memory(int(per_image * (len(picked) + val_images)),
                 f"keeping the features of {len(picked) + val_images} images",
                 "use fewer --images")
    train = _cache(net, train_set, picked, "train", crop, progress)
    held = _cache(net, val_set, range(min(val_images, len(val_set))), "val", None, progress)
    # the crops are drawn by the generator that picked the images, after them
    hooks = VisibleHeadHooks(net, head, train, held, rng, steps=steps, crop=crop, batch=batch,
                             lr=lr, seed=seed)
    best: Best = fit(hooks, epochs=1, steps_per_epoch=steps, validate_first=True,
                     validate_every=every, progress=progress, desc="visible head").best
    with torch.no_grad():
        for prm, v in zip(head, best.state, strict=True):
            prm.copy_(v)
            prm.requires_grad_(False)
    t_fine, t_branch, nll_before, nll_after = _fit(net, held, seed)
    t = float(net.temperature)  # the runtimes divide every logit by it
    state = net.state_dict()
    for name, tv in (("vis_head", t_fine), ("vis_ctx_head", t_branch)):
        for part in ("weight", "bias"):
            state[f"{name}.{part}"] = state[f"{name}.{part}"] * (t / tv)
    record = {"data": str(data), "images": len(picked), "val": str(val),
              "val_images": len(held), "val_seeds": [int(min(seeds[:len(held)])),
                                                     int(max(seeds[:len(held)]))],
              "steps": steps, "crop": crop, "batch": batch, "lr": lr, "seed": seed,
              "best_step": best.step, "val_miou": best.score, "history": hooks.history,
              "fine_temperature": round(t_fine, 4), "branch_temperature": round(t_branch, 4),
              "nll_before": round(nll_before, 4), "nll_after": round(nll_after, 4),
              "input_sha256": card.get("sha256"),
              "folded": "vis_head and vis_ctx_head scaled by temperature / their own"}
    card = {k: v for k, v in card.items() if k not in ("sha256", "file")}
    card["config"] = net.config.to_dict()
    card["visible_head"] = record
    if command:
        card["reproduce"] = [*reproduce_lines(card), command]
    save_weights(state, out, card, half=half)
    return record


def _fit(net, held, seed: int, per_image: int = 8192, mc: int = 8):
    """The visible head's two temperatures by the NLL of its MC-mean probabilities at up
    to `per_image` random pixels of each validation image: `(t_fine, t_branch, nll at 1,
    nll after)`."""
    rng = np.random.default_rng(seed)
    gen = torch.Generator().manual_seed(seed)
    fines, coarses, labels = [], [], []
    with torch.no_grad():
        for d0, f3, f4, lab in held:
            idx = torch.from_numpy(rng.choice(lab.numel(), min(per_image, lab.numel()),
                                              replace=False))
            rows = [_visible_logits(net, d0, f3, f4, gen) for _ in range(mc)]
            k = rows[0][0].shape[1]
            fines.append(rows[0][0].reshape(1, k, -1)[:, :, idx])
            coarses.append(torch.cat([c.reshape(1, k, -1)[:, :, idx] for _, c in rows]))
            labels.append(lab.reshape(-1)[idx].long())
    fine, coarse, y = torch.cat(fines, -1), torch.cat(coarses, -1), torch.cat(labels)
    t_fine, t_branch, after = fit_temperatures(fine, coarse, y, start=1.0)
    before = fit_temperatures(fine, coarse, y, grid=(1.0,))[2]
    return t_fine, t_branch, before, after
