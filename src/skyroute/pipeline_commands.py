"""`skyroute plan` (drone photo to route files) and `skyroute demo` (a synthetic city, planned
and scored against its ground truth, as an HTML report).

Every argument is parsed here, not by argparse types, so that a mistake is one line
(`skyroute: error: …`, exit 2) and is found before any network runs. Heavy modules are
imported inside the handlers.
"""

from __future__ import annotations

import argparse
import hashlib
import importlib
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from skyroute import limits
from skyroute.errors import SkyrouteError

#: Ground sampling distance assumed when neither --resolution, --camera nor a projected
#: GeoTIFF gives one: skyroute's default drone camera (100 m up, 0.25 m/pixel).
ASSUMED_GSD_M = 0.25


def register(cli) -> None:
    """Add `plan` and `demo` to the `skyroute` command."""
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
    from skyroute.tiled.command import add_tiled_options

    add_tiled_options(p)
    p.set_defaults(handler=plan_command)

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


def add_perception_options(p: argparse.ArgumentParser) -> None:
    """The options that decide what the networks see and what a step costs, shared by
    `plan` and `view`; `parse_perception_options` checks them."""
    p.add_argument("--perception", default=None, metavar="amodal|inpaint|raw",
                   help="amodal: one network labels the ground under trees, leaning walls "
                        "and cars (default); inpaint: the paper's mask, fill, segment; raw: "
                        "segment the photo as it is")
    p.add_argument("--inpaint", default=None, metavar="METHOD",
                   help="the fill of --perception inpaint: pconv (default), navier-stokes, "
                        "telea, mean, patch; naming one implies --perception inpaint, and "
                        "'none' means --perception raw")
    p.add_argument("--mask", default=None, metavar="FILE",
                   help="hand-drawn mask image (non-black = inpaint) instead of the auto mask")
    p.add_argument("--trees", action="store_true", help="auto mask: trees occlude roads too")
    p.add_argument("--vehicles", action="store_true",
                   help="auto mask: vehicles occlude roads too")
    p.add_argument("--kernel", default=None, metavar="PX",
                   help="auto mask dilation kernel in pixels (default from --camera, else 151)")
    p.add_argument("--alpha", default=None, metavar="A",
                   help="CVaR tail fraction in (0, 1] (risk cvar; default 0.1)")
    p.add_argument("--costs", default=None, metavar="FILE.toml",
                   help="class costs by name, e.g. 'building = inf' (others keep defaults)")
    p.add_argument("--samples", default="20", metavar="N", help="MC-dropout samples (20)")
    p.add_argument("--seed", default="0", metavar="S", help="random seed for dropout (0)")
    p.add_argument("--camera", default=None, metavar="FILE.json",
                   help="camera JSON (altitude_m, fov_deg, size), e.g. a dataset's scenes/*.json")
    p.add_argument("--resolution", default=None, metavar="M",
                   help="metres per pixel; it only labels lengths and the cost map's scale: "
                        "the photo is not resampled, so the route stays the same (default: "
                        f"camera or GeoTIFF, else {ASSUMED_GSD_M})")


@dataclass(frozen=True)
class PerceptionOptions:
    """The checked options of `add_perception_options` (files read, numbers parsed).

    `perception` is what the user asked for (None: the default or what `--inpaint`
    implies); `mode` is the perception mode that will run (`resolve_perception`)."""

    perception: str | None
    mode: str
    inpainter: str | None
    mask_file: str | None
    trees: bool
    vehicles: bool
    kernel: int | None
    alpha: float | None
    costs_file: str | None
    class_costs: Any
    samples: int
    seed: int
    camera: Any
    resolution: float | None

    def masker(self, shape: tuple[int, int]) -> Any:
        """What `perceive` takes as `masker`: the hand-drawn mask read for an image of
        `shape`, else the name of the auto mask."""
        if self.mask_file is not None:
            from skyroute.occlusion import read_mask

            return read_mask(self.mask_file, shape)
        return "auto" + ("-trees" if self.trees else "") + ("-vehicles" if self.vehicles else "")

    def summary_inputs(self) -> dict:
        """What summary.json records of these options (beside what the result holds)."""
        return {"alpha": self.alpha, "costs_file": self.costs_file,
                "camera": self.camera.to_dict() if self.camera is not None else None,
                "kernel": self.kernel, "mask_file": self.mask_file}


