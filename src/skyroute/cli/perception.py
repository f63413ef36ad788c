"""`skyroute train segment|calibrate|visible-head` and `skyroute evaluate segment` (torch
and the training package are imported inside the handlers, off the start-up path)."""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from dataclasses import replace

import numpy as np
from PIL import Image

from skyroute.cli.options import check_output_files, integer, number, set_compute_threads
from skyroute.datasets.colourmasks import open_colour_dataset
from skyroute.datasets.segmentation import open_folder
from skyroute.errors import SkyrouteError
from skyroute.experiments.segmentation import (
    evaluate_real,
    evaluate_segmenter,
    format_real_report,
    format_report,
)
from skyroute.io.atomic import atomic_path, write_text
from skyroute.io.routes import to_json
from skyroute.io.weights import load_weights, resolve
from skyroute.limits import MAX_SAMPLES, MAX_SEED, MAX_SIDE
from skyroute.perception.lite import DECODER_WIDTHS, LITE0
from skyroute.perception.load import load_segmenter
from skyroute.perception.netconfig import ENCODERS
from skyroute.pipeline import Models, PerceptionPredictor, perception_needs
from skyroute.viz.perception import real_photos_figure, segmentation_figure

DEFAULT_OUT = "src/skyroute/weights/segmenter-default.safetensors"


def register(cli) -> None:
    """Add the perception subcommands to the CLI router (see `skyroute.cli`)."""
    _add_train_segment(cli)
    _add_train_calibrate(cli)
    _add_train_visible_head(cli)
    _add_evaluate_segment(cli)


