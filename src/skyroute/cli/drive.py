"""CLI: `skyroute evaluate drive`: routes judged by what a robot that sees and replans
drives (`skyroute.experiments.drive_eval`), written as a report folder (all files or none)."""

from __future__ import annotations

import argparse
import shlex
import sys
from typing import Any

from skyroute.cli.options import integer, number, set_compute_threads
from skyroute.datasets.seeds import split_of
from skyroute.errors import SkyrouteError
from skyroute.experiments import drive_eval as ex
from skyroute.experiments.drive import radius_px
from skyroute.io.images import encode_png
from skyroute.io.outdir import staged_dir
from skyroute.io.routes import to_json
from skyroute.limits import MAX_SAMPLES, MAX_SEED
from skyroute.pipeline import DEFAULT_LAMBDA, DEFAULT_RISK, load_models


def register(cli: Any) -> None:
    """Add `skyroute evaluate drive`."""
    q = cli.evaluate.add_parser(
        "drive", help="drive the routes: the robot sees the ground nearby and replans",
        description="Drive every ordered pair of five road points per scene as a robot "
                    "would: it follows its plan, sees the true ground within the sensor "
                    "radius, and replans when its route crosses a cell it now knows better. "
                    "Per perception (raw, inpaint, amodal, auto) and risk setting (λ 0, 10, "
                    "1000, 10000 and CVaR): executed and planned regret with bootstrap "
                    "intervals over scenes and paired Wilcoxon tests, replans, distance "
                    "driven back, time per replan. Validation seeds (100000-199999) are for "
                    "choosing, test seeds (200000-299999) for final numbers.")
    q.add_argument("--seed", type=integer(0, MAX_SEED), required=True,
                   help="first scene seed (validation, test or >= 1000000)")
    q.add_argument("--scenes", type=integer(1, 100_000), default=10,
                   help="number of scenes (default 10)")
    q.add_argument("--out", required=True, help="folder for drive.json, drive.md and figures")
    q.add_argument("--sensor-radius", type=number(0.0, 1000.0, above=True), default=10.0,
                   metavar="M", help="sensor radius in metres (default 10)")
    q.add_argument("--points", type=integer(2, 50), default=5,
                   help="route end points per scene; every ordered pair is driven (5)")
    q.add_argument("--size", type=integer(32, 4096), default=512,
                   help="scene side in pixels (default 512, at 0.25 m/px)")
    q.add_argument("--samples", type=integer(1, MAX_SAMPLES), default=20,
                   help="MC-dropout samples (default 20)")
    q.add_argument("--threads", type=integer(1, 1024), default=2,
                   help="CPU threads (default 2)")
    q.add_argument("--quiet", action="store_true", help="no progress bar")
    q.set_defaults(handler=drive_command)


def check_drive_seeds(first: int, count: int) -> range:
    """Validation, test or outside seeds; never training ones (the networks learnt them)."""

    if first + count - 1 > MAX_SEED:
        raise SkyrouteError(f"--seed {first} + --scenes {count} goes past {MAX_SEED}")
    splits = {split_of(s) for s in (first, first + count - 1)}
    if len(splits) != 1 or splits & {"train", "unassigned"}:
        raise SkyrouteError("evaluate drive runs on validation (100000-199999), test "
                            "(200000-299999) or outside (>= 1000000) seeds, all of one "
                            f"split; got {first}-{first + count - 1}")
    return range(first, first + count)


def drive_command(args: argparse.Namespace, *, models: Any = None) -> int:
    """Handler of `skyroute evaluate drive`; `models` replaces the shipped networks
    (tests)."""

    seeds = check_drive_seeds(args.seed, args.scenes)
    radius_px(args.sensor_radius, 0.25)  # a radius the robot cannot use fails first

    with staged_dir(args.out) as out:  # a bad folder fails before any network runs
        set_compute_threads(args.threads)
        config = ex.DriveConfig(samples=args.samples, sensor_radius_m=args.sensor_radius,
                                points=args.points, size=args.size)
        models = models or load_models("pconv", amodal=True, threads=args.threads)
        keep = [("auto", DEFAULT_RISK, DEFAULT_LAMBDA), ("raw", DEFAULT_RISK, DEFAULT_LAMBDA)]
        result = ex.run(seeds, models, config, progress=not args.quiet, keep=keep)
        command = "skyroute " + " ".join(shlex.quote(a) for a in sys.argv[1:]) \
            if sys.argv[1:3] == ["evaluate", "drive"] else ""
        md = ex.markdown_report(result, command=command)
        doc = {"seeds": result["seeds"], "config": result["config"],
               "seconds": result["seconds"], "summary": result["summary"],
               "risk_effect": result["risk_effect"],
               "routes": ex.route_records(result["rows"])}
        out.write_bytes("drive.json", (to_json(doc, indent=1) + "\n").encode())
        out.write_bytes("drive.md", md.encode())
        for seed, image, points, kept in result["figures"]:
            out.write_bytes(f"drive-{seed}.png", encode_png(
                ex.scene_figure(result["rows"], seed, image, points, kept)))
    if not args.quiet:
        print(md)
    return 0
