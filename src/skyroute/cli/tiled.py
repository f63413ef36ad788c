"""The tiled path of `skyroute plan`: its options and its handler.

`plan` hands over to `plan_tiled_command` when `tiled_requested` (an image of more than
`AUTO_PIXELS`, or any of --tiled, --workers, --scheduler, --coarse). The hook in `plan` is
two lines (`add_tiled_options`, `tiled_requested`), so it moves with the command.
"""

from __future__ import annotations

import argparse
import functools
import os
import sys
import time

from skyroute.cli.options import metres_per_pixel, progress_printer
from skyroute.cli.route import (
    parse_route_request,
    warn_out_of_domain,
    with_timings,
    write_all,
)
from skyroute.errors import SkyrouteError
from skyroute.io.frames import MapFrame
from skyroute.io.outdir import StagedDir
from skyroute.limits import check_memory
from skyroute.parsing import parse_number
from skyroute.perception.memory import predict_bytes
from skyroute.perception.netconfig import image_centre
from skyroute.perception.tiles import OVERLAP, blend_margin
from skyroute.pipeline import cell_text, route_on
from skyroute.tiled.outputs import COG, tiled_route_files, write_cog
from skyroute.tiled.perceive import TILE, TILED_MODES, dask_client, perceive_tiled
from skyroute.tiled.plan import cost_to_scratch, plan_coarse_to_fine
from skyroute.tiled.source import image_size, spool_image
from skyroute.tiled.store import Scratch

#: Images of more pixels than this take the tiled path by default (the in-memory path
#: needed 6.5 GB at 4096²).
AUTO_PIXELS = 2048 * 2048


def add_tiled_options(p: argparse.ArgumentParser) -> None:
    """The options of the tiled path (survey-sized orthomosaics), added to `plan`."""
    g = p.add_argument_group(
        "large images (tiled, on Dask)",
        f"images over {AUTO_PIXELS} pixels are read by windows, segmented in overlapping "
        "tiles on Dask workers and blended into disk-backed maps in a temporary folder "
        "(TMPDIR); the files are those above plus costmap.tif (Cloud-Optimized GeoTIFF)")
    g.add_argument("--tiled", action="store_true", help="take the tiled path for any size")
    g.add_argument("--workers", default=None, metavar="N",
                   help="local Dask worker processes (default: one per core)")
    g.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run the tiles on an existing Dask distributed cluster, e.g. "
                        "tcp://10.0.0.5:8786 (its workers need skyroute installed)")
    g.add_argument("--tile", default=None, metavar="PX",
                   help="tile side in the network's pixels (512; with a known resolution "
                        "outside the network's range the photo's tiles are cut to become "
                        "this size)")
    g.add_argument("--overlap", default=None, metavar="PX",
                   help="overlap of neighbouring tiles in the network's pixels (192; up to "
                        "64 px at each tile edge are left out of the blend)")
    g.add_argument("--coarse", default=None, metavar="F",
                   help="plan coarse to fine: first on F×F block means, then exactly in a "
                        "corridor around that route (less memory, not optimal; default: "
                        "the exact planner on the full map)")


def tiled_requested(args: argparse.Namespace) -> bool:
    """Whether `plan` should take the tiled path for these arguments."""
    if args.tiled or any(getattr(args, n) is not None
                         for n in ("workers", "scheduler", "tile", "overlap", "coarse")):
        return True
    inpaint = getattr(args, "perception", None) == "inpaint" or (
        getattr(args, "perception", None) is None
        and getattr(args, "inpaint", None) not in (None, "none"))
    if inpaint:  # not tiled (see TILED_MODES): such images stay in memory, up to 4096²
        return False

    try:
        h, w = image_size(args.image)
    except SkyrouteError:  # the in-memory path reports a bad file in its own words
        return False
    return h * w > AUTO_PIXELS


def tiled_bytes(shape: tuple[int, int], samples: int, tile: int, local_workers: int) -> int:
    """Estimated peak memory of the tiled path on this machine: each local worker's
    segmentation of one tile (`predict_bytes` of both networks' larger pass, plus torch and
    the networks, ~0.35 GB measured) and the client's exact search (the mapped float64 cost
    map and the planner's 10 bytes per cell) and costmap.pgm (1 byte per cell)."""
    from skyroute.planning import workspace_bytes_per_cell  # lazy: numba

    h, w = shape
    worker = predict_bytes((tile, tile), samples) + 350 * 2**20
    return int(local_workers * worker + h * w * (8 + workspace_bytes_per_cell() + 1))


def check_tiled_memory(image, samples: int, tile: int, workers: int | None,
                       scheduler: str | None) -> None:
    """Refuse (one line) a tiled job whose estimate exceeds the memory available, before
    any worker starts; remote workers (--scheduler) are not counted."""

    h, w = image_size(image)
    local = 0 if scheduler is not None else (workers or os.cpu_count() or 1)
    check_memory(tiled_bytes((h, w), samples, tile, local),
                 f"segmenting {w}x{h} pixels with {samples} MC samples in tiles of {tile}² "
                 f"on {local} local workers",
                 "use fewer samples (--samples), a smaller --tile or fewer --workers")


