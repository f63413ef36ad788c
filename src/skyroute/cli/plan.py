"""`skyroute plan`: one drone photo to route files."""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import time
from dataclasses import dataclass
from typing import Any

from skyroute.cli.options import (
    add_perception_options,
    check_plan_memory,
    image_read_once,
    metres_per_pixel,
    note,
    parse_perception_options,
    parse_point,
    progress_printer,
    read_photo,
    sha256_of_file,
    warm_planner_in_background,
)
from skyroute.errors import SkyrouteError
from skyroute.parsing import map_cell, parse_number


def register(cli) -> None:
    """Add `plan` to the `skyroute` command."""
    from skyroute.pipeline import DEFAULT_LAMBDA

    p = cli.sub.add_parser(
        "plan", help="plan a risk-aware route on a drone photo",
        description="Plan a risk-aware UGV route on one drone photo: label the ground "
                    "under trees, leaning walls and cars with MC dropout (or mask, inpaint "
                    "and segment, as the paper), plan under the expected class cost + "
                    "lambda*U (or Eq. 1, or CVaR). "
                    "Writes route.png, panels.png, route.geojson, route.csv, costmap.pgm + "
                    "costmap.yaml (ROS map_server / nav2) and summary.json into --out.")
    p.add_argument("image", metavar="IMAGE", help="RGB image (PNG, JPEG, …) or GeoTIFF")
    p.add_argument("--start", default=None, metavar="R,C",
                   help="start cell as row,col (or x,y with --coords map); "
                        "`skyroute grid IMAGE` draws both on the photo")
    p.add_argument("--goal", default=None, metavar="R,C",
                   help="goal cell as row,col (or x,y with --coords map)")
    p.add_argument("--start-xy", default=None, metavar="X,Y",
                   help="start as pixel x,y (x = column, y = row, origin top-left, as image "
                        "viewers show it) instead of --start")
    p.add_argument("--goal-xy", default=None, metavar="X,Y",
                   help="goal as pixel x,y instead of --goal")
    p.add_argument("--coords", default="pixel", metavar="pixel|map",
                   help="pixel: --start/--goal are row,col (default); map: x,y in the "
                        "GeoTIFF's map coordinates")
    p.add_argument("--lam", default=None, metavar="L",
                   help=f"risk weight lambda >= 0 (default {DEFAULT_LAMBDA:g})")
    p.add_argument("--risk", default=None, metavar="mean-var|expected|cvar",
                   help="expected: expected class cost + lambda*U (default); mean-var: "
                        "C(label) + lambda*U (the paper's Eq. 1); cvar: CVaR of the sampled "
                        "cost")
    add_perception_options(p)
    p.add_argument("--snap", action="store_true",
                   help="move a start/goal on a lethal or non-navigable cell to the nearest "
                        "navigable one")
    p.add_argument("--out", default="route_out", metavar="DIR", help="output folder (route_out)")
    p.add_argument("--quiet", action="store_true", help="no progress or result lines")
    from skyroute.cli.tiled import add_tiled_options

    add_tiled_options(p)
    p.set_defaults(handler=plan_command)


# --------------------------------------------------------------------------- plan


def plan_command(args: argparse.Namespace) -> int:
    """Handler of `skyroute plan`: check everything cheap, then run, then write all files."""
    with image_read_once(args) as args_:
        return _plan_command(args_)


def _plan_command(args: argparse.Namespace) -> int:
    from skyroute.cli.tiled import plan_tiled_command, tiled_requested

    if tiled_requested(args):  # survey-sized images: windows, tiles on Dask, disk-backed
        return plan_tiled_command(args)
    t0 = time.perf_counter()
    from skyroute.io.frames import MapFrame
    from skyroute.io.outdir import StagedDir

    req = parse_route_request(args)
    lam, risk, opts = req.lam, req.risk, req.opts
    say = progress_printer(args.quiet)

    out = StagedDir(args.out)
    warm = None
    try:
        out.open()  # inside the try: a signal right after it still aborts the staging
        t = time.perf_counter()
        importlib.import_module("skyroute.occlusion")  # cv2; timed here, not in a stage

        t_import = time.perf_counter() - t
        t = time.perf_counter()
        image, frame = read_photo(args.image)
        t_read = time.perf_counter() - t
        h, w = image.shape[:2]
        start, goal = req.endpoints((h, w), frame)
        check_plan_memory((h, w), opts.samples, risk)
        warm = warm_planner_in_background()  # after the cheap checks: errors stay fast
        mpp, mpp_source = metres_per_pixel(opts.resolution, opts.camera, frame, (h, w))
        nadir = opts.nadir(frame)
        if frame is None:
            frame = MapFrame.local(h, mpp)
        from skyroute.pipeline import plan_route

        result = plan_route(image, start, goal, lam=lam, perception=opts.perception,
                            masker=opts.masker(image.shape[:2]), inpainter=opts.inpainter,
                            samples=opts.samples, risk=risk, class_costs=opts.class_costs,
                            seed=opts.seed, camera=opts.camera, kernel=opts.kernel,
                            alpha=opts.alpha, snap=args.snap, progress=say,
                            resolution=None if mpp_source == "assumed" else mpp,
                            nadir=nadir, on_perceived=warn_out_of_domain)
        if say:
            say("writing results")
        t = time.perf_counter()
        from skyroute.io.outputs import route_files
        from skyroute.viz.route import route_pictures

        inputs = {**req.inputs(args, mpp_source), "orthographic": nadir is None}
        timings = {"import_cv2": t_import, "read": t_read, **result.timings}
        files = route_files(result, pictures=route_pictures(result), frame=frame,
                            metres_per_pixel=mpp, inputs=inputs, timings=timings)
        timings["write"] = time.perf_counter() - t
        timings["total_in_process"] = time.perf_counter() - t0
        # summary.json is rebuilt with the final timings (writing is measured too)
        files["summary.json"] = with_timings(files["summary.json"], timings)
        write_all(out, files, args.out)
    except BaseException:
        out.abort()
        raise
    finally:
        if warm is not None:
            warm.join(timeout=5.0)
    if args.quiet:  # the notes are in summary.json too
        return 0
    for line in result.notes:
        note(line)
    if result.ood is not None and result.ood.in_domain is None:
        note("cannot tell whether the photo is like the training data: no out-of-domain "
              "statistics for this segmenter (fit them with `skyroute train ood`)")
    if risk == "cvar" and args.lam is not None:
        note("--lam is not used with --risk cvar (the risk is in the CVaR of the samples)")
    if mpp_source == "assumed":
        note(f"resolution unknown: assumed {mpp} m per pixel (give --resolution or --camera)")
    p = result.path
    from skyroute.pipeline import cell_text

    print(f"route: cost {p.cost:.2f}, length {p.length * mpp:.1f} m ({p.length:.0f} px), "
          f"{len(p.cells)} waypoints from {cell_text(result.start)} to "
          f"{cell_text(result.goal)}; wrote {len(files)} files to {args.out}")
    return 0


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
        from skyroute.planning import check_cell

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
    from skyroute.pipeline import DEFAULT_LAMBDA, DEFAULT_RISK
    from skyroute.planning import RISKS, check_lambda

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

