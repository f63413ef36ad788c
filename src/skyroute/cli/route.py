"""What both paths of `skyroute plan` (in memory and tiled) share, and `view` too: the
request checked before any file is read, the out-of-domain warning, and writing the
result files."""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass
from typing import Any

from skyroute.cli.options import parse_perception_options, parse_point, sha256_of_file
from skyroute.errors import SkyrouteError
from skyroute.parsing import map_cell, parse_number
from skyroute.pipeline import DEFAULT_LAMBDA, DEFAULT_RISK
from skyroute.planning import RISKS, check_cell, check_lambda


@dataclass(frozen=True)
class RouteRequest:
    """What `plan` was asked for, checked before any file is read: λ, risk, perception
    options and the two end points as given (pixel rows/columns, x/y, or map coordinates).
    The in-memory and the tiled `plan` share it."""

    lam: float
    risk: str
    opts: Any
    pixel: bool
    start_in: tuple
    start_xy: tuple | None
    goal_in: tuple
    goal_xy: tuple | None

    def endpoints(self, shape: tuple[int, int], frame) -> tuple[tuple, tuple]:
        """Start and goal cells in an image of `shape` (`frame`: its georeferencing),
        checked to lie inside it (`planning.check_cell`)."""

        h, w = shape
        for name, xy in (("--start-xy", self.start_xy), ("--goal-xy", self.goal_xy)):
            if xy and not (0 <= xy[0] < w and 0 <= xy[1] < h):
                raise SkyrouteError(f"{name} {xy[0]},{xy[1]} is outside the image: "
                                    f"x 0..{w - 1}, y 0..{h - 1}")
        if self.pixel:
            start, goal = self.start_in, self.goal_in
        elif frame is None:
            raise SkyrouteError("--coords map needs a georeferenced GeoTIFF input")
        else:
            start = map_cell(frame, self.start_in, shape, "--start")
            goal = map_cell(frame, self.goal_in, shape, "--goal")
        return check_cell(start, shape, "start"), check_cell(goal, shape, "goal")

    def inputs(self, args: argparse.Namespace, mpp_source: str) -> dict:
        """The `inputs` record of summary.json."""
        return {"image": str(getattr(args, "image_given", args.image)),
                "image_sha256": sha256_of_file(args.image),
                "coords": args.coords, "start_given": list(self.start_in),
                "goal_given": list(self.goal_in),
                "start_xy_given": list(self.start_xy) if self.start_xy else None,
                "goal_xy_given": list(self.goal_xy) if self.goal_xy else None,
                **self.opts.summary_inputs(),
                "snap": bool(args.snap), "metres_per_pixel_source": mpp_source}


def parse_route_request(args: argparse.Namespace) -> RouteRequest:
    """Check `plan`'s λ, risk, coordinates, end points and perception options."""

    lam = check_lambda(DEFAULT_LAMBDA if args.lam is None else parse_number(args.lam, "--lam"))
    if args.coords not in ("pixel", "map"):
        raise SkyrouteError(f"--coords must be pixel or map, got {args.coords!r}")
    pixel = args.coords == "pixel"
    start_in, start_xy = parse_point(args.start, args.start_xy, "start", pixel)
    goal_in, goal_xy = parse_point(args.goal, args.goal_xy, "goal", pixel)
    risk = DEFAULT_RISK if args.risk is None else args.risk
    if risk not in RISKS:
        raise SkyrouteError(f"--risk must be one of {', '.join(RISKS)}, got {args.risk!r}")
    return RouteRequest(lam, risk, parse_perception_options(args), pixel, start_in, start_xy,
                        goal_in, goal_xy)


def write_all(out, files: dict[str, bytes], where: str) -> None:
    """Write every file into the staged output folder and commit it (all or none)."""
    try:
        for name, data in files.items():
            out.write_bytes(name, data)
    except OSError as e:
        raise SkyrouteError(f"cannot write results into {where}: {e.strerror or e}") from None
    out.commit()


def warn_out_of_domain(perception) -> None:
    """Print the out-of-domain warning of a perception, if it has one (also with
    --quiet: a route may be wrong where it looks sure). Said as soon as the networks
    have run, before anything after them can fail."""
    ood = getattr(perception, "ood", None)
    warning = ood.warning() if ood is not None else None
    if warning:
        print(f"skyroute: warning: {warning}", file=sys.stderr, flush=True)


def with_timings(summary_bytes: bytes, timings: dict) -> bytes:
    """summary.json with its `timings_s` replaced by `timings` (rounded to 0.1 ms) and the
    time it was written (`written_at_unix`), so that writing is measured too.

    Examples
    --------
    >>> json.loads(with_timings(b'{"timings_s": {}}', {"plan": 0.123456}))["timings_s"]
    {'plan': 0.1235}
    """
    doc = json.loads(summary_bytes)
    doc["timings_s"] = {k: round(float(v), 4) for k, v in timings.items()}
    doc["written_at_unix"] = time.time()  # lets a benchmark see the process's exit time
    return (json.dumps(doc, indent=2) + "\n").encode()

