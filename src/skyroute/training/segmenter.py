"""Training the segmenter (and the amodal network, its `ground_labels` variant).

Seeded, augmented random crops (`augment`), the partial-label loss (`losses`), validation
mIoU each epoch (`validation`), the best checkpoint written as it is found, and a softmax
temperature fitted at the end; the loop itself is `loop.fit`. Everything random comes
from generators seeded by `TrainConfig.seed` (numpy for crops and augmentation, a torch
generator for dropout, a forked torch RNG for weight init), so one command gives one model
on one machine. bf16 autocast is used where the CPU has native bf16 (AMX/AVX-512): about
twice as fast, and the card records which precision trained the model.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from skyroute.classes import NAMES
from skyroute.datasets.realsets import RealSet, draw_real, open_real_sets
from skyroute.errors import SkyrouteError
from skyroute.io.weights import save_weights
from skyroute.perception.metrics import iou_from_confusion, mean_iou
from skyroute.perception.network import (
    NetConfig,
    SegNet,
    encoder_param_groups,
    image_centre,
    lean_field,
    normalize,
    with_field,
)
from skyroute.training.augment import augment_crop
from skyroute.training.loop import Best, Hooks, fit
from skyroute.training.losses import class_weights, partial_label_loss
from skyroute.training.segmenter_setup import (
    TrainConfig,
    TrainingData,
    bf16_available,
    initial_weights,
    lr_factor,
    new_card,
    new_network,
    open_data,
)
from skyroute.training.validation import fit_temperature, validate, validate_coarse

__all__ = ["SegmenterHooks", "TrainConfig", "train_segmenter"]


class SegmenterHooks(Hooks):
    """The segmenter's part of `loop.fit`: a shuffled epoch of augmented crops (synthetic
    and a `real_share` of real ones), the partial-label loss under autocast, AdamW with
    warm-up and cosine decay, and validation each epoch; each new best is written to `out`
    with the card (so a stopped run leaves its best checkpoint)."""

    def __init__(self, net: SegNet, cfg: TrainConfig, data: TrainingData, real_sets: list[RealSet],
                 weights: torch.Tensor, precision: str, steps_per_epoch: int,
                 rng: np.random.Generator, card: dict, out: Path, say: Callable[[str], None],
                 t_start: float):
        self.net, self.cfg, self.data, self.real_sets = net, cfg, data, real_sets
        self.real_train = [x for rs in real_sets for x in rs.train]
        self.real_val = [x for rs in real_sets for x in rs.val]
        self.weights, self.precision, self.rng = weights, precision, rng
        self.card, self.out, self.say, self.t_start = card, out, say, t_start
        self.steps_per_epoch = steps_per_epoch
        self.total = cfg.epochs * steps_per_epoch
        self.gen = torch.Generator().manual_seed(cfg.seed)
        self.opt = torch.optim.AdamW(encoder_param_groups(net, cfg.lr, cfg.encoder_lr_scale,
                                                          cfg.freeze_blocks),
                                     lr=cfg.lr, weight_decay=cfg.weight_decay)
        self.sched = torch.optim.lr_scheduler.LambdaLR(
            self.opt, lambda s: lr_factor(s, self.total))
        self.amodal = cfg.target == "ground_labels"
        self.order = np.zeros(0, np.int64)
        self.losses: list[float] = []
        self.row: dict = {}
        net.train()

    def start_epoch(self, epoch: int) -> None:
        order = self.rng.permutation(len(self.data.train))
        need = self.steps_per_epoch * self.cfg.batch
        self.order = np.resize(order, need) if need > order.size else order[:need]
        self.losses = []

    def _batch(self, j: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """Network input, class sets and hidden-pixel weights (None: all weigh 1) of step
        `j` of the epoch."""
        cfg, ncfg = self.cfg, self.net.config
        batch = []
        picks = self.order[j * cfg.batch : (j + 1) * cfg.batch]
        n_real = round(cfg.real_share * len(picks)) if self.real_train else 0
        fields = []  # lean fields of the crops (a lean-field network only)
        for i in picks[: len(picks) - n_real]:
            image, labels, occ = self.data.train[i]
            crop = augment_crop(image, labels, cfg.crop, self.rng, (cfg.scale_min, cfg.scale_max),
                                None if occ is None else occ.view(np.uint8),
                                photometric=cfg.photometric,
                                nadir=image_centre(labels.shape) if ncfg.lean_field else None)
            if ncfg.lean_field:
                fields.append(crop[-1])
            hidden = crop[2] if occ is not None else torch.zeros_like(crop[1])
            batch.append((crop[0], 1 << crop[1], hidden))  # ids as one-class sets
        for image, sets, _ in (draw_real(self.rng, self.real_sets, n_real) if n_real else ()):
            img, st = augment_crop(image, sets, cfg.crop, self.rng,
                                   (cfg.real_scale_min, cfg.real_scale_max),
                                   photometric=cfg.photometric)
            batch.append((img, st, torch.zeros_like(st)))
            if ncfg.lean_field:  # real photos are near-orthographic: nothing leans
                fields.append(lean_field((cfg.crop, cfg.crop), None)[0])
        x = with_field(normalize(torch.stack([b[0] for b in batch])), ncfg,
                       torch.stack(fields) if fields else None)
        y = torch.stack([b[1] for b in batch])
        occ_w = None
        if cfg.hidden_weight != 1.0:
            occ_w = torch.stack([b[2] for b in batch]).float() * (cfg.hidden_weight - 1.0) + 1
        return x, y, occ_w

    def train_step(self, step: int) -> dict[str, str]:
        x, y, occ_w = self._batch(step % self.steps_per_epoch)
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=self.precision == "bf16"):
            logits = self.net(x, generator=self.gen)
        loss = partial_label_loss(logits, y, self.weights, occ_w)
        if not torch.isfinite(loss):
            raise SkyrouteError(f"training diverged (loss {loss.item()}); try a lower --lr")
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        self.opt.step()
        self.sched.step()
        self.losses.append(loss.item())
        return {"loss": f"{np.mean(self.losses[-20:]):.3f}",
                "lr": f"{self.sched.get_last_lr()[0]:.1e}"}

    def _real_scores(self, row: dict) -> dict | None:
        """Each real set's coarse IoU (its validation groups) into `row`; None without."""
        if not self.real_val:
            return None
        by_set = {rs.name: validate_coarse(self.net, rs.val) for rs in self.real_sets if rs.val}
        real_iou = by_set[next(iter(by_set))] if len(by_set) == 1 else \
            {f"{name}.{c}": v for name, iou in by_set.items() for c, v in iou.items()}
        row["val_real_coarse_miou"] = round(float(np.mean(
            [np.nanmean(list(iou.values())) for iou in by_set.values()])), 4)
        row["val_real_iou"] = {n: round(v, 4) for n, v in real_iou.items()}
        self.say(f"  real validation: coarse mIoU {row['val_real_coarse_miou']:.4f}  "
                 + " ".join(f"{n}={v:.3f}" for n, v in real_iou.items()))
        return real_iou

    def validate(self, step: int, epoch: int) -> float:
        if self.amodal:
            cm, nav_cm = validate(self.net, self.data.val, hidden=True)
        else:
            cm, nav_cm = validate(self.net, self.data.val), None
        iou, miou = iou_from_confusion(cm), mean_iou(cm)
        row = {"epoch": epoch + 1, "steps": step,
               "loss": round(float(np.mean(self.losses)), 4), "val_miou": round(miou, 4),
               "minutes": round((time.monotonic() - self.t_start) / 60, 2)}
        real_iou = self._real_scores(row)
        if nav_cm is not None:
            row["val_hidden_nav_iou"] = round(float(iou_from_confusion(nav_cm)[1]), 4)
        self.card["history"].append(row)
        hid = f"hidden nav IoU {row['val_hidden_nav_iou']:.4f}  " if self.amodal else ""
        self.say(f"epoch {epoch + 1}: loss {row['loss']:.4f}  val mIoU {miou:.4f}  {hid}"
                 + " ".join(f"{n}={v:.3f}" for n, v in zip(NAMES, iou, strict=True))
                 + f"  ({row['minutes']:.1f} min)")
        self.row = {**row, "val_iou": {n: (None if np.isnan(v) else round(float(v), 4))
                                       for n, v in zip(NAMES, iou, strict=True)}}
        # an amodal network is kept for the ground it sees and the ground it must infer
        # (validation images with no hidden ground give NaN: then mIoU alone decides)
        hidden_iou = row.get("val_hidden_nav_iou", float("nan"))
        score = 0.5 * (miou + hidden_iou) if self.amodal and math.isfinite(hidden_iou) else miou
        if real_iou is not None:  # real photos count as much as the synthetic city
            score = 0.5 * (score + row["val_real_coarse_miou"])
        return score if math.isfinite(score) else -math.inf  # any real score beats none

    def snapshot(self) -> dict[str, torch.Tensor]:
        return {k: v.detach().clone() for k, v in self.net.state_dict().items()}

    def on_best(self, best: Best) -> None:
        row = self.row
        self.card["metrics"] = {
            "best_epoch": best.epoch + 1,
            "val_miou_deterministic": row["val_miou"],
            **({"val_hidden_nav_iou": row["val_hidden_nav_iou"]} if self.amodal else {}),
            **({"val_real_coarse_miou": row["val_real_coarse_miou"],
                "val_real_iou": row["val_real_iou"]} if "val_real_iou" in row else {}),
            "val_iou": row["val_iou"],
        }
        self.card["training"]["steps_done"] = best.step
        save_weights(best.state, self.out, self.card)