def _add_train_segment(cli) -> None:
    """`skyroute train segment`: the segmenter and the amodal network."""
    p = cli.train.add_parser(
        "segment",
        help="train the Bayesian segmentation network",
        description="Train the MC-dropout segmenter on a dataset folder (images/, labels/, "
        "classes.json); the best checkpoint by validation mIoU is written to --out with "
        "its model card.",
    )
    p.add_argument("--data", required=True,
                   help="training dataset folder, or several joined by commas")
    p.add_argument("--out", required=True, help="output .safetensors (card written beside)")
    p.add_argument("--val", default=None, help="validation folder (default: 10%% of --data)")
    p.add_argument("--epochs", type=integer(1, 100_000), default=12, help="training epochs (12)")
    p.add_argument("--batch", type=integer(1, 4096), default=8, help="crops per training step (8)")
    p.add_argument("--crop", type=integer(16, MAX_SIDE), default=256,
                   help="training crop side (multiple of 16)")
    p.add_argument("--lr", type=number(0, 10, above=True), default=3e-3,
                   help="peak learning rate (3e-3)")
    p.add_argument("--seed", type=integer(0, MAX_SEED), default=0,
                   help="seed of crops, augmentation, dropout and initial weights (0)")
    p.add_argument("--steps-per-epoch", type=integer(1, 10_000_000), default=None,
                   help="default: one crop per training image")
    p.add_argument("--val-limit", type=integer(1), default=40,
                   help="validate on at most N images")
    p.add_argument("--class-weight-power", type=number(0, 4), default=0.25,
                   help="loss weight per class = frequency^-power (0: plain cross-entropy)")
    p.add_argument("--dropout", type=number(0, 1), default=None,
                   help="MC-dropout rate in [0, 1) (default 0.3)")
    p.add_argument("--context-blocks", type=integer(0, 6), default=None, metavar="N",
                   help="dilated residual blocks widening the context branch's view "
                        "(default 0; with --init, new blocks start as the identity)")
    p.add_argument("--lean-field", action="store_true",
                   help="give the network each pixel's offset from the photo's nadir (two "
                        "more inputs: which way things lean; with --init they start at zero "
                        "weight)")
    p.add_argument("--init", default=None, metavar="FILE",
                   help="start from this .safetensors checkpoint (warm restart)")
    p.add_argument("--precision", choices=("auto", "fp32", "bf16"), default="auto",
                   help="auto: bf16 where the CPU runs it natively, else fp32 (auto)")
    p.add_argument("--time-limit", type=number(0, None, above=True), default=None, metavar="MIN",
                   help="stop after MIN minutes (the best checkpoint so far is kept)")
    p.add_argument("--no-calibrate", action="store_true",
                   help="skip fitting the softmax temperature on validation data")
    p.add_argument("--target", choices=("labels", "ground_labels"), default="labels",
                   help="labels: what the camera sees (the segmenter); ground_labels: the "
                   "ground under everything (the amodal network; synthetic datasets only)")
    p.add_argument("--hidden-weight", type=number(0, 100, above=True), default=1.0,
                   metavar="W", help="loss weight of pixels whose ground is hidden "
                   "(needs occluded/)")
    p.add_argument("--photometric", type=number(0, 2), default=0.0, metavar="S",
                   help="strength of sim-to-real photometric augmentation: hue, gamma, haze, "
                   "blur, noise, JPEG (0: off)")
    p.add_argument("--real", default=None, metavar="DIR[,DIR]",
                   help="also train on these colour-mask datasets of real photos "
                   "(docs/perception.md), e.g. ../shared/realdata/dubai")
    p.add_argument("--mapping", default="dubai", metavar="FILE[,FILE]",
                   help="each real set's colour mapping: a .toml file or a shipped name "
                   "(dubai, hot), one per --real set")
    p.add_argument("--real-groups", default=None, metavar="G,G",
                   help="the real sets' groups (areas) that train, e.g. tile2,tile3,kampala")
    p.add_argument("--real-val-groups", default=None, metavar="G,G",
                   help="the real sets' groups that validate (never the ones that train)")
    p.add_argument("--real-share", type=number(0, 1, above=True), default=0.5, metavar="F",
                   help="share of each batch drawn from the real sets, split evenly "
                   "between them (0.5)")
    p.add_argument("--encoder", choices=ENCODERS, default=None,
                   help="plain (learnt from scratch) or efficientnet-lite0 (ImageNet-"
                   "pretrained, from the train extra's wheel); default: --init's, else plain")
    p.add_argument("--no-pretrained", action="store_true",
                   help="start the efficientnet-lite0 encoder from random weights")
    p.add_argument("--freeze-blocks", type=integer(0, 16), default=0, metavar="N",
                   help="keep the pretrained encoder's stem and first N of its 16 blocks "
                   "fixed (16: all of it; 0: none)")
    p.add_argument("--encoder-lr-scale", type=number(0, 10), default=0.3, metavar="F",
                   help="learning rate of the pretrained encoder, times --lr (0.3)")
    p.add_argument("--real-scale", default="0.6,1.6", metavar="LO,HI",
                   help="random scale range of real crops (0.6,1.6)")
    p.add_argument("--real-gsd", default=None, metavar="LO,HI",
                   help="the real set's metres per pixel, if known (Dubai: about 0.5,1); "
                   "recorded as the range the network works at")
    p.add_argument("--scale", default="0.75,1.33", metavar="LO,HI",
                   help="random scale range of synthetic crops (0.75,1.33; < 1 zooms out)")
    p.add_argument("--allow-test-seeds", action="store_true",
                   help="train even on scenes with held-out seeds (test 200000-299999, "
                        "reserved >= 1000000); recorded in the model card")
    p.add_argument("--threads", type=integer(1, 1024), default=2, help="CPU threads")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(handler=_train)


