"""`skyroute demo`: a synthetic city, planned and scored against its ground truth, as an
HTML report (the experiment is `skyroute.experiments.demo`)."""

from __future__ import annotations

import argparse
import random
import sys
from pathlib import Path

from skyroute.cli.options import check_inpainter
from skyroute.datasets.seeds import TEST
from skyroute.errors import SkyrouteError
from skyroute.experiments.demo import DEMO_LAMS, run_demo
from skyroute.io.outdir import staged_dir
from skyroute.limits import MAX_SAMPLES, MAX_SEED
from skyroute.parsing import parse_number
from skyroute.planning import check_lambda


def register(cli) -> None:
    """Add `demo` to the `skyroute` command."""
    d = cli.sub.add_parser(
        "demo", help="plan on a fresh synthetic city and write an HTML report",
        description="Render a synthetic city from the held-out test seeds, plan between "
                    "several points on the amodal, inpainted and raw perceptions for a few "
                    "lambda, and score "
                    "every route against the exact ground truth (true cost, regret, "
                    "surprise) in an HTML report.")
    d.add_argument("--out", default="demo_out", metavar="DIR", help="output folder (demo_out)")
    d.add_argument("--seed", default=None, metavar="S",
                   help="scene seed (default: a random one from the test range 200000-299999)")
    d.add_argument("--size", default="512", metavar="N", help="image side in pixels (512)")
    d.add_argument("--points", default="5", metavar="N", help="route end points (5)")
    d.add_argument("--lams", default=None, metavar="L1,L2,…",
                   help="lambda values (default 0,100,1000,10000,100000)")
    d.add_argument("--samples", default="20", metavar="N", help="MC-dropout samples (20)")
    d.add_argument("--inpaint", default="pconv", metavar="METHOD",
                   help="inpainter compared with the raw image (pconv)")
    d.add_argument("--quiet", action="store_true", help="no progress lines")
    d.set_defaults(handler=demo_command)


def demo_command(args: argparse.Namespace) -> int:
    """Handler of `skyroute demo`: check the options, then run and write the report."""

    if args.seed is None:
        seed = random.SystemRandom().randrange(TEST.start, TEST.stop)
    else:
        seed = parse_number(args.seed, "--seed", integer=True, minimum=0, maximum=MAX_SEED)
    size = parse_number(args.size, "--size", integer=True, minimum=64, maximum=2048)
    points = parse_number(args.points, "--points", integer=True, minimum=2, maximum=12)
    samples = parse_number(args.samples, "--samples", integer=True, minimum=1,
                           maximum=MAX_SAMPLES)
    check_inpainter(args.inpaint)
    if args.inpaint == "none":
        raise SkyrouteError("--inpaint none: the demo compares inpainting with the raw image")
    if args.lams is None:
        lams = list(DEMO_LAMS)
    else:
        lams = [check_lambda(parse_number(v, "--lams")) for v in args.lams.split(",")]
        if not lams:
            raise SkyrouteError("--lams needs at least one value")
    say = (lambda _m: None) if args.quiet else \
        (lambda m: print(f"skyroute demo: {m}", file=sys.stderr, flush=True))
    with staged_dir(args.out) as out:
        report = run_demo(seed=seed, size=size, points=points, lams=lams, samples=samples,
                          inpainter=args.inpaint, progress=say)
        out.write_all(report)
    if not args.quiet:
        print(f"demo report: {Path(args.out) / 'index.html'}")
    return 0

