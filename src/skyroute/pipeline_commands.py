"""`skyroute plan` (drone photo to route files) and `skyroute demo` (a synthetic city, planned
and scored against its ground truth, as an HTML report).

Every argument is parsed here, not by argparse types, so that a mistake is one line
(`skyroute: error: …`, exit 2) and is found before any network runs. Heavy modules are
imported inside the handlers.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

from skyroute.errors import SkyrouteError

#: Ground sampling distance assumed when neither --resolution, --camera nor a projected
#: GeoTIFF gives one: skyroute's default drone camera (100 m up, 0.25 m/pixel).
ASSUMED_GSD_M = 0.25


def register(cli) -> None:
    """Add `plan` and `demo` to the `skyroute` command."""
    from skyroute.pipeline import DEFAULT_LAMBDA

    p = cli.sub.add_parser(
        "plan", help="plan a risk-aware route on a drone photo",
        description="Plan a risk-aware UGV route on one drone photo: mask hidden roads, "
                    "inpaint them, segment with MC dropout, plan under C(label) + lambda*U. "
                    "Writes route.png, panels.png, route.geojson, route.csv, costmap.pgm + "
                    "costmap.yaml (ROS map_server / nav2) and summary.json into --out.")
    p.add_argument("image", metavar="IMAGE", help="RGB image (PNG, JPEG, …) or GeoTIFF")
    p.add_argument("--start", required=True, metavar="R,C",
                   help="start cell as row,col (or x,y with --coords map)")
    p.add_argument("--goal", required=True, metavar="R,C",
                   help="goal cell as row,col (or x,y with --coords map)")
    p.add_argument("--coords", default="pixel", metavar="pixel|map",
                   help="pixel: --start/--goal are row,col (default); map: x,y in the "
                        "GeoTIFF's map coordinates")
    p.add_argument("--lam", default=str(DEFAULT_LAMBDA), metavar="L",
                   help=f"risk weight lambda >= 0 (default {DEFAULT_LAMBDA:g})")
    p.add_argument("--inpaint", default="pconv", metavar="METHOD",
                   help="pconv (default), none (plan on the raw image), navier-stokes, telea, "
                        "mean, patch")
    p.add_argument("--mask", default=None, metavar="FILE",
                   help="hand-drawn mask image (non-black = inpaint) instead of the auto mask")
    p.add_argument("--trees", action="store_true", help="auto mask: trees occlude roads too")
    p.add_argument("--kernel", default=None, metavar="PX",
                   help="auto mask dilation kernel in pixels (default from --camera, else 151)")
    p.add_argument("--risk", default="mean-var", metavar="mean-var|cvar",
                   help="mean-var: C + lambda*U (default); cvar: CVaR of the sampled cost")
    p.add_argument("--alpha", default=None, metavar="A",
                   help="CVaR tail fraction in (0, 1] (with --risk cvar; default 0.1)")
    p.add_argument("--costs", default=None, metavar="FILE.toml",
                   help="class costs by name, e.g. 'building = inf' (others keep defaults)")
    p.add_argument("--samples", default="20", metavar="N", help="MC-dropout samples (20)")
    p.add_argument("--seed", default="0", metavar="S", help="random seed for dropout (0)")
    p.add_argument("--camera", default=None, metavar="FILE.json",
                   help="camera JSON (altitude_m, fov_deg, size), e.g. a dataset's scenes/*.json")
    p.add_argument("--resolution", default=None, metavar="M",
                   help=f"metres per pixel (default: camera or GeoTIFF, else {ASSUMED_GSD_M})")
    p.add_argument("--snap", action="store_true",
                   help="move a start/goal on a lethal or non-navigable cell to the nearest "
                        "navigable one")
    p.add_argument("--out", default="route_out", metavar="DIR", help="output folder (route_out)")
    p.add_argument("--quiet", action="store_true", help="no progress or result lines")
    p.set_defaults(handler=plan_command)

    d = cli.sub.add_parser(
        "demo", help="plan on a fresh synthetic city and write an HTML report",
        description="Render a synthetic city from the held-out test seeds, plan between "
                    "several points with and without inpainting for a few lambda, and score "
                    "every route against the exact ground truth (true cost, regret, "
                    "surprise) in an HTML report.")
    d.add_argument("--out", default="demo_out", metavar="DIR", help="output folder (demo_out)")
    d.add_argument("--seed", default=None, metavar="S",
                   help="scene seed (default: a random one from the test range 200000-299999)")
    d.add_argument("--size", default="512", metavar="N", help="image side in pixels (512)")
    d.add_argument("--points", default="5", metavar="N", help="route end points (5)")
    d.add_argument("--lams", default=None, metavar="L1,L2,…",
                   help="lambda values (default 0,30,100,300,1000)")
    d.add_argument("--samples", default="20", metavar="N", help="MC-dropout samples (20)")
    d.add_argument("--quiet", action="store_true", help="no progress lines")
    d.set_defaults(handler=demo_command)


# --------------------------------------------------------------------------- parsing


def parse_pair(text: str, what: str, *, integers: bool = True) -> tuple:
    """`"R,C"` → `(R, C)`; one clear line when it is not two numbers."""
    parts = [p.strip() for p in str(text).replace(";", ",").split(",")]
    if len(parts) != 2 or not all(parts):
        form = "row,col" if integers else "x,y"
        raise SkyrouteError(f"{what} must be {form}, e.g. 120,45; got {text!r}")
    try:
        if integers:
            return int(parts[0]), int(parts[1])
        vals = float(parts[0]), float(parts[1])
    except ValueError:
        kind = "whole numbers (pixels)" if integers else "numbers"
        raise SkyrouteError(f"{what} must be two {kind}, got {text!r}") from None
    if not all(math.isfinite(v) for v in vals):
        raise SkyrouteError(f"{what} must be finite numbers, got {text!r}")
    return vals


def parse_number(text: str | None, what: str, *, minimum: float | None = None,
                 integer: bool = False, positive: bool = False, maximum: float | None = None):
    """A number option as int/float, checked; `None` stays `None`."""
    if text is None:
        return None
    try:
        value = int(text) if integer else float(text)
    except (TypeError, ValueError):
        kind = "a whole number" if integer else "a number"
        raise SkyrouteError(f"{what} must be {kind}, got {text!r}") from None
    if not integer and not math.isfinite(value):
        raise SkyrouteError(f"{what} must be finite, got {text!r}")
    if minimum is not None and value < minimum:
        raise SkyrouteError(f"{what} must be >= {minimum:g}, got {text}")
    if positive and value <= 0:
        raise SkyrouteError(f"{what} must be > 0, got {text}")
    if maximum is not None and value > maximum:
        raise SkyrouteError(f"{what} must be <= {maximum:g}, got {text}")
    return value


def read_camera(path: str | None):
    """A `Camera` from JSON: a camera dict or a scene JSON holding one under "camera"."""
    if path is None:
        return None
    from skyroute.world import Camera

    p = Path(path)
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise SkyrouteError(f"camera file not found: {p}") from None
    except (OSError, UnicodeDecodeError) as e:
        raise SkyrouteError(f"cannot read camera file {p}: {e}") from None
    except json.JSONDecodeError as e:
        raise SkyrouteError(f"camera file {p} is not valid JSON: {e}") from None
    if isinstance(doc, dict) and isinstance(doc.get("camera"), dict):
        doc = doc["camera"]
    if not isinstance(doc, dict):
        raise SkyrouteError(f"camera file {p} must hold a JSON object")
    return Camera.from_dict(doc)


def _progress(quiet: bool):
    if quiet or not sys.stderr.isatty():
        return None
    return lambda msg: print(f"skyroute: {msg} …", file=sys.stderr, flush=True)


def _note(msg: str) -> None:
    print(f"skyroute: note: {msg}", file=sys.stderr)


# --------------------------------------------------------------------------- plan


def plan_command(args: argparse.Namespace) -> int:
    """Handler of `skyroute plan`: check everything cheap, then run, then write all files."""
    t0 = time.perf_counter()
    from skyroute.io.frames import MapFrame
    from skyroute.io.outdir import StagedDir
    from skyroute.pipeline import RISKS, check_lambda

    lam = check_lambda(parse_number(args.lam, "--lam"))
    if args.coords not in ("pixel", "map"):
        raise SkyrouteError(f"--coords must be pixel or map, got {args.coords!r}")
    pixel = args.coords == "pixel"
    start_in = parse_pair(args.start, "--start", integers=pixel)
    goal_in = parse_pair(args.goal, "--goal", integers=pixel)
    if args.risk not in RISKS:
        raise SkyrouteError(f"--risk must be one of {', '.join(RISKS)}, got {args.risk!r}")
    alpha = parse_number(args.alpha, "--alpha", positive=True, maximum=1.0)
    samples = parse_number(args.samples, "--samples", integer=True, minimum=1)
    seed = parse_number(args.seed, "--seed", integer=True, minimum=0)
    kernel = parse_number(args.kernel, "--kernel", integer=True, minimum=1)
    resolution = parse_number(args.resolution, "--resolution", positive=True)
    _check_inpainter(args.inpaint)
    class_costs = None
    if args.costs is not None:
        from skyroute.io.costs import read_class_costs

        class_costs = read_class_costs(args.costs)
    camera = read_camera(args.camera)
    say = _progress(args.quiet)

    out = StagedDir(args.out).open()
    try:
        t = time.perf_counter()
        image, frame = _read_input(args.image)
        t_read = time.perf_counter() - t
        h, w = image.shape[:2]
        if pixel:
            start, goal = start_in, goal_in
        else:
            if frame is None:
                raise SkyrouteError("--coords map needs a georeferenced GeoTIFF input")
            start, goal = frame.xy_to_cell(*start_in), frame.xy_to_cell(*goal_in)
            for name, xy, cell in (("--start", start_in, start), ("--goal", goal_in, goal)):
                if not (0 <= cell[0] < h and 0 <= cell[1] < w):
                    raise SkyrouteError(
                        f"{name} {xy[0]:g},{xy[1]:g} is outside the raster "
                        f"(it falls on pixel row {cell[0]}, col {cell[1]} of {h}x{w})")
        mpp, mpp_source = _metres_per_pixel(resolution, camera, frame)
        if frame is None:
            frame = MapFrame.local(h, mpp)
        masker: Any = "auto-trees" if args.trees else "auto"
        if args.mask is not None:
            from skyroute.occlusion import read_mask

            masker = read_mask(args.mask, image.shape[:2])
        result = _plan(image, start, goal, lam=lam, masker=masker, inpainter=args.inpaint,
                       samples=samples, risk=args.risk, class_costs=class_costs, seed=seed,
                       camera=camera, kernel=kernel, alpha=alpha, snap=args.snap,
                       progress=say)
        if say:
            say("writing results")
        t = time.perf_counter()
        from skyroute.io.outputs import route_files

        inputs = {"image": str(args.image), "image_sha256": _sha256(args.image),
                  "coords": args.coords, "start_given": list(start_in),
                  "goal_given": list(goal_in), "alpha": alpha, "costs_file": args.costs,
                  "camera": camera.to_dict() if camera is not None else None,
                  "kernel": kernel, "snap": bool(args.snap),
                  "mask_file": args.mask, "metres_per_pixel_source": mpp_source}
        timings = {"read": t_read, **result.timings}
        files = route_files(result, frame=frame, metres_per_pixel=mpp, inputs=inputs,
                            timings=timings)
        timings["write"] = time.perf_counter() - t
        timings["total_in_process"] = time.perf_counter() - t0
        # summary.json is rebuilt with the final timings (writing is measured too)
        files["summary.json"] = _with_timings(files["summary.json"], timings)
        try:
            for name, data in files.items():
                out.write_bytes(name, data)
        except OSError as e:
            raise SkyrouteError(f"cannot write results into {args.out}: {e.strerror or e}") \
                from None
        out.commit()
    except BaseException:
        out.abort()
        raise
    for note in result.notes:
        _note(note)
    if mpp_source == "assumed" and not args.quiet:
        _note(f"resolution unknown: assumed {mpp} m per pixel (give --resolution or --camera)")
    if not args.quiet:
        p = result.path
        print(f"route: cost {p.cost:.2f}, length {p.length * mpp:.1f} m ({p.length:.0f} px), "
              f"{len(p.cells)} waypoints; wrote {len(files)} files to {args.out}")
    return 0


def _plan(image, start, goal, **kw):
    from skyroute.pipeline import plan_route

    return plan_route(image, start, goal, **kw)


def _with_timings(summary_bytes: bytes, timings: dict) -> bytes:
    doc = json.loads(summary_bytes)
    doc["timings_s"] = {k: round(float(v), 4) for k, v in timings.items()}
    return (json.dumps(doc, indent=2) + "\n").encode()


def _check_inpainter(name: str) -> None:
    from skyroute.occlusion import INPAINTERS

    if name != "none" and name not in INPAINTERS:
        raise SkyrouteError(
            f"--inpaint must be one of none, {', '.join(INPAINTERS)}; got {name!r}")


def _read_input(path: str):
    """Image and (for a georeferenced GeoTIFF with the `[geo]` extra) its map frame."""
    from skyroute.io.geotiff import have_rasterio, is_geotiff_path, read_geotiff
    from skyroute.io.images import read_image

    if is_geotiff_path(path) and have_rasterio():
        return read_geotiff(path)
    return read_image(path), None


def _metres_per_pixel(resolution, camera, frame) -> tuple[float, str]:
    if resolution is not None:
        return float(resolution), "--resolution"
    if camera is not None:
        return float(camera.metres_per_pixel), "camera"
    if frame is not None and frame.units in ("m", "metre", "meter"):
        return float(frame.pixel_size), "geotiff"
    return ASSUMED_GSD_M, "assumed"


def _sha256(path: str) -> str | None:
    try:
        h = hashlib.sha256()
        with open(path, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
        return h.hexdigest()
    except OSError:
        return None


# --------------------------------------------------------------------------- demo


def demo_command(args: argparse.Namespace) -> int:
    """Handler of `skyroute demo`."""
    from skyroute.demo import run_demo

    return run_demo(args)