def _add_train_calibrate(cli) -> None:
    """`skyroute train calibrate`: a trained network's two temperatures."""
    c = cli.train.add_parser(
        "calibrate",
        help="fit a trained network's two temperatures (trunk and context branch)",
        description="Fit one temperature for the trunk's logits and one for the context "
        "branch's by the NLL of the MC-mean probabilities on random pixels of synthetic "
        "validation images (anywhere, or on the hidden ground), and write the calibrated "
        "weights with their card (docs/perception.md). Test seeds are refused.")
    c.add_argument("--weights", required=True, help="shipped name or .safetensors path")
    c.add_argument("--val", required=True, help="validation dataset folder, e.g. data/val")
    c.add_argument("--out", required=True, help="output .safetensors (card written beside)")
    c.add_argument("--target", choices=("labels", "ground_labels"), default=None,
                   help="the labels the network predicts (default: its card's; "
                   "ground_labels: the amodal network)")
    c.add_argument("--pixels", choices=("all", "hidden"), default="all",
                   help="where the NLL is measured: every pixel, or the hidden ground "
                   "(needs --target ground_labels)")
    c.add_argument("--images", type=integer(1, 100_000), default=20,
                   help="validation images used, the first N (20)")
    c.add_argument("--samples", type=integer(1, MAX_SAMPLES), default=8,
                   help="MC-dropout samples (8)")
    c.add_argument("--seed", type=integer(0, MAX_SEED), default=0,
                   help="seed of the pixels and dropout (0)")
    c.add_argument("--real", default=None, metavar="DIR[,DIR]",
                   help="calibrate on these real colour-mask sets' --real-groups too "
                   "(validation groups only)")
    c.add_argument("--mapping", default="dubai", metavar="FILE[,FILE]",
                   help="each real set's colour mapping (dubai, hot or a .toml)")
    c.add_argument("--real-groups", default=None, metavar="G,G",
                   help="the real groups to calibrate on, e.g. tile1,tile5,banepa")
    _weights_writer_options(c)
    c.set_defaults(handler=_calibrate)


def _add_train_visible_head(cli) -> None:
    """`skyroute train visible-head`: an amodal network's second head."""
    v = cli.train.add_parser(
        "visible-head",
        help="give an amodal network a second head: the labels of what the camera sees",
        description="Train a visible head (labels of what the camera sees) on a trained "
        "amodal network's frozen features, choose its checkpoint and fit its two "
        "temperatures on synthetic validation images, and write the network with it "
        "(docs/perception.md). The ground outputs do not change. Test seeds are refused.")
    v.add_argument("--weights", required=True, help="shipped name or .safetensors path "
                   "of an amodal network (target ground_labels)")
    v.add_argument("--data", required=True, help="training dataset folder, e.g. data/train")
    v.add_argument("--val", required=True, help="validation dataset folder, e.g. data/val")
    v.add_argument("--out", required=True, help="output .safetensors (card written beside)")
    v.add_argument("--images", type=integer(1, 100_000), default=200,
                   help="training images whose features are kept (200)")
    v.add_argument("--steps", type=integer(1, 10_000_000), default=3000,
                   help="training steps (3000)")
    v.add_argument("--crop", type=integer(16, 4096), default=256, help="crop side (256)")
    v.add_argument("--batch", type=integer(1, 1024), default=4, help="crops a step (4)")
    v.add_argument("--lr", type=number(1e-6, 1.0), default=3e-3,
                   help="Adam learning rate (3e-3; 0.3 times it from half way)")
    v.add_argument("--val-images", type=integer(1, 100_000), default=20,
                   help="validation images that choose the checkpoint and fit the "
                   "temperatures, the first N (20)")
    v.add_argument("--every", type=integer(1, 10_000_000), default=250,
                   help="validate every N steps (250)")
    v.add_argument("--seed", type=integer(0, MAX_SEED), default=0,
                   help="seed of the images, crops and dropout (0)")
    _weights_writer_options(v)
    v.set_defaults(handler=_visible_head)