def parse_perception_options(args: argparse.Namespace) -> PerceptionOptions:
    """Check the options of `add_perception_options` before any network runs."""
    alpha = parse_number(args.alpha, "--alpha", positive=True, maximum=1.0)
    samples = parse_number(args.samples, "--samples", integer=True, minimum=1,
                           maximum=limits.MAX_SAMPLES)
    seed = parse_number(args.seed, "--seed", integer=True, minimum=0, maximum=limits.MAX_SEED)
    kernel = parse_number(args.kernel, "--kernel", integer=True, minimum=1,
                          maximum=limits.MAX_KERNEL)
    resolution = parse_number(args.resolution, "--resolution", minimum=limits.MIN_RESOLUTION_M,
                              maximum=limits.MAX_RESOLUTION_M)
    from skyroute.pipeline import resolve_perception

    if args.inpaint is not None:
        _check_inpainter(args.inpaint)
    try:
        mode, _ = resolve_perception(args.perception, args.inpaint)
    except SkyrouteError as e:
        raise SkyrouteError(f"--perception/--inpaint: {e}") from None
    if mode != "inpaint" and (args.mask or args.trees or args.vehicles or args.kernel):
        raise SkyrouteError(f"--mask, --trees, --vehicles and --kernel shape the inpainting "
                            f"mask; they need --perception inpaint, not {mode}")
    class_costs = None
    if args.costs is not None:
        from skyroute.io.costs import read_class_costs

        class_costs = read_class_costs(args.costs)
    return PerceptionOptions(
        perception=args.perception, mode=mode, inpainter=args.inpaint, mask_file=args.mask,
        trees=bool(args.trees), vehicles=bool(args.vehicles), kernel=kernel, alpha=alpha,
        costs_file=args.costs, class_costs=class_costs, samples=samples, seed=seed,
        camera=read_camera(args.camera), resolution=resolution)


# --------------------------------------------------------------------------- parsing


def parse_pair(text: str, what: str, *, integers: bool = True, form: str | None = None
               ) -> tuple:
    """`"R,C"` → `(R, C)`; one clear line when it is not two numbers."""
    parts = [p.strip() for p in str(text).replace(";", ",").split(",")]
    if len(parts) != 2 or not all(parts):
        form = form or ("row,col" if integers else "x,y")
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


def _point(rc: str | None, xy: str | None, what: str, pixel: bool
           ) -> tuple[tuple, tuple[int, int] | None]:
    """`(row, col)` (or map x, y) from --start/--goal or `(row, col)` and `(x, y)` from
    --start-xy/--goal-xy; exactly one of the two must be given."""
    if (rc is None) == (xy is None):
        raise SkyrouteError(f"give the {what} as --{what} ROW,COL or as --{what}-xy X,Y "
                            "(exactly one of them)")
    if rc is not None:
        return parse_pair(rc, f"--{what}", integers=pixel), None
    if not pixel:
        raise SkyrouteError(f"--{what}-xy is pixel x,y; with --coords map give --{what} X,Y")
    x, y = parse_pair(xy, f"--{what}-xy", integers=True, form="x,y")
    return (y, x), (x, y)


def parse_number(text: str | None, what: str, *, minimum: float | None = None,
                 integer: bool = False, positive: bool = False, maximum: float | None = None):
    """A number option as int/float, checked; `None` stays `None`."""
    from skyroute.limits import check_range

    if text is None:
        return None
    try:
        value = int(text) if integer else float(text)
    except (TypeError, ValueError):
        kind = "a whole number" if integer else "a number"
        raise SkyrouteError(f"{what} must be {kind}, got {text!r}") from None
    return check_range(value, what, 0 if positive else minimum, maximum, integer=integer,
                       above=positive)


def map_cell(frame, xy: tuple[float, float], shape: tuple[int, int], what: str
             ) -> tuple[int, int]:
    """The `(row, col)` of the raster pixel holding map point `xy`; an error off the raster."""
    cell = frame.xy_to_cell(*xy)
    h, w = shape
    if not (0 <= cell[0] < h and 0 <= cell[1] < w):
        raise SkyrouteError(f"{what} {xy[0]:g},{xy[1]:g} is outside the raster "
                            f"(it falls on pixel row {cell[0]}, col {cell[1]} of {h}x{w})")
    return cell


