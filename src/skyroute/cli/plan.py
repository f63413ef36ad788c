"""`skyroute plan`: one drone photo to route files."""

from __future__ import annotations

import argparse
import importlib
import time

from skyroute.cli.options import (
    add_perception_options,
    check_plan_memory,
    image_read_once,
    metres_per_pixel,
    note,
    progress_printer,
    read_photo,
    warm_planner_in_background,
)
from skyroute.cli.route import parse_route_request, warn_out_of_domain, with_timings, write_all
from skyroute.cli.tiled import add_tiled_options, plan_tiled_command, tiled_requested
from skyroute.io.frames import MapFrame
from skyroute.io.outdir import StagedDir
from skyroute.io.outputs import route_files
from skyroute.pipeline import DEFAULT_LAMBDA, cell_text, plan_route
from skyroute.viz.route import route_pictures


def register(cli) -> None:
    """Add `plan` to the `skyroute` command."""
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
    add_tiled_options(p)
    p.set_defaults(handler=plan_command)


# --------------------------------------------------------------------------- plan


def plan_command(args: argparse.Namespace) -> int:
    """Handler of `skyroute plan`: check everything cheap, then run, then write all files."""
    with image_read_once(args) as args_:
        return _plan_command(args_)


def _plan_command(args: argparse.Namespace) -> int:
    if tiled_requested(args):  # survey-sized images: windows, tiles on Dask, disk-backed
        return plan_tiled_command(args)
    t0 = time.perf_counter()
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
    print(f"route: cost {p.cost:.2f}, length {p.length * mpp:.1f} m ({p.length:.0f} px), "
          f"{len(p.cells)} waypoints from {cell_text(result.start)} to "
          f"{cell_text(result.goal)}; wrote {len(files)} files to {args.out}")
    return 0