def _add_evaluate_segment(cli) -> None:
    """`skyroute evaluate segment`: quality, calibration, uncertainty and speed."""
    e = cli.evaluate.add_parser(
        "segment",
        help="segmentation quality, calibration, uncertainty AUROC and MC speed",
        description="Evaluate a segmenter on a held-out dataset folder: mIoU and per-class "
        "IoU on the perspective labels, ECE of mean_probs, AUROC of uncertainty for finding "
        "misclassified pixels, and time for n=1 vs n MC samples at 512x512.",
    )
    e.add_argument("--data", required=True, help="held-out dataset folder, e.g. data/test")
    e.add_argument("--weights", default="default", help="shipped name or .safetensors path")
    e.add_argument("--samples", type=integer(1, MAX_SAMPLES), default=20,
                   help="MC-dropout samples (20)")
    e.add_argument("--seed", type=integer(0, MAX_SEED), default=0, help="dropout seed (0)")
    e.add_argument("--limit", type=integer(1), default=None, help="at most N images")
    e.add_argument("--no-timing", action="store_true",
                   help="skip timing one pass against n MC samples at 512x512")
    e.add_argument("--json", default=None, metavar="FILE", help="also write the figures here")
    e.add_argument("--write-card", action="store_true",
                   help="store the figures in the weights' model card (key test_metrics)")
    e.add_argument("--figure", default=None, metavar="PNG",
                   help="save image | truth | prediction / errors | U | MI for the first image")
    e.add_argument("--mapping", default=None, metavar="FILE",
                   help="--data is a colour-mask dataset of real photos read with this "
                   "mapping (a .toml file or a shipped name: dubai); IoU in coarse classes")
    e.add_argument("--groups", default=None, metavar="G,G",
                   help="with --mapping: only these groups (areas) of the dataset")
    e.add_argument("--perception", default=None, metavar="MODE",
                   help="with --mapping: measure what `plan --perception MODE` routes on "
                   "(auto, amodal, inpaint, raw) instead of the segmenter alone; --weights "
                   "then names the pipeline's segmenter")
    e.add_argument("--amodal", default="amodal", metavar="NAME|FILE",
                   help="with --perception auto or amodal: the amodal network (amodal)")
    e.add_argument("--threads", type=integer(1, 1024), default=2, help="CPU threads (2)")
    e.add_argument("--quiet", action="store_true", help="no progress bar")
    e.set_defaults(handler=_evaluate)


def _command_line() -> str:
    return "skyroute " + " ".join(shlex.quote(a) for a in sys.argv[1:])


def _pair(text: str, flag: str) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in text.split(","))
    except ValueError:
        raise SkyrouteError(f"{flag} must be two numbers LO,HI, got {text!r}") from None
    if not (0 < lo <= hi < 100):
        raise SkyrouteError(f"{flag} needs 0 < LO <= HI, got {text!r}")
    return lo, hi


def _names(text: str | None) -> list[str] | None:
    if text is None:
        return None
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise SkyrouteError(f"expected comma-separated group names, got {text!r}")
    return names


