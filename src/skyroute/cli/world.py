"""CLI: `skyroute dataset make` and `skyroute render`."""

from __future__ import annotations

import argparse
from pathlib import Path

from skyroute.cli.options import integer, number
from skyroute.errors import SkyrouteError
from skyroute.io.atomic import write_bytes
from skyroute.io.files import make_folder
from skyroute.limits import MAX_SEED, MAX_SIDE, MIN_SIDE
from skyroute.viz.scene import render_figure
from skyroute.world.dataset import make_dataset
from skyroute.world.style import STYLE_NAMES

#: Scenes per `dataset make` (the size of the training split), and the highest camera (an
#: aircraft's ceiling: higher, the city is a few pixels).
MAX_COUNT = 100_000
MAX_ALTITUDE_M = 20_000.0


def register(cli) -> None:
    """Add the world's subcommands to the `skyroute` command (see skyroute.cli)."""
    ds = cli.sub.add_parser("dataset", help="synthetic datasets (PNG + JSON)")
    ds_sub = ds.add_subparsers(dest="dataset_command", metavar="ACTION")
    ds.set_defaults(handler=lambda args: _help(ds))
    mk = ds_sub.add_parser("make", help="render scenes of seeds S..S+N-1 into a folder")
    mk.add_argument("--out", required=True, help="dataset folder to write")
    mk.add_argument("--count", type=integer(1, MAX_COUNT), required=True, help="number of scenes N")
    mk.add_argument("--seed", type=integer(0, MAX_SEED), required=True,
                    help="first seed S (train 0-99999, validation 100000-199999, test "
                         "200000-299999)")
    mk.add_argument("--size", type=integer(MIN_SIDE, MAX_SIDE), default=512,
                    help="image side in pixels (512)")
    mk.add_argument("--altitude", type=number(0, MAX_ALTITUDE_M, above=True), default=None,
                    help="camera altitude, m (100)")
    mk.add_argument("--style", choices=STYLE_NAMES, default="classic",
                    help="city style: classic (the original city, default), random (each "
                         "scene draws a region and its materials, light and camera from "
                         "its seed), or one region: temperate, arid, dense")
    mk.add_argument("--quiet", action="store_true", help="no progress bar")
    mk.set_defaults(handler=_dataset_make)

    rd = cli.sub.add_parser("render", help="figure of one scene: every view side by side")
    rd.add_argument("--seed", type=integer(0, MAX_SEED), required=True,
                    help="scene seed (train 0-99999, validation 100000-199999, test "
                         "200000-299999)")
    rd.add_argument("--out", required=True,
                    help="PNG file to write: the 5-panel figure, not a photo to plan on "
                         "(examples/make_examples.py writes those)")
    rd.add_argument("--size", type=integer(MIN_SIDE, MAX_SIDE), default=512,
                    help="image side in pixels (512)")
    rd.add_argument("--altitude", type=number(0, MAX_ALTITUDE_M, above=True), default=None,
                    help="camera altitude, m (100)")
    rd.add_argument("--style", choices=STYLE_NAMES, default="classic",
                    help="city style, as for 'dataset make' (classic)")
    rd.set_defaults(handler=_render)


def _help(parser: argparse.ArgumentParser) -> int:
    raise SkyrouteError(f"{parser.prog} needs an ACTION: make; see '{parser.prog} --help'")


def _opts(args) -> dict:
    return {} if args.altitude is None else {"altitude_m": args.altitude}


def _dataset_make(args) -> int:
    if args.seed + args.count - 1 > MAX_SEED:
        raise SkyrouteError(f"--seed + --count - 1 must be <= {MAX_SEED}")
    make_dataset(args.out, range(args.seed, args.seed + args.count), size=args.size,
                 progress=not args.quiet, style=args.style, **_opts(args))
    print(f"wrote {args.count} {args.style} scenes to {args.out}")
    return 0


def _render(args) -> int:
    from skyroute.world.scene import make_scene  # lazy: cv2, numba

    out = Path(args.out)
    if out.suffix.lower() != ".png":
        raise SkyrouteError(f"--out must be a .png file, got {out}")
    if out.is_dir():
        raise SkyrouteError(f"--out is a folder, not a .png file: {out}")
    scene = make_scene(args.seed, args.size, style=args.style, **_opts(args))
    make_folder(out.parent, "folder of --out")
    write_bytes(out, render_figure(scene))
    print(f"wrote {out}")
    return 0
