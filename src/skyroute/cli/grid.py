"""`skyroute grid IMAGE --out FILE.png`: the photo with a labelled coordinate grid, so that a
person can read off a start and a goal for `skyroute plan` (in row,col or x,y)."""

from __future__ import annotations

import argparse
from pathlib import Path

from skyroute.errors import SkyrouteError
from skyroute.io.images import read_image, write_png
from skyroute.parsing import parse_number
from skyroute.viz.pictures import coordinate_grid


def register(cli) -> None:
    """Add `grid` to the `skyroute` command."""
    g = cli.sub.add_parser(
        "grid", help="draw a labelled coordinate grid on a photo (to pick start and goal)",
        description="Write the photo with grid lines and tick labels: x (= column) along the "
                    "top and bottom, y (= row) along the sides, origin top-left. Give the "
                    "points to `skyroute plan` as --start ROW,COL or --start-xy X,Y.")
    g.add_argument("image", metavar="IMAGE", help="RGB image (PNG, JPEG, …)")
    g.add_argument("--out", required=True, metavar="FILE.png", help="PNG file to write")
    g.add_argument("--step", default=None, metavar="PX",
                   help="grid spacing in pixels (default: about 8 lines across)")
    g.set_defaults(handler=grid_command)


def grid_command(args: argparse.Namespace) -> int:
    out = Path(args.out)
    if out.suffix.lower() != ".png":
        raise SkyrouteError(f"--out must be a .png file, got {out}")
    if out.is_dir():
        raise SkyrouteError(f"--out is a folder, not a file: {out}")
    step = parse_number(args.step, "--step", integer=True, minimum=5)
    image = read_image(args.image)
    try:
        write_png(out, coordinate_grid(image, step))  # missing folders are made
    except OSError as e:
        raise SkyrouteError(f"cannot write {out}: {e.strerror or e}") from None
    h, w = image.shape[:2]
    print(f"wrote {out}: {w}x{h} photo, x (column) 0..{w - 1}, y (row) 0..{h - 1}")
    return 0