def read_camera(path: str | None):
    """A `Camera` from JSON: a camera dict or a scene JSON holding one under "camera"."""
    if path is None:
        return None
    from skyroute.io.files import read_input
    from skyroute.world import Camera

    p = Path(path)
    try:
        doc = json.loads(read_input(p, "camera file", max_bytes=1 << 20).decode("utf-8"))
    except UnicodeDecodeError as e:
        raise SkyrouteError(f"cannot read camera file {p}: {e}") from None
    except json.JSONDecodeError as e:
        raise SkyrouteError(f"camera file {p} is not valid JSON: {e}") from None
    if isinstance(doc, dict) and isinstance(doc.get("camera"), dict):
        doc = doc["camera"]
    if not isinstance(doc, dict):
        raise SkyrouteError(f"camera file {p} must hold a JSON object")
    return Camera.from_dict(doc)


def _passive_threads() -> None:
    """Let idle OpenMP threads sleep instead of spinning (unless the user chose otherwise).

    Must run before torch is first imported. On a machine whose cores are busy (other jobs,
    training), spinning threads fight over the cores: measured here, the pconv inpainter on
    512² took 2.2-2.7 s with spinning threads and 0.3 s with passive ones, the 20-sample
    segmentation 3.5 s and 1.6 s.
    """
    import os

    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")


def _warm_planner_in_background():
    """Import the planner and load its compiled kernels (numba, ~0.5 s) on a thread while
    the main thread imports torch and runs the networks (which release the GIL)."""
    import threading

    def work() -> None:
        try:
            from skyroute import planning

            planning.warmup()
        except Exception:  # noqa: BLE001 - only a speed-up; the real call reports errors
            pass

    thread = threading.Thread(target=work, name="skyroute-planner-warmup", daemon=True)
    thread.start()
    return thread


def _progress(quiet: bool):
    if quiet or not sys.stderr.isatty():
        return None
    return lambda msg: print(f"skyroute: {msg} …", file=sys.stderr, flush=True)


def _note(msg: str) -> None:
    print(f"skyroute: note: {msg}", file=sys.stderr)


# --------------------------------------------------------------------------- plan


