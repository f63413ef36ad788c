"""Train the partial-convolution inpainter as a GAN (hole, valid, TV and adversarial losses).

Two modes, both on crops of synthetic scenes held in memory:

- `random` (the paper's): an unoccluded orthographic image with a random irregular hole
  (strokes, blobs, leaning-building shapes); the target is the same orthographic image.
- `paired` (only a renderer allows it): the perspective image with a hole where the
  ground is really hidden (or where the automated mask says a road may be), and the
  orthographic image as the target inside the hole.

Everything random comes from one seed: a numpy Generator for crops and masks, a torch
Generator for dropout, weight initialisation under a forked global RNG (left untouched).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from skyroute.classes import id_of
from skyroute.errors import SkyrouteError
from skyroute.occlusion.masks import auto_mask, random_mask
from skyroute.occlusion.pconv import (
    PatchDiscriminator,
    build,
    reconstruction_losses,
    rgb_tensor,
    to_tensor,
)
from skyroute.occlusion.pconv_layers import DEFAULT_CONFIG, base_fill
from skyroute.training.loop import Hooks, fit
from skyroute.training.losses import navigable_loss

MODES = ("random", "paired")
BUILDING = id_of("building")
TREE = id_of("tree")


@dataclass
class TrainConfig:
    """Everything that decides the trained weights (recorded in the model card)."""

    mode: str = "paired"
    target: str = "ground"
    epochs: int = 40
    batch: int = 8
    crop: int = 128
    seed: int = 0
    lr: float = 5e-4
    w_hole: float = 6.0
    w_valid: float = 1.0
    w_tv: float = 0.1
    w_adv: float = 0.05
    w_seg: float = 0.0
    w_nav: float = 0.0
    gan_start: float = 0.2
    net: dict[str, Any] = field(default_factory=lambda: dict(DEFAULT_CONFIG))

    def steps(self, n_scenes: int) -> int:
        """One epoch = one crop per training scene."""
        return max(1, math.ceil(self.epochs * n_scenes / self.batch))


@dataclass
class Sample:
    """One training scene: network input view, target view, candidate holes (paired)."""

    image: np.ndarray
    target: np.ndarray
    holes: tuple[np.ndarray, ...] = ()
    labels: np.ndarray | None = None  # ground labels, for a segmentation critic


def ground_view(
    ortho_image: np.ndarray, ortho_labels: np.ndarray, ground_labels: np.ndarray
) -> np.ndarray:
    """The orthographic image with tree canopy taken away: what the ground itself looks like.

    Top-down, a canopy still covers the road beneath it, and a UGV drives under canopy. Where
    the orthographic view shows a tree but the ground is something else, each pixel takes the
    colour of the nearest pixel where that ground class is seen directly (road continues as
    road, a lane marking as marking). Classes never seen directly keep the canopy.

    Examples
    --------
    >>> from skyroute.classes import id_of
    >>> ortho = np.zeros((4, 4, 3), np.uint8); ortho[:, :2] = 90  # road left, canopy right
    >>> seen = np.full((4, 4), id_of("tree"), np.uint8); seen[:, :2] = id_of("road")
    >>> ground = np.full((4, 4), id_of("road"), np.uint8)
    >>> int(ground_view(ortho, seen, ground)[0, 3, 0])  # the canopy's road looks like road
    90
    """
    import cv2  # OpenCV: loaded when a crop or a sample first needs it

    src = np.asarray(ortho_image, np.uint8)
    out = src.copy()
    flat = src.reshape(-1, 3)
    under = (ortho_labels == TREE) & (ground_labels != TREE)
    for k in np.unique(ground_labels[under]):
        seen = (ortho_labels == k) & (ground_labels == k)
        if not seen.any():
            continue
        # Each seen pixel is its own label; the transform names the nearest for every pixel.
        _, nearest = cv2.distanceTransformWithLabels(
            (~seen).astype(np.uint8), cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_PIXEL)
        index = np.zeros(int(seen.sum()) + 1, np.int64)
        index[nearest[seen]] = np.flatnonzero(seen)
        fill = under & (ground_labels == k)
        out[fill] = flat[index[nearest[fill]]]
    return out


HOLES = ("both", "hidden", "auto")


def paired_sample(scene: Any, *, target: str = "ground", holes: str = "both") -> Sample:
    """Perspective in, the view from straight above out; holes: the true hidden ground and
    the automated mask.

    The auto mask (from the perspective ground-truth labels, camera kernel, trees and
    vehicles as occluders) is what the pipeline gives the network: inside it the target is
    what a camera straight above sees (road, or the roof or car standing there). `target`
    `"ground"` also takes tree canopy away (`ground_view`); `"ortho"` keeps it.
    `holes` picks the candidate holes: `"both"`, `"hidden"` or `"auto"`.

    Examples
    --------
    >>> from skyroute.world import make_scene
    >>> s = paired_sample(make_scene(1, 64))
    >>> len(s.holes), s.target.shape
    (2, (64, 64, 3))
    """
    if holes not in HOLES:
        raise SkyrouteError(f"unknown holes {holes!r}; known: {', '.join(HOLES)}")
    hidden = np.asarray(scene.occluded, bool) & (np.asarray(scene.ground_labels) != BUILDING)
    auto = auto_mask(scene.labels, camera=getattr(scene, "camera", None), trees=True,
                     vehicles=True)
    want = np.asarray(scene.ortho_image)
    if target == "ground":
        want = ground_view(want, np.asarray(scene.ortho_labels), np.asarray(scene.ground_labels))
    elif target != "ortho":
        raise SkyrouteError(f"unknown paired target {target!r}; known: ground, ortho")
    chosen = {"both": (hidden, auto), "hidden": (hidden,), "auto": (auto,)}[holes]
    return Sample(np.asarray(scene.image), want, chosen, np.asarray(scene.ground_labels, np.uint8))


def random_sample(scene: Any) -> Sample:
    """The unoccluded orthographic view, in and out (holes are drawn per crop); its labels
    are what a segmentation critic is scored against.

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> s = random_sample(SimpleNamespace(ortho_image=np.zeros((8, 8, 3), np.uint8)))
    >>> s.holes, s.labels
    ((), None)
    """
    ortho = np.asarray(scene.ortho_image)
    labels = getattr(scene, "ortho_labels", None)
    return Sample(ortho, ortho, labels=None if labels is None else np.asarray(labels, np.uint8))


def make_batch(
    samples: Sequence[Sample], cfg: TrainConfig, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`(images, holes, targets, labels)` crops: uint8 `(B,c,c,3)`, bool `(B,c,c)`,
    uint8, and the ground labels `(B,c,c)` (255 where a sample has none).

    Examples
    --------
    >>> img = np.zeros((40, 40, 3), np.uint8)
    >>> imgs, holes, tgts, labs = make_batch([Sample(img, img)], TrainConfig(batch=2, crop=32),
    ...                                      np.random.default_rng(0))
    >>> imgs.shape, holes.dtype, int(labs.max())
    ((2, 32, 32, 3), dtype('bool'), 255)
    """
    c = cfg.crop
    imgs, holes, tgts, labs = [], [], [], []
    for _ in range(cfg.batch):
        s = samples[int(rng.integers(len(samples)))]
        h, w = s.image.shape[:2]
        if h < c or w < c:
            raise SkyrouteError(f"scene of {w}x{h} pixels is smaller than the {c}-pixel crop")
        if s.holes:
            full = s.holes[int(rng.integers(len(s.holes)))]
            rows, cols = np.nonzero(full)
            if len(rows) and rng.random() < 0.9:  # centre most crops on the hole
                j = int(rng.integers(len(rows)))
                r0 = int(np.clip(rows[j] - rng.integers(c), 0, h - c))
                c0 = int(np.clip(cols[j] - rng.integers(c), 0, w - c))
            else:
                r0, c0 = int(rng.integers(h - c + 1)), int(rng.integers(w - c + 1))
            hole = full[r0 : r0 + c, c0 : c0 + c]
        else:
            r0, c0 = int(rng.integers(h - c + 1)), int(rng.integers(w - c + 1))
            hole = random_mask((c, c), rng)
        img = s.image[r0 : r0 + c, c0 : c0 + c]
        tgt = s.target[r0 : r0 + c, c0 : c0 + c]
        k, flip = int(rng.integers(4)), bool(rng.integers(2))
        lab = (s.labels[r0 : r0 + c, c0 : c0 + c] if s.labels is not None
               else np.full((c, c), 255, np.uint8))
        views = [np.rot90(a, k) for a in (img, hole, tgt, lab)]
        if flip:
            views = [a[:, ::-1] for a in views]
        imgs.append(views[0])
        holes.append(views[1])
        tgts.append(np.where(views[1][..., None], views[2], views[0]))
        labs.append(views[3])
    return np.stack(imgs), np.stack(holes), np.stack(tgts), np.stack(labs)


