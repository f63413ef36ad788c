"""CLI: `skyroute train inpaint`, `skyroute evaluate inpaint`, `skyroute evaluate mask`."""

from __future__ import annotations

import argparse
import shlex
from collections.abc import Iterator
from typing import Any

from skyroute.cli.options import check_output_files, integer, number
from skyroute.datasets import read_dataset
from skyroute.datasets.seeds import check_training_seeds
from skyroute.errors import SkyrouteError
from skyroute.io.atomic import write_bytes, write_text
from skyroute.io.routes import to_json
from skyroute.io.weights import check_weights_out, load_weights, save_weights
from skyroute.limits import MAX_KERNEL, MAX_SAMPLES, MAX_SEED, MAX_SIDE
from skyroute.occlusion.inpainter import Inpainter, load_inpainter
from skyroute.occlusion.pconv_layers import DEFAULT_CONFIG
from skyroute.perception import load_segmenter
from skyroute.viz.occlusion import inpaint_figure


def register(cli: Any) -> None:
    """Add the occlusion subcommands to the router (see `skyroute.cli`)."""
    _add_train_inpaint(cli)
    _add_evaluate(cli)


def _add_train_inpaint(cli: Any) -> None:
    """`skyroute train inpaint` (the trainer is `skyroute.training.inpainter`)."""
    p = cli.train.add_parser(
        "inpaint", help="train the partial-convolution inpainter (pconv)",
        description="Train the pconv inpainter on a synthetic dataset folder.",
    )
    p.add_argument("--data", required=True, nargs="+", metavar="FOLDER",
                   help="training dataset folder(s) (skyroute dataset make)")
    p.add_argument("--out", required=True,
                   help="output .safetensors (a .json card is written beside it)")
    p.add_argument("--mode", choices=("random", "paired"), default="paired",
                   help="random: ortho images + random holes (the paper's); paired: perspective "
                        "in, orthographic target (default)")
    p.add_argument("--target", choices=("ground", "ortho"), default="ground",
                   help="paired only: the top-down view with tree canopy taken away (ground, "
                        "default) or the plain orthographic image (ortho)")
    p.add_argument("--holes", choices=("both", "hidden", "auto"), default="both",
                   help="paired only: train on the true hidden ground, the automated mask, "
                        "or both (default)")
    p.add_argument("--epochs", type=integer(1, 100_000), default=40,
                   help="crops per scene (default 40)")
    p.add_argument("--steps", type=integer(1, 10_000_000), default=None,
                   help="exact step count (overrides --epochs)")
    p.add_argument("--batch", type=integer(1, 4096), default=8, help="crops per training step (8)")
    p.add_argument("--crop", type=integer(16, MAX_SIDE), default=128,
                   help="training crop side in pixels (128)")
    p.add_argument("--seed", type=integer(0, MAX_SEED), default=0,
                   help="seed of crops, holes, dropout and initial weights (0)")
    p.add_argument("--lr", type=number(0, 10, above=True), default=5e-4,
                   help="Adam learning rate (default 5e-4)")
    p.add_argument("--base", choices=("telea", "none"), default="telea",
                   help="refine a Telea diffusion fill (default) or paint from scratch")
    p.add_argument("--init", default=None,
                   help="start from these inpainter weights (fine-tuning); recorded in the card")
    p.add_argument("--critic", default=None,
                   help="segmenter (name or file) whose cross-entropy against the ground labels "
                        "inside the hole is added to the loss (paired mode: the ground labels; "
                        "random: the orthographic labels)")
    p.add_argument("--w-seg", type=number(0, 1e6), default=0.5,
                   help="weight of the critic's loss")
    p.add_argument("--w-nav", type=number(0, 1e6), default=0.0,
                   help="weight of the critic's navigable-or-not loss (default 0)")
    p.add_argument("--scenes", type=integer(1), default=None,
                   help="use only the first N scenes of each folder")
    p.add_argument("--time-limit", type=number(0, None, above=True), default=None,
                   metavar="MIN",
                   help="stop after MIN minutes and save (the card records the steps done)")
    p.add_argument("--val", default=None, help="validation folder: L1/PSNR recorded in the card")
    p.add_argument("--val-scenes", type=integer(1), default=20,
                   help="validation scenes scored from --val (20)")
    p.add_argument("--allow-test-seeds", action="store_true",
                   help="train even on scenes with held-out seeds (test 200000-299999, "
                        "reserved >= 1000000); recorded in the model card")
    p.add_argument("--threads", type=integer(1, 1024), default=2, help="torch CPU threads (2)")
    p.set_defaults(handler=_train)