def plan_command(args: argparse.Namespace) -> int:
    """Handler of `skyroute plan`: check everything cheap, then run, then write all files."""
    from skyroute.tiled.command import plan_tiled_command, tiled_requested

    if tiled_requested(args):  # survey-sized images: windows, tiles on Dask, disk-backed
        return plan_tiled_command(args)
    t0 = time.perf_counter()
    _passive_threads()
    from skyroute.io.frames import MapFrame
    from skyroute.io.outdir import StagedDir
    from skyroute.pipeline import (
        DEFAULT_LAMBDA,
        DEFAULT_RISK,
        RISKS,
        check_lambda,
    )

    lam = check_lambda(DEFAULT_LAMBDA if args.lam is None else parse_number(args.lam, "--lam"))
    if args.coords not in ("pixel", "map"):
        raise SkyrouteError(f"--coords must be pixel or map, got {args.coords!r}")
    pixel = args.coords == "pixel"
    start_in, start_xy = _point(args.start, args.start_xy, "start", pixel)
    goal_in, goal_xy = _point(args.goal, args.goal_xy, "goal", pixel)
    risk = DEFAULT_RISK if args.risk is None else args.risk
    if risk not in RISKS:
        raise SkyrouteError(f"--risk must be one of {', '.join(RISKS)}, got {args.risk!r}")
    opts = parse_perception_options(args)
    say = _progress(args.quiet)

    out = StagedDir(args.out).open()
    warm = None
    try:
        t = time.perf_counter()
        importlib.import_module("skyroute.occlusion")  # cv2; timed here, not in a stage

        t_import = time.perf_counter() - t
        t = time.perf_counter()
        image, frame = _read_input(args.image)
        t_read = time.perf_counter() - t
        h, w = image.shape[:2]
        for name, xy in (("--start-xy", start_xy), ("--goal-xy", goal_xy)):
            if xy and not (0 <= xy[0] < w and 0 <= xy[1] < h):
                raise SkyrouteError(f"{name} {xy[0]},{xy[1]} is outside the image: "
                                    f"x 0..{w - 1}, y 0..{h - 1}")
        if pixel:
            start, goal = start_in, goal_in
        else:
            if frame is None:
                raise SkyrouteError("--coords map needs a georeferenced GeoTIFF input")
            start = map_cell(frame, start_in, (h, w), "--start")
            goal = map_cell(frame, goal_in, (h, w), "--goal")
        warm = _warm_planner_in_background()  # after the cheap checks: errors stay fast
        mpp, mpp_source = _metres_per_pixel(opts.resolution, opts.camera, frame)
        if frame is None:
            frame = MapFrame.local(h, mpp)
        result = _plan(image, start, goal, lam=lam, perception=opts.perception,
                       masker=opts.masker(image.shape[:2]), inpainter=opts.inpainter,
                       samples=opts.samples, risk=risk, class_costs=opts.class_costs,
                       seed=opts.seed, camera=opts.camera, kernel=opts.kernel,
                       alpha=opts.alpha, snap=args.snap, progress=say)
        if say:
            say("writing results")
        t = time.perf_counter()
        from skyroute.io.outputs import route_files

        inputs = {"image": str(args.image), "image_sha256": _sha256(args.image),
                  "coords": args.coords, "start_given": list(start_in),
                  "goal_given": list(goal_in),
                  "start_xy_given": list(start_xy) if start_xy else None,
                  "goal_xy_given": list(goal_xy) if goal_xy else None,
                  **opts.summary_inputs(),
                  "snap": bool(args.snap), "metres_per_pixel_source": mpp_source}
        timings = {"import_cv2": t_import, "read": t_read, **result.timings}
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
    finally:
        if warm is not None:
            warm.join(timeout=5.0)
    warning = result.ood.warning() if result.ood is not None else None
    if warning:  # printed even with --quiet: the route may be wrong where it looks sure
        print(f"skyroute: warning: {warning}", file=sys.stderr)
    if args.quiet:  # the notes are in summary.json too
        return 0
    for note in result.notes:
        _note(note)
    if result.ood is not None and result.ood.in_domain is None:
        _note("cannot tell whether the photo is like the training data: no out-of-domain "
              "statistics for this segmenter (fit them with `skyroute train ood`)")
    if risk == "cvar" and args.lam is not None:
        _note("--lam is not used with --risk cvar (the risk is in the CVaR of the samples)")
    if mpp_source == "assumed":
        _note(f"resolution unknown: assumed {mpp} m per pixel (give --resolution or --camera)")
    p = result.path
    from skyroute.pipeline import cell_text

    print(f"route: cost {p.cost:.2f}, length {p.length * mpp:.1f} m ({p.length:.0f} px), "
          f"{len(p.cells)} waypoints from {cell_text(result.start)} to "
          f"{cell_text(result.goal)}; wrote {len(files)} files to {args.out}")
    return 0


def _plan(image, start, goal, **kw):
    from skyroute.pipeline import plan_route

    return plan_route(image, start, goal, **kw)


def _with_timings(summary_bytes: bytes, timings: dict) -> bytes:
    doc = json.loads(summary_bytes)
    doc["timings_s"] = {k: round(float(v), 4) for k, v in timings.items()}
    doc["written_at_unix"] = time.time()  # lets a benchmark see the process's exit time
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
    from skyroute.limits import MAX_RESOLUTION_M, MIN_RESOLUTION_M, check_range

    if camera is not None:  # its geometry shapes the mask even beside --resolution
        check_range(float(camera.metres_per_pixel), "the --camera's metres per pixel",
                    MIN_RESOLUTION_M, MAX_RESOLUTION_M)
    if resolution is not None:
        return float(resolution), "--resolution"
    if camera is not None:
        return float(camera.metres_per_pixel), "camera"
    if frame is not None and frame.units in ("m", "metre", "meter"):
        return check_range(float(frame.pixel_size), "the GeoTIFF's pixel size in metres",
                           MIN_RESOLUTION_M, MAX_RESOLUTION_M), "geotiff"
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

