"""CLI: plain `skyroute evaluate --scenes N --seed S --out DIR [--quick]`: the paper's
experiments over held-out scenes, written as a report folder (all files or none)."""

from __future__ import annotations

import argparse
import shlex
import sys
from typing import Any

from skyroute.cli.options import integer, set_compute_threads
from skyroute.datasets.seeds import split_of
from skyroute.errors import SkyrouteError
from skyroute.experiments import perceptions as ex
from skyroute.experiments.common import load_experiment_models
from skyroute.experiments.planning import LAMBDAS
from skyroute.experiments.report import build_report
from skyroute.io.images import encode_png
from skyroute.io.outdir import staged_dir
from skyroute.io.routes import to_json
from skyroute.limits import MAX_SAMPLES, MAX_SEED, MAX_SIDE
from skyroute.perception.load import segmenter_file
from skyroute.pipeline import DEFAULT_LAMBDA, DEFAULT_RISK, load_models
from skyroute.planning import check_lambda

DEFAULT_SEED = 200_000
QUICK_SCENES = 2


def register(cli: Any) -> None:
    """Add the options of plain `skyroute evaluate` (`evaluate PART` belongs to others)."""
    p = cli.evaluate_parser
    p.description = ("Without PART: run the paper's experiments (masking, inpainting, "
                     "planning) on held-out test scenes and write a report to --out.")
    p.add_argument("--scenes", type=integer(1, 100_000), default=20,
                   help="number of test scenes (default 20)")
    p.add_argument("--seed", type=integer(0, MAX_SEED), default=DEFAULT_SEED,
                   help=f"first test seed (default {DEFAULT_SEED}; held-out range "
                        "200000-299999, or >= 1000000, reserved for outside evaluation)")
    p.add_argument("--out", default=None, help="report folder (created if missing)")
    p.add_argument("--quick", action="store_true",
                   help=f"{QUICK_SCENES} scenes only (a check that everything runs)")
    p.add_argument("--size", type=integer(32, MAX_SIDE), default=512,
                   help="scene side in pixels (default 512)")
    p.add_argument("--samples", type=integer(1, MAX_SAMPLES), default=20,
                   help="MC-dropout samples of the segmentations routes are planned on "
                        "(default 20, as the paper)")
    p.add_argument("--table-samples", type=integer(1, MAX_SAMPLES), default=8,
                   help="MC-dropout samples of the segmentations scored in the masking and "
                        "inpainting tables (default 8)")
    p.add_argument("--lams", default=None,
                   help="comma-separated λ values (default the paper's 0,1,2,5,10,20,50 "
                        "and 100,1000,10000)")
    p.add_argument("--plan-trees", action=argparse.BooleanOptionalAction, default=True,
                   help="also plan on the image inpainted with the tree-canopy mask "
                        "(default: yes)")
    p.add_argument("--threads", type=integer(1, 1024), default=2,
                   help="CPU threads (default 2)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(handler=evaluate_command)

    q = cli.evaluate.add_parser(
        "perception", help="which perception routes best: raw, inpaint, amodal, oracle",
        description="Plan the same routes on every perception of each scene (raw, inpaint "
                    "with each fill, amodal, and the oracle: the true ground labels) over a "
                    "sweep of risk measures and parameters; score regret with bootstrap "
                    "intervals over scenes and paired Wilcoxon tests against raw, and the "
                    "ground under the occluders (IoU, ECE, AUROC of U). Validation seeds "
                    "(100000-199999) are for choosing defaults, test seeds for final numbers.")
    q.add_argument("--seed", type=int, required=True, help="first scene seed")
    q.add_argument("--scenes", type=int, default=20, help="number of scenes (default 20)")
    q.add_argument("--points", type=int, default=5,
                   help="route end points per scene; every ordered pair is planned (5)")
    q.add_argument("--samples", type=int, default=20, help="MC-dropout samples (20)")
    q.add_argument("--fills", default=None,
                   help="inpainters compared in the inpaint mode (default pconv,navier-stokes)")
    q.add_argument("--out", required=True, help="folder for perceptions.json, .md and .png")
    q.add_argument("--segmenter", default="default", metavar="NAME|FILE",
                   help="segmentation network: a shipped name or a .safetensors checkpoint "
                        "(default: the shipped one)")
    q.add_argument("--amodal", default="amodal", metavar="NAME|FILE",
                   help="amodal network, likewise (compare a checkpoint on validation seeds "
                        "before shipping it)")
    q.add_argument("--threads", type=int, default=2, help="CPU threads (default 2)")
    q.add_argument("--quiet", action="store_true", help="no progress bar")
    q.set_defaults(handler=perception_command)



def perception_command(args: argparse.Namespace) -> int:
    """Handler of `skyroute evaluate perception`."""

    for name, value, low in (("scenes", args.scenes, 1), ("points", args.points, 2),
                             ("samples", args.samples, 1), ("threads", args.threads, 1)):
        if value < low:
            raise SkyrouteError(f"--{name} must be >= {low}, got {value}")
    if args.seed < 0:
        raise SkyrouteError(f"--seed must be >= 0, got {args.seed}")
    splits = {split_of(s) for s in (args.seed, args.seed + args.scenes - 1)}
    if "train" in splits or "unassigned" in splits:
        raise SkyrouteError("evaluate perception runs on validation (100000-199999), test "
                            "(200000-299999) or outside (>= 1000000) seeds, not training ones")
    from skyroute.occlusion import INPAINTERS  # lazy: cv2

    fills = (ex.FILLS if args.fills is None
             else tuple(f.strip() for f in args.fills.split(",") if f.strip()))
    bad = [f for f in fills if f not in INPAINTERS]
    if bad:
        raise SkyrouteError(f"--fills: unknown inpainter {bad[0]!r}; known: "
                            f"{', '.join(INPAINTERS)}")

    for flag, name in (("--segmenter", args.segmenter), ("--amodal", args.amodal)):
        if not segmenter_file(name).is_file():
            raise SkyrouteError(f"{flag}: no network {name!r} (a shipped name or a "
                                ".safetensors file)")

    with staged_dir(args.out) as out:
        set_compute_threads(args.threads)
        config = ex.PerceptionConfig(samples=args.samples, points=args.points, fills=fills)
        models = load_models("pconv", amodal=True, segmenter_name=args.segmenter,
                             amodal_name=args.amodal, threads=args.threads)
        seeds = range(args.seed, args.seed + args.scenes)
        result = ex.run(seeds, models, config, progress=not args.quiet)
        command = "skyroute evaluate perception " + " ".join(
            shlex.quote(a) for a in sys.argv[3:]) if sys.argv[1:3] == \
            ["evaluate", "perception"] else ""
        md = ex.markdown_report(result, risk=DEFAULT_RISK, lam=DEFAULT_LAMBDA,
                                command=command)
        scene, perceptions = result["first_scene"]
        fig = ex.routes_figure(scene, perceptions, config, lam=DEFAULT_LAMBDA,
                               risk=DEFAULT_RISK)
        doc = {k: v for k, v in result.items() if k not in ("rows", "first_scene")}
        out.write_bytes("perceptions.json", (to_json(doc, indent=2) + "\n").encode())
        out.write_bytes("routes.json", (to_json(result["rows"]) + "\n").encode())
        out.write_bytes("perceptions.md", md.encode())
        out.write_bytes("perceptions.png", encode_png(fig))
    if not args.quiet:
        print(md)
    return 0


def _lams(text: str | None) -> tuple[float, ...]:
    if text is None:
        return LAMBDAS
    vals = [check_lambda(v.strip()) for v in text.split(",") if v.strip()]
    if not vals:
        raise SkyrouteError("--lams needs at least one value")
    return tuple(sorted(set(vals)))


def evaluate_command(args: argparse.Namespace, *, models: Any = None) -> int:
    """Handler of plain `skyroute evaluate`; `models` replaces the shipped networks
    (tests)."""
    if args.out is None:
        raise SkyrouteError("give --out DIR to run the experiments, or a PART "
                            "(see skyroute evaluate --help)")
    n = QUICK_SCENES if args.quick else args.scenes
    from skyroute.experiments.run import Config, check_seeds  # lazy: cv2

    seeds = check_seeds(range(args.seed, args.seed + n))
    config = Config(size=args.size, samples=args.samples, table_samples=args.table_samples,
                    lams=_lams(args.lams), plan_trees=args.plan_trees)

    with staged_dir(args.out) as out:  # a bad folder fails before any network runs
        from skyroute.experiments.run import run_evaluation  # lazy: cv2

        set_compute_threads(args.threads)
        models = models or load_experiment_models(threads=args.threads)
        ev = run_evaluation(seeds, models, config, progress=not args.quiet)
        command = "skyroute evaluate " + " ".join(
            shlex.quote(a) for a in _argv(args, n))
        files = build_report(ev, command=command)
        out.write_all(files)
    if not args.quiet:
        print(f"wrote {len(files)} files to {args.out} ({ev.seconds:.0f} s, "
              f"seeds {seeds[0]}-{seeds[-1]})")
    return 0


def _argv(args: argparse.Namespace, n: int) -> list[str]:
    parts = ["--scenes", str(n), "--seed", str(args.seed), "--out", str(args.out),
             "--size", str(args.size), "--samples", str(args.samples),
             "--table-samples", str(args.table_samples)]
    if args.lams:
        parts += ["--lams", args.lams]
    if not args.plan_trees:
        parts.append("--no-plan-trees")
    return parts