def _train(args: argparse.Namespace) -> int:
    import torch

    from skyroute.perception.network import NetConfig  # lazy: torch
    from skyroute.training.segmenter import TrainConfig, train_segmenter  # lazy: torch

    torch.set_num_threads(max(1, args.threads))
    real_scale = _pair(args.real_scale, "--real-scale")
    scale = _pair(args.scale, "--scale")
    if args.real_share >= 1:
        raise SkyrouteError("--real-share must be below 1 (the synthetic city trains too)")
    groups = _names(args.real_groups)
    val_groups = _names(args.real_val_groups)
    if (groups or val_groups) and args.real is None:
        raise SkyrouteError("--real-groups and --real-val-groups need --real DIR")
    check_output_files(args, "out")  # now, not after the training
    cfg = TrainConfig(
        epochs=args.epochs, batch=args.batch, crop=args.crop, lr=args.lr, seed=args.seed,
        steps_per_epoch=args.steps_per_epoch, val_limit=args.val_limit,
        class_weight_power=args.class_weight_power, precision=args.precision,
        time_limit_min=args.time_limit, calibrate=not args.no_calibrate,
        target=args.target, hidden_weight=args.hidden_weight, photometric=args.photometric,
        real_share=args.real_share,
        real_scale_min=real_scale[0], real_scale_max=real_scale[1],
        scale_min=scale[0], scale_max=scale[1],
        real_gsd_m=None if args.real_gsd is None else _pair(args.real_gsd, "--real-gsd"),
        pretrained=not args.no_pretrained, freeze_blocks=args.freeze_blocks,
        encoder_lr_scale=args.encoder_lr_scale,
    )
    ncfg = None
    if args.encoder is not None and args.init is not None:
        raise SkyrouteError("--encoder is --init's; give one of them")
    if args.dropout is not None or args.context_blocks is not None or args.lean_field \
            or args.encoder is not None:
        base = NetConfig()
        if args.encoder == LITE0:
            base = NetConfig(encoder=LITE0, widths=DECODER_WIDTHS)
        if args.init is not None:
            base = NetConfig.from_dict(load_weights(args.init)[1].get("config") or {})
        ncfg = replace(base, **{k: v for k, v in (("dropout", args.dropout),
                                                  ("context_blocks", args.context_blocks),
                                                  ("lean_field", args.lean_field or None))
                                if v is not None})
        ncfg = NetConfig.from_dict(ncfg.to_dict() | {"context_blocks": ncfg.context_blocks})
    data = _names(args.data)
    train_segmenter(data if len(data) > 1 else data[0], args.out, val=args.val, config=cfg,
                    net_config=ncfg,
                    init=args.init, command=_command_line(), progress=not args.quiet,
                    allow_test_seeds=args.allow_test_seeds, real=args.real,
                    mapping=args.mapping, real_groups=groups, real_val_groups=val_groups)
    return 0


def _calibrate(args: argparse.Namespace) -> int:
    import torch

    from skyroute.training.calibrate import calibrate_file  # lazy: torch

    torch.set_num_threads(max(1, args.threads))
    check_output_files(args, "out")
    if (args.real is None) != (args.real_groups is None):
        raise SkyrouteError("--real and --real-groups go together")
    r = calibrate_file(args.weights, args.val, args.out, target=args.target,
                       pixels=args.pixels, images=args.images, mc=args.samples,
                       seed=args.seed, half=args.half, command=_command_line(),
                       progress=not args.quiet, real=args.real, mapping=args.mapping,
                       real_groups=_names(args.real_groups))
    where = "the hidden ground" if r["pixels"] == "hidden" else "all the ground"
    if r.get("real"):
        where += " and of real photos (" + ", ".join(
            f"{x['set']}: {x['images']} photos" for x in r["real"]) + ")"
    print(f"temperatures: trunk {r['fine_temperature']}, branch {r['branch_temperature']}; "
          f"NLL on {r['pixels_used']} pixels of {where} in {r['images']} images "
          f"{r['nll_before']} -> {r['nll_after']}; wrote {args.out}")
    if r["at_grid_edge"]:
        print("note: a temperature is at the end of the grid tried (0.3-3): the fit may be "
              "better outside it", file=sys.stderr)
    return 0