def _add_evaluate(cli: Any) -> None:
    """`skyroute evaluate inpaint` and `skyroute evaluate mask` (`experiments.occlusion`)."""
    e = cli.evaluate.add_parser(
        "inpaint", help="score inpainters on held-out scenes (L1, PSNR, road IoU, uncertainty)",
    )
    e.add_argument("--data", required=True, help="held-out dataset folder (e.g. data/test)")
    e.add_argument("--scenes", type=integer(1), default=30, help="first N scenes (default 30)")
    e.add_argument("--methods", default="none,mean,patch,navier-stokes,telea,pconv",
                   help="comma-separated; 'none' scores the unfilled image, 'pconv-mc' "
                        "pools the segmentations of several pconv samples")
    e.add_argument("--pconv-samples", type=integer(1, MAX_SAMPLES), default=4,
                   help="pconv fills pooled by 'pconv-mc' (default 4)")
    e.add_argument("--weights", default="default", help="pconv weights: shipped name or file")
    e.add_argument("--mask", choices=("true", "auto"), default="true",
                   help="fill the true hidden ground, or the automated mask (default true)")
    e.add_argument("--segmenter", default="default",
                   help="segmenter name for road IoU and uncertainty, or 'none'")
    e.add_argument("--samples", type=integer(1, MAX_SAMPLES), default=8,
                   help="MC-dropout samples of the segmenter")
    e.add_argument("--seed", type=integer(0, MAX_SEED), default=0,
                   help="seed of the fills and of dropout (0)")
    e.add_argument("--json", default=None, help="also write the rows as JSON here")
    e.add_argument("--figure", default=None, help="write a comparison figure (PNG) of scene 0")
    e.add_argument("--threads", type=integer(1, 1024), default=2,
                   help="CPU threads of the networks (2)")
    e.set_defaults(handler=_evaluate_inpaint)

    m = cli.evaluate.add_parser(
        "mask", help="recall/precision of the automated mask on held-out scenes")
    m.add_argument("--data", required=True,
                   help="held-out synthetic dataset folder (e.g. data/test)")
    m.add_argument("--scenes", type=integer(1), default=100, help="first N scenes (100)")
    m.add_argument("--kernels", default="camera,61,91,121,151",
                   help="comma-separated kernel sides; 'camera' = derived from geometry")
    m.add_argument("--labels", choices=("truth", "segmenter"), default="truth",
                   help="build masks from ground-truth perspective labels or a segmentation")
    m.add_argument("--segmenter", default="default",
                   help="segmenter for --labels segmenter: shipped name or file (default)")
    m.add_argument("--samples", type=integer(1, MAX_SAMPLES), default=8,
                   help="MC-dropout samples of the segmenter (8)")
    m.add_argument("--trees", action="store_true", help="count tree canopy as an occluder")
    m.add_argument("--vehicles", action="store_true", help="count vehicles as occluders")
    m.add_argument("--lean-height", type=number(0, 1e4), default=None, metavar="M",
                   help="height of the buildings' lean band, metres (default "
                        "LEAN_HEIGHT_M; 0: whole buildings, as in the paper)")
    m.add_argument("--hard-labels", action="store_true",
                   help="--labels segmenter: build masks from its labels, not its probabilities")
    m.add_argument("--json", default=None, help="also write the rows as JSON here")
    m.set_defaults(handler=_evaluate_mask)


def iter_scenes(folder: str, limit: int | None = None) -> Iterator[Any]:
    """The first `limit` scenes of a synthetic dataset folder, one at a time.

    Examples
    --------
    >>> next(iter_scenes("/no/such/folder"))  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    skyroute.errors.SkyrouteError: ...
    """

    ds = read_dataset(folder)
    n = len(ds) if limit is None else min(limit, len(ds))
    if n == 0:
        raise SkyrouteError(f"dataset {folder} holds no scenes")
    for i in range(n):
        scene = ds.load(i)
        for field in ("ortho_image", "occluded", "ground_labels"):
            if getattr(scene, field, None) is None:
                raise SkyrouteError(f"dataset {folder} has no {field}: need a synthetic dataset")
        yield scene


def load_scenes(folder: str, limit: int | None = None) -> list[Any]:
    """The first `limit` scenes of a synthetic dataset folder, loaded into memory.

    Examples
    --------
    >>> load_scenes("/no/such/folder")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    skyroute.errors.SkyrouteError: ...
    """
    return list(iter_scenes(folder, limit))


def _command(args: argparse.Namespace, names: list[str]) -> str:
    parts = ["skyroute", "train", "inpaint"]
    for n in names:
        v = getattr(args, n)
        if v is not None:
            parts += [f"--{n.replace('_', '-')}", *map(str, v if isinstance(v, list) else [v])]
    return " ".join(shlex.quote(p) for p in parts)


