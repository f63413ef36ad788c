"""CLI: ``skyroute dataset make`` and ``skyroute render``."""

from __future__ import annotations

import argparse
from pathlib import Path

from skyroute.errors import SkyrouteError


def register(cli) -> None:
    """Add the world's subcommands to the ``skyroute`` command (see skyroute.cli)."""
    ds = cli.sub.add_parser("dataset", help="synthetic datasets (PNG + JSON)")
    ds_sub = ds.add_subparsers(dest="dataset_command", metavar="ACTION")
    ds.set_defaults(handler=lambda args: _help(ds))
    mk = ds_sub.add_parser("make", help="render scenes of seeds S..S+N-1 into a folder")
    mk.add_argument("--out", required=True, help="dataset folder to write")
    mk.add_argument("--count", type=int, required=True, help="number of scenes N")
    mk.add_argument("--seed", type=int, required=True,
                    help="first seed S (train 0-99999, validation 100000-199999, test "
                         "200000-299999)")
    mk.add_argument("--size", type=int, default=512, help="image side in pixels (512)")
    mk.add_argument("--altitude", type=float, default=None, help="camera altitude, m (100)")
    mk.add_argument("--quiet", action="store_true", help="no progress bar")
    mk.set_defaults(handler=_dataset_make)

    rd = cli.sub.add_parser("render", help="figure of one scene: every view side by side")
    rd.add_argument("--seed", type=int, required=True,
                    help="scene seed (train 0-99999, validation 100000-199999, test "
                         "200000-299999)")
    rd.add_argument("--out", required=True,
                    help="PNG file to write: the 5-panel figure, not a photo to plan on "
                         "(examples/make_examples.py writes those)")
    rd.add_argument("--size", type=int, default=512, help="image side in pixels (512)")
    rd.add_argument("--altitude", type=float, default=None, help="camera altitude, m (100)")
    rd.set_defaults(handler=_render)


def _help(parser: argparse.ArgumentParser) -> int:
    parser.print_help()
    return 2


def _opts(args) -> dict:
    return {} if args.altitude is None else {"altitude_m": args.altitude}


def _dataset_make(args) -> int:
    from skyroute.world.dataset import make_dataset

    if args.count < 1:
        raise SkyrouteError(f"--count must be >= 1, got {args.count}")
    if args.seed < 0:
        raise SkyrouteError(f"--seed must be >= 0, got {args.seed}")
    if args.size <= 0:
        raise SkyrouteError(f"--size must be > 0, got {args.size}")
    make_dataset(args.out, range(args.seed, args.seed + args.count), size=args.size,
                 progress=not args.quiet, **_opts(args))
    print(f"wrote {args.count} scenes to {args.out}")
    return 0


def _render(args) -> int:
    from skyroute.world.figure import render_figure
    from skyroute.world.scene import make_scene

    out = Path(args.out)
    if out.suffix.lower() != ".png":
        raise SkyrouteError(f"--out must be a .png file, got {out}")
    if not out.parent.exists():
        out.parent.mkdir(parents=True, exist_ok=True)
    scene = make_scene(args.seed, args.size, **_opts(args))
    render_figure(scene, out)
    print(f"wrote {out}")
    return 0