class InpainterHooks(Hooks):
    """The inpainter's part of `loop.fit`: a batch of crops with holes, the reconstruction
    (and critic) losses, the adversarial loss from `cfg.gan_start` of the steps on, one
    generator and one discriminator step; running losses every 100 steps into `history`,
    and `checkpoint(state, history)` when `fit` asks."""

    def __init__(self, samples: Sequence[Sample], cfg: TrainConfig, total: int,
                 init: dict[str, torch.Tensor] | None,
                 critic: Callable[[torch.Tensor], torch.Tensor] | None,
                 checkpoint: Callable[[dict, dict], None] | None):
        self.samples, self.cfg, self.total = samples, cfg, total
        self.critic, self.save = critic, checkpoint
        self.rng = np.random.default_rng(cfg.seed)
        self.gen = torch.Generator().manual_seed(cfg.seed)
        with torch.random.fork_rng(devices=[]):  # seeded initial weights, global RNG untouched
            torch.manual_seed(cfg.seed)
            self.net = build(cfg.net)
            self.disc = PatchDiscriminator()
        if init is not None:
            self.net.load_state_dict(init)
        self.opt_g = torch.optim.Adam(self.net.parameters(), lr=cfg.lr, betas=(0.5, 0.999))
        self.opt_d = torch.optim.Adam(self.disc.parameters(), lr=cfg.lr, betas=(0.5, 0.999))
        self.sched = torch.optim.lr_scheduler.CosineAnnealingLR(self.opt_g, total,
                                                                eta_min=cfg.lr * 0.05)
        self.gan_from = int(cfg.gan_start * total)
        self.history: dict[str, Any] = {"steps_planned": total, "losses": []}
        self.running: dict[str, float] = {}
        self.net.train()

    def _critic_losses(self, comp: torch.Tensor, hole: torch.Tensor, labs: np.ndarray,
                       losses: dict) -> torch.Tensor | float:
        """The critic's weighted losses inside the hole (0 without labels there)."""
        cfg = self.cfg
        lab = torch.from_numpy(labs.astype(np.int64))
        lab[hole[:, 0] == 0] = 255  # judged inside the hole only
        if not bool((lab != 255).any()):  # a batch without labels gives the critic nothing
            return 0.0
        logits = self.critic(comp)
        losses["seg"] = F.cross_entropy(logits, lab, ignore_index=255)
        losses["nav"] = navigable_loss(logits, lab)
        return cfg.w_seg * losses["seg"] + cfg.w_nav * losses["nav"]

    def _discriminator_step(self, target, comp, hole) -> torch.Tensor:
        d_real = self.disc(target, hole)
        d_fake = self.disc(comp.detach(), hole)
        # Only patches that saw the hole are judged: the rest is the real image in both.
        seen = F.adaptive_max_pool2d(hole, d_fake.shape[-2:])
        d_loss = (((d_real - 1.0) ** 2 + (d_fake**2) * seen).mean())
        self.opt_d.zero_grad(set_to_none=True)
        d_loss.backward()
        self.opt_d.step()
        return d_loss

    def train_step(self, step: int) -> dict[str, str] | None:
        cfg, net = self.cfg, self.net
        imgs, holes, tgts, labs = make_batch(self.samples, cfg, self.rng)
        x, valid = to_tensor(imgs, holes)
        hole = 1.0 - valid
        target = rgb_tensor(tgts)
        base = base_fill(imgs, holes, net.base)
        out = net(x, valid, self.gen, None if base is None else rgb_tensor(base))
        losses = reconstruction_losses(out, target, hole)
        comp = out * hole + target * valid  # what the critic and the discriminator judge
        loss = cfg.w_hole * losses["hole"] + cfg.w_valid * losses["valid"] + cfg.w_tv * losses["tv"]
        if self.critic is not None and (cfg.w_seg > 0 or cfg.w_nav > 0):
            loss = loss + self._critic_losses(comp, hole, labs, losses)
        use_gan = cfg.w_adv > 0 and step >= self.gan_from
        if use_gan:
            adv = ((self.disc(comp, hole) - 1.0) ** 2).mean()
            losses["adv"] = adv
            loss = loss + cfg.w_adv * adv
        self.opt_g.zero_grad(set_to_none=True)
        loss.backward()
        self.opt_g.step()
        self.sched.step()
        if use_gan:
            losses["disc"] = self._discriminator_step(target, comp, hole)
        for k, v in losses.items():
            val = float(v.detach())
            self.running[k] = 0.98 * self.running.get(k, val) + 0.02 * val
        done = step + 1
        if done % 100 == 0 or done == self.total:
            self.history["losses"].append(
                {"step": done, **{k: round(v, 5) for k, v in self.running.items()}})
        return {k: f"{v:.3f}" for k, v in self.running.items()} if done % 20 == 0 else None

    def checkpoint(self, step: int) -> None:
        if self.save is not None:
            self.history["steps_done"] = step
            self.save(_state(self.net), self.history)