def _train(args: argparse.Namespace) -> int:
    import torch

    from skyroute.experiments.occlusion import evaluate_inpainters  # lazy: cv2
    from skyroute.occlusion.pconv import build  # lazy: torch
    from skyroute.training import inpainter as tr  # lazy: cv2, torch

    out = check_weights_out(args.out, "--out")  # now, not after the training
    held_out = _check_seeds(args)
    torch.set_num_threads(args.threads)

    net_cfg = {**DEFAULT_CONFIG, "base": None if args.base == "none" else args.base}
    cfg = tr.TrainConfig(mode=args.mode, target=args.target, epochs=args.epochs,
                         batch=args.batch, crop=args.crop, seed=args.seed, lr=args.lr,
                         net=net_cfg, w_seg=args.w_seg if args.critic else 0.0,
                         w_nav=args.w_nav if args.critic else 0.0)
    init = init_card = critic = None
    if args.init:
        init, init_card = load_weights(args.init)
        cfg.net = {**net_cfg, **init_card.get("config", {})}
    if args.critic:
        critic = _critic(args.critic)
    samples, seeds = [], []
    for folder in args.data:  # keep only the views training needs
        for scene in iter_scenes(folder, args.scenes):
            samples.append(tr.paired_sample(scene, target=args.target, holes=args.holes)
                           if args.mode == "paired" else tr.random_sample(scene))
            seeds.append(-1 if scene.seed is None else int(scene.seed))
    command = _command(args, ["data", "out", "mode", "target", "holes", "base", "epochs", "steps",
                              "batch", "crop", "seed", "lr", "init", "critic", "w_seg", "w_nav",
                              "scenes", "time_limit", "val", "val_scenes", "threads"])
    if args.allow_test_seeds:
        command += " --allow-test-seeds"
    card: dict[str, Any] = {
        "model": "pconv-unet inpainter (partial convolutions, Liu et al. 2018), GAN-trained",
        "mode": args.mode,
        "holes": args.holes if args.mode == "paired" else "random",
        "command": command,
        "data": {"folders": args.data, "scenes": len(samples),
                 "seeds": [min(seeds), max(seeds)]},
        "seed": args.seed,
        "allow_test_seeds": bool(args.allow_test_seeds),
        "held_out_scenes": held_out,
        "config": cfg.net,
        "train": {k: v for k, v in vars(cfg).items() if k != "net"},
        "torch": torch.__version__,
    }
    if init_card is not None:
        card["init"] = {k: init_card.get(k) for k in ("command", "sha256", "history", "init")}
    if args.critic:
        card["critic"] = args.critic

    def checkpoint(state: dict, history: dict) -> None:
        save_weights(state, out, {**card, "history": history, "partial": True})

    state, history = tr.train(
        samples, cfg, steps=args.steps, progress=True, checkpoint=checkpoint, init=init,
        critic=critic,
        time_limit_s=None if args.time_limit is None else args.time_limit * 60,
    )
    del history["config"]
    card["history"] = history
    if args.val:
        net = build(cfg.net)
        net.load_state_dict(state)
        val = load_scenes(args.val, args.val_scenes)
        inpainter = Inpainter.from_module(net, threads=args.threads)
        rows = evaluate_inpainters(val, ["pconv"], inpainter=inpainter, mask_source="true",
                                   seed=args.seed)
        card["metrics_val"] = {"scenes": len(val), "folder": args.val, "mask": "true",
                               **{k: rows[0][k] for k in ("l1", "psnr")}}
        print(f"validation ({len(val)} scenes, true hidden ground): "
              f"L1 {rows[0]['l1']:.4f}  PSNR {rows[0]['psnr']:.2f} dB")
    save_weights(state, out, card)
    print(f"wrote {out} ({history['steps_done']} steps, {history['seconds']:.0f} s)")
    return 0


def _check_seeds(args: argparse.Namespace) -> int:
    """Refuse held-out seeds in the training and validation folders (unless
    --allow-test-seeds), before any scene is loaded; returns how many there are."""

    allow = args.allow_test_seeds
    n = 0
    for folder in args.data:
        seeds = (read_dataset(folder).seeds() or [])[:args.scenes]
        n += check_training_seeds(seeds, f"training data {folder}", allow=allow)
    if args.val:
        seeds = (read_dataset(args.val).seeds() or [])[:args.val_scenes]
        n += check_training_seeds(seeds, f"validation data {args.val}", allow=allow)
    return n