def _weights_writer_options(p: argparse.ArgumentParser) -> None:
    """The options of a command that writes a network from another (calibrate, visible-head)."""
    p.add_argument("--half", action="store_true", help="store the floats as float16")
    p.add_argument("--threads", type=integer(1, 1024), default=2, help="CPU threads")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def _visible_head(args: argparse.Namespace) -> int:
    import torch

    from skyroute.training.visible_head import train_visible_head  # lazy: torch

    torch.set_num_threads(max(1, args.threads))
    check_output_files(args, "out")
    r = train_visible_head(args.weights, args.data, args.val, args.out, images=args.images,
                           steps=args.steps, crop=args.crop, batch=args.batch, lr=args.lr,
                           val_images=args.val_images, every=args.every, seed=args.seed,
                           half=args.half, command=_command_line(),
                           progress=not args.quiet)
    print(f"visible head: mIoU {r['val_miou']} on {r['val_images']} validation images "
          f"(step {r['best_step']} of {r['steps']}); temperatures {r['fine_temperature']}, "
          f"{r['branch_temperature']}; wrote {args.out}")
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    set_compute_threads(args.threads)
    if args.write_card and args.mapping is not None:
        raise SkyrouteError("--write-card stores synthetic test figures; not with --mapping")
    check_output_files(args, "json", "figure")
    needs_amodal = False
    if args.perception is not None:
        if args.mapping is None:
            raise SkyrouteError("--perception needs --mapping (real photos); on synthetic "
                                "scenes compare perceptions with `skyroute evaluate perception`")

        needs_amodal = "amodal" in perception_needs(args.perception)  # a bad MODE: now
    if args.amodal != "amodal" and not needs_amodal:
        raise SkyrouteError("--amodal needs --perception auto or amodal")
    seg = load_segmenter(args.weights, threads=args.threads)
    if args.mapping is not None:
        if args.perception is not None:
            amodal = load_segmenter(args.amodal, threads=args.threads) if needs_amodal \
                else None
            seg = PerceptionPredictor(args.perception, Models(segmenter=seg, amodal=amodal))
        return _evaluate_real(args, seg)
    if args.groups is not None:
        raise SkyrouteError("--groups needs --mapping (a colour-mask dataset)")
    result = evaluate_segmenter(seg, args.data, samples=args.samples, seed=args.seed,
                                limit=args.limit, timing=not args.no_timing,
                                progress=not args.quiet)
    result["weights"] = str(args.weights)
    result["command"] = _command_line()
    result["threads"] = args.threads
    result["runtime"] = type(seg.runtime).__name__
    print(format_report(result))
    if args.figure:
        image, labels = open_folder(args.data).load(0)
        pic = segmentation_figure(image, labels,
                                  seg.predict(image, samples=args.samples, seed=args.seed))
        with atomic_path(args.figure) as tmp:  # 256-colour PNG: a third of the bytes
            Image.fromarray(pic).quantize(256, method=Image.Quantize.MEDIANCUT).save(
                tmp, format="PNG", optimize=True)
        print(f"figure written to {args.figure}")
    if args.json:
        write_text(args.json, to_json(result, indent=2) + "\n")
    if args.write_card:
        name = str(args.weights)
        if not name.endswith(".safetensors"):
            name = name if name.startswith("segmenter-") else f"segmenter-{name}"
        _, card_path = resolve(name)
        card = json.loads(card_path.read_text())
        card["test_metrics"] = result
        write_text(card_path, json.dumps(card, indent=2, sort_keys=True) + "\n")
        print(f"figures stored in {card_path}")
    return 0


def _evaluate_real(args: argparse.Namespace, seg) -> int:
    result = evaluate_real(seg, args.data, args.mapping, groups=_names(args.groups),
                           samples=args.samples, seed=args.seed, progress=not args.quiet)
    result.update(weights=str(args.weights), command=_command_line(),
                  threads=args.threads, runtime=type(seg.runtime).__name__,
                  perception=args.perception,
                  amodal=str(args.amodal)
                  if getattr(getattr(seg, "models", None), "amodal", None) else None)
    print(format_real_report(result))
    if args.figure:
        ds = open_colour_dataset(args.data, args.mapping, _names(args.groups))
        picks = np.linspace(0, len(ds) - 1, min(3, len(ds))).round().astype(int)
        loaded = [ds.load(int(i)) for i in picks]
        preds = [seg.predict(a, samples=args.samples, seed=args.seed + j, nadir=None)
                 for j, (a, _) in enumerate(loaded)]  # as evaluate_real scores them
        pic = real_photos_figure([a for a, _ in loaded], [b for _, b in loaded], preds)
        with atomic_path(args.figure) as tmp:
            Image.fromarray(pic).save(tmp, format="PNG", optimize=True)
        print(f"figure written to {args.figure}")
    if args.json:
        write_text(args.json, to_json(result, indent=2) + "\n")
    return 0