def train(
    samples: Sequence[Sample],
    cfg: TrainConfig,
    *,
    steps: int | None = None,
    time_limit_s: float | None = None,
    progress: bool = False,
    checkpoint: Callable[[dict, dict], None] | None = None,
    checkpoint_every: int = 500,
    init: dict[str, torch.Tensor] | None = None,
    critic: Callable[[torch.Tensor], torch.Tensor] | None = None,
) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """Train a generator; returns its state dict and a history (losses, steps done).

    `steps` overrides the epoch count; `time_limit_s` stops early (the history says so)
    so that a run always leaves weights. `checkpoint(state, history)` is called every
    `checkpoint_every` steps. `init` starts from trained weights (fine-tuning).

    `critic` (with `cfg.w_seg` or `cfg.w_nav` > 0) is a frozen segmentation network,
    RGB in [0,1] to class logits: its cross-entropy against the ground labels inside the
    hole (and that of its navigable-or-not verdict, `losses.navigable_loss`) is added to
    the loss, so the fill is pushed to look like what is really there *to a segmenter* (a
    task loss from skyroute's own network, not a pretrained perceptual one).

    Examples
    --------
    >>> train([], TrainConfig())
    Traceback (most recent call last):
    ...
    skyroute.errors.SkyrouteError: no training scenes
    """
    if cfg.mode not in MODES:
        raise SkyrouteError(f"unknown training mode {cfg.mode!r}; known: {', '.join(MODES)}")
    if not samples:
        raise SkyrouteError("no training scenes")
    total = int(steps) if steps is not None else cfg.steps(len(samples))
    hooks = InpainterHooks(samples, cfg, total, init, critic, checkpoint)
    result = fit(hooks, epochs=1, steps_per_epoch=total,
                 checkpoint_every=checkpoint_every if checkpoint is not None else None,
                 time_limit_s=time_limit_s, progress=progress, desc=f"inpaint[{cfg.mode}]")
    history = hooks.history
    if result.stopped_early:
        history["stopped_early"] = f"time limit {time_limit_s:.0f} s reached"
    history["steps_done"] = result.steps
    history["seconds"] = result.seconds
    history["config"] = asdict(cfg)
    return _state(hooks.net), history


def _state(net: torch.nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in net.state_dict().items()}