DEMO_LAMS = (0.0, 100.0, 1000.0, 10000.0, 100000.0)


def demo_command(args: argparse.Namespace) -> int:
    """Handler of `skyroute demo`: check the options, then run and write the report."""
    import random

    from skyroute.io.outdir import staged_dir
    from skyroute.limits import MAX_SAMPLES, MAX_SEED
    from skyroute.world.seeds import TEST

    _passive_threads()
    if args.seed is None:
        seed = random.SystemRandom().randrange(TEST.start, TEST.stop)
    else:
        seed = parse_number(args.seed, "--seed", integer=True, minimum=0, maximum=MAX_SEED)
    size = parse_number(args.size, "--size", integer=True, minimum=64, maximum=2048)
    points = parse_number(args.points, "--points", integer=True, minimum=2, maximum=12)
    samples = parse_number(args.samples, "--samples", integer=True, minimum=1,
                           maximum=MAX_SAMPLES)
    _check_inpainter(args.inpaint)
    if args.inpaint == "none":
        raise SkyrouteError("--inpaint none: the demo compares inpainting with the raw image")
    if args.lams is None:
        lams = list(DEMO_LAMS)
    else:
        from skyroute.pipeline import check_lambda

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


def pick_points(scene, count: int, seed: int):
    """`count` well-spread route end points on visible road (farthest-point sampling).

    Visible road in both the ground truth and the perspective view, so a user looking at
    the photo would pick such points; away from the border.
    """
    import numpy as np

    from skyroute.classes import id_of, navigable

    nav = navigable()
    margin = max(4, scene.labels.shape[0] // 32)
    inner = np.zeros(scene.labels.shape, bool)
    inner[margin:-margin, margin:-margin] = True
    # visible road; else any road; else any open ground (a tiny scene may have no road)
    for ok in (nav[scene.ground_labels] & nav[scene.labels] & ~scene.occluded,
               nav[scene.ground_labels],
               scene.ground_labels != id_of("building")):
        rr, cc = np.nonzero(ok & inner)
        if len(rr) >= count:
            break
    else:
        raise SkyrouteError(f"scene {scene.seed} has too little open ground for {count} points")
    cand = np.stack([rr, cc], axis=1)
    rng = np.random.default_rng(seed)
    chosen = [int(rng.integers(len(cand)))]
    d = np.full(len(cand), np.inf)
    for _ in range(count - 1):
        d = np.minimum(d, ((cand - cand[chosen[-1]]) ** 2).sum(axis=1))
        chosen.append(int(np.argmax(d)))
    return [tuple(int(v) for v in cand[i]) for i in chosen]


def score_routes(results, scene, class_costs=None) -> list[dict]:
    """True cost, regret, surprise and off-road fraction of each route, from the scene's
    ground truth (what a UGV would really drive on)."""
    from skyroute import planning

    true_cost = planning.cost_map(scene.ground_labels, class_costs=class_costs)
    rows = []
    pred_costs: dict[int, Any] = {}
    for r in results:
        key = id(r.perception)
        if key not in pred_costs:
            pred_costs[key] = planning.cost_map(r.prediction.labels, class_costs=class_costs)
        cells = r.path.cells
        rows.append({
            "perception": r.perception.perception, "inpainter": r.perception.inpainter,
            "lam": r.lam,
            "start": list(r.start), "goal": list(r.goal),
            "planned_cost": float(r.path.cost), "length_px": float(r.path.length),
            "true_cost": planning.route_cost(cells, true_cost),
            "regret": planning.regret(cells, true_cost),
            "surprise": planning.surprise(cells, true_cost, pred_costs[key]),
            "offroad": planning.offroad_fraction(cells, scene.ground_labels),
        })
    return rows


DEMO_LABELS = {"amodal": "amodal network (the ground under everything; the default)",
               "inpaint": "inpainted with {fill} (the paper's method)",
               "raw": "raw photo (the paper's baseline)"}


def run_demo(*, seed: int, size: int = 512, points: int = 5, lams=DEMO_LAMS,
             samples: int = 20, inpainter: str = "pconv", progress=None, models=None
             ) -> dict[str, bytes]:
    """Render, plan and score; returns the report's files (index.html, figures, CSV, JSON).

    Routes are planned on three perceptions of the same photo: the amodal network (the
    default), the image inpainted with `inpainter` (the paper) and the raw image (its
    baseline), each named in the rows' "image" ("amodal", the inpainter, "none").
    """
    import itertools

    import numpy as np

    from skyroute.figures import (
        colour_scalar,
        draw_points,
        draw_routes,
        grid_picture,
        overlay_mask,
    )
    from skyroute.io.images import encode_png
    from skyroute.io.routes import to_json
    from skyroute.pipeline import load_models, perceive, plan_routes
    from skyroute.world import make_scene
    from skyroute.world.seeds import split_of

    say = progress or (lambda _m: None)
    times: dict[str, float] = {}
    t = time.perf_counter()
    say(f"rendering synthetic city, seed {seed} ({split_of(seed)} split), {size}x{size}")
    scene = make_scene(seed, size)
    times["render"] = time.perf_counter() - t
    pts = pick_points(scene, points, seed)
    pairs = list(itertools.combinations(pts, 2))
    t = time.perf_counter()
    say("loading models")
    models = models or load_models(inpainter, amodal=True)
    times["load_models"] = time.perf_counter() - t
    modes = {"amodal": ("amodal", None), inpainter: ("inpaint", inpainter), "none": ("raw", None)}
    perceptions = {}
    for name, (mode, fill) in modes.items():
        t = time.perf_counter()
        say(f"perceiving: {DEMO_LABELS[mode].format(fill=fill)}")
        perceptions[name] = perceive(scene.image, perception=mode, inpainter=fill,
                                     samples=samples, seed=seed, camera=scene.camera,
                                     models=models)
        times[f"perceive_{name}"] = time.perf_counter() - t
    t = time.perf_counter()
    say(f"planning {len(pairs)} pairs x {len(lams)} lambda x {len(perceptions)}")
    results = {name: plan_routes(p, pairs, lams) for name, p in perceptions.items()}
    times["plan"] = time.perf_counter() - t
    t = time.perf_counter()
    say("scoring against ground truth and writing the report")
    rows = [{"image": name, **row} for name in perceptions
            for row in score_routes(results[name], scene)]
    times["score"] = time.perf_counter() - t

    files: dict[str, bytes] = {}
    pa, pi, pn = perceptions["amodal"], perceptions[inpainter], perceptions["none"]
    from skyroute.classes import colorize

    u_max = float(max(p.prediction.uncertainty.max() for p in perceptions.values())) or None
    files["scene.png"] = encode_png(grid_picture([
        ("input (perspective photo)", scene.image),
        ("ground truth under everything", colorize(scene.ground_labels)),
        (f"hidden ground ({100 * scene.hidden_ground.mean():.1f}%)",
         overlay_mask(scene.image, scene.hidden_ground, (255, 200, 0))),
        ("amodal: the ground under everything", colorize(pa.prediction.labels)),
        (f"amodal hidden-ground estimate ({100 * pa.mask.mean():.1f}%)",
         overlay_mask(scene.image, pa.mask, (255, 200, 0))),
        ("amodal uncertainty", colour_scalar(pa.prediction.uncertainty, 0, u_max)),
        (f"auto mask ({100 * pi.mask.mean():.1f}%)", overlay_mask(scene.image, pi.mask)),
        (f"inpainted ({inpainter})", pi.inpainted),
        ("segmentation, inpainted", colorize(pi.prediction.labels)),
        ("end points", draw_points(scene.image, pts)),
        ("segmentation, raw image", colorize(pn.prediction.labels)),
        ("uncertainty: raw | inpainted", np.concatenate(
            [colour_scalar(pn.prediction.uncertainty, 0, u_max)[:, : size // 2],
             colour_scalar(pi.prediction.uncertainty, 0, u_max)[:, size // 2:]], axis=1)),
    ]))
    for name in perceptions:
        tiles = []
        for i, lam in enumerate(lams):
            rs = results[name][i * len(pairs):(i + 1) * len(pairs)]
            picture = draw_routes(scene.image, [r.path.cells for r in rs])
            tiles.append((f"lambda = {lam:g}", picture))
        files[f"routes_{name}.png"] = encode_png(grid_picture(tiles, columns=min(3, len(tiles))))
    images = list(perceptions)
    files["metrics.png"] = _metrics_chart(rows, lams, images)
    files["routes.csv"] = _rows_csv(rows).encode()
    summary = _summarise(rows, lams, images)
    from skyroute.pipeline import DEFAULT_RISK

    doc = {"seed": seed, "inpainter": inpainter, "images": images, "risk": DEFAULT_RISK,
           "labels": {name: DEMO_LABELS[mode].format(fill=fill)
                      for name, (mode, fill) in modes.items()},
           "split": split_of(seed), "size": size, "points": [list(p) for p in pts],
           "lams": list(lams), "samples": samples, "timings_s": times,
           "models": {**pn.models, **pi.models, **pa.models}, "summary": summary,
           "routes": rows}
    files["results.json"] = (to_json(doc, indent=1) + "\n").encode()
    files["index.html"] = _demo_html(doc).encode()
    return files


def _summarise(rows: list[dict], lams, images: list[str]) -> list[dict]:
    import numpy as np

    out = []
    for name in images:
        for lam in lams:
            sel = [r for r in rows if r["image"] == name and r["lam"] == lam]
            if not sel:
                continue
            entry = {"image": name, "lam": lam, "routes": len(sel)}
            for key in ("true_cost", "regret", "surprise", "offroad"):
                v = np.array([r[key] for r in sel], dtype=np.float64)
                entry[f"{key}_mean"] = float(v.mean())
                entry[f"{key}_std"] = float(v.std())
            out.append(entry)
    return out


def _rows_csv(rows: list[dict]) -> str:
    head = ["image", "perception", "inpainter", "lam", "start_row", "start_col", "goal_row",
            "goal_col", "planned_cost", "true_cost", "regret", "surprise", "offroad",
            "length_px"]
    lines = [",".join(head)]
    for r in rows:
        lines.append(",".join(str(v) for v in (
            r["image"], r["perception"], r["inpainter"], r["lam"], *r["start"], *r["goal"],
            f"{r['planned_cost']:.4f}", f"{r['true_cost']:.4f}", f"{r['regret']:.5f}",
            f"{r['surprise']:.5f}", f"{r['offroad']:.4f}", f"{r['length_px']:.3f}")))
    return "\n".join(lines) + "\n"


def _metrics_chart(rows: list[dict], lams, images: list[str]) -> bytes:
    """Mean surprise, regret and off-road share against lambda for each perception."""
    import io

    import numpy as np
    from matplotlib.figure import Figure

    fig = Figure(figsize=(13, 3.6), dpi=90)
    axes = fig.subplots(1, 3)
    xs = np.arange(len(lams))
    for i, name in enumerate(images):
        for ax, key in zip(axes, ("surprise", "regret", "offroad"), strict=True):
            vals = [[r[key] for r in rows if r["image"] == name and r["lam"] == lam]
                    for lam in lams]
            mean = [np.mean(v) for v in vals]
            std = [np.std(v) for v in vals]
            ax.errorbar(xs + 0.06 * (i - 1), mean, yerr=std, marker="o", capsize=3,
                        label=name if name != "none" else "raw (baseline)", color=f"C{i}")
    for ax, title in zip(axes, ("surprise (0 is no surprise)", "regret (1.0 is optimal)",
                                "off-road fraction of the route"), strict=True):
        ax.set_xticks(xs, [f"{v:g}" for v in lams])
        ax.set_xlabel("lambda")
        ax.set_title(title)
        ax.grid(alpha=0.3)
    axes[0].legend()
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def _demo_html(doc: dict) -> str:
    import html

    def f(v, nd=3):
        return html.escape(f"{v:.{nd}f}") if isinstance(v, float) else html.escape(str(v))

    summary_rows = "\n".join(
        f"<tr><td>{html.escape(doc['labels'][s['image']])}</td>"
        f"<td>{s['lam']:g}</td><td>{s['routes']}</td>"
        f"<td>{f(s['true_cost_mean'], 1)} ± {f(s['true_cost_std'], 1)}</td>"
        f"<td>{f(s['regret_mean'], 4)} ± {f(s['regret_std'], 4)}</td>"
        f"<td>{f(s['surprise_mean'], 4)} ± {f(s['surprise_std'], 4)}</td>"
        f"<td>{f(100 * s['offroad_mean'], 1)}%</td></tr>"
        for s in doc["summary"])
    route_rows = "\n".join(
        f"<tr><td>{f(r['image'])}</td><td>{r['lam']:g}</td>"
        f"<td>({r['start'][0]}, {r['start'][1]})</td><td>({r['goal'][0]}, {r['goal'][1]})</td>"
        f"<td>{f(r['planned_cost'], 1)}</td><td>{f(r['true_cost'], 1)}</td>"
        f"<td>{f(r['regret'], 4)}</td><td>{f(r['surprise'], 4)}</td>"
        f"<td>{f(100 * r['offroad'], 1)}%</td></tr>"
        for r in doc["routes"])
    models = ", ".join(
        f"{k}: {html.escape(str(v.get('name') or v.get('file', '?')))}"
        f" (sha256 {html.escape(str(v.get('sha256', '?'))[:12])})"
        for k, v in doc["models"].items())
    timings = ", ".join(f"{k} {v:.1f} s" for k, v in doc["timings_s"].items())
    route_pictures = "\n".join(
        f"<h2>Routes: {html.escape(doc['labels'][name])}</h2>"
        f'<img src="routes_{html.escape(name)}.png" alt="routes: {html.escape(name)}">'
        for name in doc["images"])
    return f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8">
<title>skyroute demo: seed {doc['seed']}</title>
<style>
body {{ font-family: system-ui, sans-serif; max-width: 1400px; margin: 2em auto; padding: 0 1em; }}
table {{ border-collapse: collapse; font-size: 14px; }}
td, th {{ border: 1px solid #ccc; padding: 3px 8px; text-align: right; }}
th {{ background: #f3f3f3; }} img {{ max-width: 100%; }}
</style></head><body>
<h1>skyroute demo</h1>
<p>A synthetic city (seed {doc['seed']}, {html.escape(doc['split'])} split,
{doc['size']}×{doc['size']} pixels) seen by a drone: buildings and trees lean over the roads.
Routes between
{len(doc['points'])} points (all {len(doc['routes']) // (len(doc['images']) * len(doc['lams']))}
pairs), for λ = {', '.join(f'{v:g}' for v in doc['lams'])} (risk measure
{html.escape(doc['risk'])}), planned on {len(doc['images'])} perceptions of the photo:
{html.escape('; '.join(doc['labels'].values()))}; {doc['samples']} MC-dropout samples.
Every route is scored against the exact ground truth under the occluders: <b>true cost</b> (the
route's cost on the
true map), <b>regret</b> (true cost over the best possible route's; 1.0 is optimal),
<b>surprise</b> (the paper's Σ(C_true − C_pred)/length; 0 means the planner's map was right
along the route) and the <b>off-road</b> share of the route.</p>
<p>Models: {models}. Timings: {html.escape(timings)}.</p>
<h2>The scene and the pipeline</h2><img src="scene.png" alt="scene and pipeline stages">
<h2>Surprise, regret and off-road share against λ</h2><img src="metrics.png" alt="metrics">
<table><tr><th>perception</th><th>λ</th><th>routes</th><th>true cost</th><th>regret</th>
<th>surprise</th><th>off-road</th></tr>
{summary_rows}
</table>
{route_pictures}
<h2>Every route</h2>
<p>Also as <a href="routes.csv">routes.csv</a> and <a href="results.json">results.json</a>.</p>
<table><tr><th>image</th><th>λ</th><th>start</th><th>goal</th><th>planned cost</th>
<th>true cost</th><th>regret</th><th>surprise</th><th>off-road</th></tr>
{route_rows}
</table>
<p>Reproduce: <code>skyroute demo --seed {doc['seed']} --size {doc['size']}
--points {len(doc['points'])} --samples {doc['samples']} --inpaint {doc['inpainter']}
--lams {','.join(f'{v:g}' for v in doc['lams'])}</code></p>
</body></html>
"""