def _critic(name: str) -> Any:
    """A frozen segmentation network as a loss: RGB in [0,1] to logits (no dropout)."""
    from skyroute.perception.network import normalize  # lazy: torch

    net = _load_segmenter(name).net.eval()
    for p in net.parameters():
        p.requires_grad_(False)
    return lambda img: net(normalize(img * 255.0), None, 0.0)


def _load_segmenter(name: str, threads: int | None = None) -> Any:
    if name == "none":
        return None
    return load_segmenter(name, threads=threads)


def _evaluate_inpaint(args: argparse.Namespace) -> int:
    from skyroute.experiments.occlusion import evaluate_inpainters, format_table  # lazy: cv2
    from skyroute.occlusion.api import INPAINTERS  # lazy: cv2

    check_output_files(args, "json", "figure")
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    for m in methods:
        if m not in ("none", "pconv-mc") and m not in INPAINTERS:
            raise SkyrouteError(
                f"unknown method {m!r}; known: none, pconv-mc, {', '.join(INPAINTERS)}")
    uses_net = "pconv" in methods or "pconv-mc" in methods
    inpainter = load_inpainter(args.weights, threads=args.threads) if uses_net else None
    segmenter = _load_segmenter(args.segmenter, args.threads)
    scenes = load_scenes(args.data, args.scenes)
    rows = evaluate_inpainters(scenes, methods, inpainter=inpainter, segmenter=segmenter,
                               mask_source=args.mask, seg_samples=args.samples,
                               pconv_samples=args.pconv_samples, seed=args.seed, progress=True)
    print(f"{len(scenes)} scenes of {args.data}, mask: {args.mask}, "
          f"segmenter: {args.segmenter} ({args.samples} samples)")
    print(format_table(rows, ["method", "l1", "psnr", "road_iou", "road_iou_image", "u_in",
                              "u_out", "s_per_image"]))
    if args.json:
        write_text(args.json, to_json({"args": {k: v if isinstance(v, int | float | str | None)
                                                else str(v) for k, v in vars(args).items()
                                                if k != "handler"}, "rows": rows},
                                      indent=2) + "\n")
    if args.figure:
        from skyroute.experiments.occlusion import inpaint_panels  # lazy: cv2

        panels, labels = inpaint_panels(scenes[0], methods, inpainter=inpainter,
                                        segmenter=segmenter, mask_source=args.mask,
                                        seed=args.seed)
        write_bytes(args.figure, inpaint_figure(panels, labels))
        print(f"wrote {args.figure}")
    return 0


def _evaluate_mask(args: argparse.Namespace) -> int:
    from skyroute.experiments.occlusion import evaluate_masks, format_table  # lazy: cv2

    check_output_files(args, "json")
    kernels: list[int | None] = []
    for k in args.kernels.split(","):
        k = k.strip()
        if k == "camera":
            kernels.append(None)
        else:
            try:
                kernels.append(int(k))
            except ValueError:
                raise SkyrouteError(f"kernel {k!r} is neither an integer nor 'camera'") from None
            if not 1 <= kernels[-1] <= MAX_KERNEL:
                raise SkyrouteError(f"kernel {k} must be in 1..{MAX_KERNEL} pixels")
    scenes = load_scenes(args.data, args.scenes)
    label_maps = None
    if args.labels == "segmenter":
        seg = _load_segmenter(args.segmenter)
        if seg is None:
            raise SkyrouteError("--labels segmenter needs a segmenter")
        preds = (seg.predict(s.image, samples=args.samples, seed=i) for i, s in enumerate(scenes))
        label_maps = [p.labels if args.hard_labels else p.mean_probs for p in preds]
    from skyroute.occlusion.masks import LEAN_HEIGHT_M, kernel_from_camera  # lazy: cv2

    lean = LEAN_HEIGHT_M if args.lean_height is None else args.lean_height
    if lean < 0:
        raise SkyrouteError(f"--lean-height must be >= 0 metres, got {lean}")
    rows = evaluate_masks(scenes, kernels, label_maps=label_maps, trees=args.trees,
                          vehicles=args.vehicles, lean_height_m=lean)

    sides = sorted({kernel_from_camera(s.camera) for s in scenes})
    source = args.labels + (" (labels)" if args.hard_labels else
                            " (probabilities)" if args.labels == "segmenter" else "")
    print(f"{len(scenes)} scenes of {args.data}, labels: {source}, trees: {args.trees}, "
          f"vehicles: {args.vehicles}, lean band: {lean:g} m; "
          f"camera-derived kernel sides: {', '.join(map(str, sides))}")
    print(format_table(rows, ["mask", "recall", "precision", "masked_frac"]))
    if args.json:
        write_text(args.json, to_json({"rows": rows}, indent=2) + "\n")
    return 0