def train_segmenter(
    data: str | Path | list[str | Path],
    out: str | Path,
    *,
    val: str | Path | None = None,
    config: TrainConfig | None = None,
    net_config: NetConfig | None = None,
    init: str | Path | None = None,
    command: str | None = None,
    progress: bool = True,
    log: Callable[[str], None] | None = None,
    allow_test_seeds: bool = False,
    real: str | Path | None = None,
    mapping: str | Path = "dubai",
    real_groups: list[str] | None = None,
    real_val_groups: list[str] | None = None,
) -> dict:
    """Train a segmenter on a dataset folder and save the best checkpoint to `out`.

    Without `val`, a seeded 10% of the training images (at least one) is held out for
    validation. `init` starts from a saved checkpoint (its network config is used; a warm
    restart of the schedule), and the card records that checkpoint's checksum and command.
    The saved model card holds the data, seeds, hyper-parameters, the command, the per-epoch
    history and the validation metrics of the kept checkpoint. Returns the card.

    Scenes from held-out seeds (test split, reserved; `datasets.seeds.check_training_seeds`)
    in the training or validation data are refused unless `allow_test_seeds`.

    `real` adds a colour-mask dataset of real photos (`datasets.colourmasks`, read with
    `mapping`): its `real_groups` train (a `real_share` of every batch, with the
    partial-label loss), its `real_val_groups` validate (coarse-class IoU), and the kept
    checkpoint is the one best on the mean of synthetic mIoU and real coarse mIoU.

    Examples
    --------
    >>> train_segmenter("data/train", "seg.bin")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    skyroute.errors.SkyrouteError: --out must end in .safetensors: seg.bin
    """
    cfg = config or TrainConfig()
    cfg.check()
    init_tensors, init_card, ncfg = initial_weights(init, net_config)
    out = Path(out)
    if out.suffix != ".safetensors":
        raise SkyrouteError(f"--out must end in .safetensors: {out}")
    say = log or (lambda msg: tqdm.write(msg, file=sys.stderr))
    t_start = time.monotonic()
    rng = np.random.default_rng(cfg.seed)
    loaded = open_data(data, val, cfg, ncfg, rng, allow_test_seeds=allow_test_seeds,
                       progress=progress)
    if real is not None and not real_groups:
        raise SkyrouteError("--real needs --real-groups (the groups that train)")
    real_sets = [] if real is None else open_real_sets(real, mapping, real_groups,
                                                       real_val_groups,
                                                       cfg.target == "ground_labels", progress)
    precision = cfg.precision
    if precision == "auto":
        precision = "bf16" if bf16_available() else "fp32"
    weights = class_weights([lab for _, lab, _ in loaded.train], cfg.class_weight_power,
                            [st for rs in real_sets for _, st, _ in rs.train])
    net = new_network(cfg, ncfg, init_tensors, init)
    steps_per_epoch = cfg.steps_per_epoch or max(1, math.ceil(len(loaded.train) / cfg.batch))
    card = new_card(out.stem, cfg, ncfg, loaded, val=val, precision=precision, weights=weights,
                    steps_per_epoch=steps_per_epoch, real=real, real_sets=real_sets,
                    allow_test_seeds=allow_test_seeds, init=init, init_card=init_card,
                    command=command)
    say(f"training on {len(loaded.train)} images, validating on {len(loaded.val)}; "
        f"{cfg.epochs} epochs x {steps_per_epoch} steps, batch {cfg.batch}, crop {cfg.crop}, "
        f"{precision}")
    hooks = SegmenterHooks(net, cfg, loaded, real_sets, weights, precision, steps_per_epoch,
                           rng, card, out, say, t_start)
    result = fit(hooks, epochs=cfg.epochs, steps_per_epoch=steps_per_epoch,
                 time_limit_s=60 * cfg.time_limit_min if cfg.time_limit_min else None,
                 started=t_start, progress=progress, desc="epoch")
    if result.stopped_early:
        say(f"time limit of {cfg.time_limit_min} min reached after {result.steps} steps")
    card["training"]["stopped_early"] = result.stopped_early
    card["training"]["total_steps_planned"] = hooks.total
    card["training"]["minutes"] = round((time.monotonic() - t_start) / 60, 2)
    net.load_state_dict(result.best.state)
    if cfg.calibrate:
        t, before, after = fit_temperature(net, loaded.val, cfg.calib_samples, cfg.seed)
        net.temperature.fill_(t)
        card["metrics"]["temperature"] = round(t, 4)
        card["metrics"]["val_ece_mc_before_temperature"] = round(before, 4)
        card["metrics"]["val_ece_mc_after_temperature"] = round(after, 4)
        say(f"temperature {t:.3f}: validation ECE {before:.4f} -> {after:.4f}")
    save_weights({k: v.detach().clone() for k, v in net.state_dict().items()}, out, card)
    say(f"saved {out} (best epoch {card['metrics']['best_epoch']}, "
        f"val mIoU {card['metrics']['val_miou_deterministic']:.4f})")
    return card