def plan_tiled_command(args: argparse.Namespace) -> int:
    """`skyroute plan` on the tiled path: check the options, spool the image, segment its
    tiles on Dask, plan on the full-resolution cost map, write every file or none."""
    t0 = time.perf_counter()

    req = parse_route_request(args)
    lam, risk, opts = req.lam, req.risk, req.opts
    workers, tile, overlap, coarse = tiling_options(args, opts.mode)
    printer = progress_printer(args.quiet)
    show = printer is not None
    say = printer or (lambda _msg: None)
    check_tiled_memory(args.image, opts.samples, tile, workers, args.scheduler)
    out = StagedDir(args.out)
    try:
        out.open()  # inside the try: a signal right after it still aborts the staging
        with Scratch() as scratch:
            t = time.perf_counter()
            spooled = spool_image(args.image, scratch)
            t_read = time.perf_counter() - t
            h, w = spooled.shape
            frame = spooled.frame
            start, goal = req.endpoints((h, w), frame)
            mpp, mpp_source = metres_per_pixel(opts.resolution, opts.camera, frame, (h, w))
            # an orthomosaic (georeferenced, or --orthographic) has no lean; one big photo
            # leans away from its centre, in every tile alike
            nadir = None if opts.nadir(frame) is None else image_centre((h, w))
            if frame is None:
                frame = MapFrame.local(h, mpp)
            say(f"segmenting {w}x{h} pixels in tiles of {tile} on Dask "
                f"({opts.samples} MC samples)")
            t = time.perf_counter()
            with dask_client(workers, args.scheduler) as client:
                nworkers = len(client.scheduler_info().get("workers", {}))
                t_cluster = time.perf_counter() - t
                perception = perceive_tiled(scratch, (h, w), client, mode=opts.mode,
                                            samples=opts.samples, seed=opts.seed, tile=tile,
                                            overlap=overlap, margin=blend_margin(overlap),
                                            show_progress=show, nadir=nadir,
                                            resolution=None if mpp_source == "assumed"
                                            else mpp)
            warn_out_of_domain(perception)  # before the route, which may fail
            result = _route(perception, scratch, start, goal, lam=lam, risk=risk,
                            class_costs=opts.class_costs, alpha=opts.alpha, snap=args.snap,
                            coarse=coarse, say=say)
            say("writing results")
            t = time.perf_counter()

            inputs = {**req.inputs(args, mpp_source), "orthographic": nadir is None,
                      "tiled": {"tile": tile, "overlap": overlap,
                                "margin": blend_margin(overlap), "workers": nworkers,
                                "scheduler": args.scheduler, "reader": spooled.reader,
                                "planner": f"coarse-to-fine x{coarse}" if coarse
                                else "exact"}}
            write_cog(out.path(COG), result.cost, frame, scratch)
            timings = {"read": t_read, "cluster": t_cluster, **result.timings}
            files = tiled_route_files(result, frame=frame, metres_per_pixel=mpp,
                                      inputs=inputs, timings=timings)
            timings["write"] = time.perf_counter() - t
            timings["total_in_process"] = time.perf_counter() - t0
            files["summary.json"] = with_timings(files["summary.json"], timings)
            write_all(out, files, args.out)
            p = result.path
            line = (f"route: cost {p.cost:.2f}, length {p.length * mpp:.1f} m "
                    f"({p.length:.0f} px), {len(p.cells)} waypoints from "
                    f"{cell_text(result.start)} to {cell_text(result.goal)}; wrote "
                    f"{len(files) + 1} files to {args.out}")
            notes = list(result.notes)
    except BaseException:
        out.abort()
        raise
    if not args.quiet:
        for note in notes:
            print(f"skyroute: note: {note}", file=sys.stderr)
        if mpp_source == "assumed":
            print(f"skyroute: note: resolution unknown: assumed {mpp} m per pixel (give "
                  "--resolution or --camera)", file=sys.stderr)
        print(line)
    return 0


def tiling_options(args: argparse.Namespace, mode: str
                   ) -> tuple[int | None, int, int, int | None]:
    """The tiled path's own options, checked: `(workers, tile, overlap, coarse)` (tile and
    overlap at their defaults when not given)."""

    if mode not in TILED_MODES:
        raise SkyrouteError(f"--perception {mode} does not run tiled (its mask and fill "
                            f"look across the image); use {' or '.join(TILED_MODES)}, or "
                            "leave out the tiling options (images up to 4096² stay in memory)")
    workers = parse_number(args.workers, "--workers", integer=True, minimum=1, maximum=1024)
    if workers is not None and args.scheduler is not None:
        raise SkyrouteError("--workers starts a local cluster; --scheduler uses an existing "
                            "one: give one of them")
    if args.scheduler is not None and not str(args.scheduler).strip():
        raise SkyrouteError("--scheduler needs an address, e.g. tcp://127.0.0.1:8786")
    tile = parse_number(args.tile, "--tile", integer=True, minimum=32, maximum=4096) or TILE
    overlap = parse_number(args.overlap, "--overlap", integer=True, minimum=0,
                           maximum=2048)
    overlap = OVERLAP if overlap is None else overlap
    coarse = parse_number(args.coarse, "--coarse", integer=True, minimum=2, maximum=256)
    return workers, tile, overlap, coarse


def _route(perception, scratch, start, goal, *, lam, risk, class_costs, alpha, snap,
           coarse, say):
    """The cost map into `scratch`, then the exact (or coarse-to-fine) route on it."""

    say("building the cost map")
    t = time.perf_counter()
    cost = cost_to_scratch(scratch, lam=lam, risk=risk, class_costs=class_costs,
                           alpha=alpha)
    t_cost = time.perf_counter() - t
    say("planning" + (f" coarse to fine (x{coarse})" if coarse else ""))
    planner = functools.partial(plan_coarse_to_fine, factor=coarse) if coarse else None
    result = route_on(perception, start, goal, lam=lam, risk=risk, class_costs=class_costs,
                      alpha=alpha, snap=snap, cost=cost, planner=planner)
    result.timings["cost"] = t_cost
    return result
