"""The options shared by several commands, and the checks of what they name.

Every argument is parsed here, not by argparse types, so that a mistake is one line
(`skyroute: error: …`, exit 2) and is found before any network runs (the integer and number
argparse types below say the same in one line too). Heavy modules are imported inside the
functions.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from skyroute import limits, perception, planning
from skyroute.camera import Camera
from skyroute.classes import NUM_CLASSES
from skyroute.errors import SkyrouteError
from skyroute.io.atomic import check_writable
from skyroute.io.costs import read_class_costs
from skyroute.io.files import parse_json, read_input, regular_file, sha256_of
from skyroute.io.geotiff import have_rasterio, is_geotiff_path, read_geotiff
from skyroute.io.images import read_image
from skyroute.limits import MAX_RESOLUTION_M, MIN_RESOLUTION_M, check_range
from skyroute.parsing import parse_number, parse_pair
from skyroute.perception.memory import predict_bytes
from skyroute.pipeline import resolve_perception

#: Ground sampling distance assumed when neither --resolution, --camera nor a projected
#: GeoTIFF gives one: skyroute's default drone camera (100 m up, 0.25 m/pixel).
ASSUMED_GSD_M = 0.25


def integer(lo: int | None = None, hi: int | None = None) -> Callable[[str], int]:
    """An argparse `type`: a whole number in `[lo, hi]`, else a one-line usage error."""
    return _argparse_type(int, lo, hi, False)


def number(lo: float | None = None, hi: float | None = None, *, above: bool = False
           ) -> Callable[[str], float]:
    """An argparse `type`: a finite number in `[lo, hi]` (`(lo, hi]` with `above`)."""
    return _argparse_type(float, lo, hi, above)


def _argparse_type(kind: type, lo, hi, above: bool) -> Callable[[str], float]:
    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            value = None
        problem = limits.range_problem(value, lo, hi, integer=kind is int, above=above)
        if problem:
            raise argparse.ArgumentTypeError(f"{problem}, got {text!r}")
        return value

    parse.__name__ = kind.__name__  # argparse names the type in its messages
    return parse


def add_perception_options(p: argparse.ArgumentParser) -> None:
    """The options that decide what the networks see and what a step costs, shared by
    `plan` and `view`; `parse_perception_options` checks them."""
    p.add_argument("--perception", default=None, metavar="auto|amodal|inpaint|raw",
                   help="auto (default): amodal on a photo like the synthetic city, raw on "
                        "one the out-of-domain check flags (a real photo); amodal: one "
                        "network labels the ground under trees, leaning walls and cars; "
                        "inpaint: the paper's mask, fill, segment; raw: segment the photo as "
                        "it is")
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
                   help="metres per pixel: lengths and the cost map's scale, and a network "
                        "trained at other resolutions segments the photo resampled into its "
                        f"range (default: camera or GeoTIFF, else {ASSUMED_GSD_M}, assumed: "
                        "then the photo is segmented as it is)")
    p.add_argument("--orthographic", action="store_true",
                   help="the image is an orthophoto or orthomosaic: nothing in it leans "
                        "away from a nadir (read by networks with a lean field; a "
                        "georeferenced GeoTIFF counts as one)")


@dataclass(frozen=True)
class PerceptionOptions:
    """The checked options of `add_perception_options` (files read, numbers parsed).

    `perception` is what the user asked for (None: the default or what `--inpaint`
    implies); `mode` is the mode asked for (`resolve_perception`; "auto" decides between
    amodal and raw once it sees the photo)."""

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
    orthographic: bool = False

    def nadir(self, frame: Any) -> str | None:
        """`perceive`'s nadir: None (orthographic) for `--orthographic` or a georeferenced
        image (an orthomosaic), else "centre" (a nadir photo)."""
        geo = frame is not None and getattr(frame, "georeferenced", False)
        return None if self.orthographic or geo else "centre"

    def masker(self, shape: tuple[int, int]) -> Any:
        """What `perceive` takes as `masker`: the hand-drawn mask read for an image of
        `shape`, else the name of the auto mask."""
        if self.mask_file is not None:
            from skyroute.occlusion import read_mask  # lazy: cv2

            return read_mask(self.mask_file, shape)
        return "auto" + ("-trees" if self.trees else "") + ("-vehicles" if self.vehicles else "")

    def summary_inputs(self) -> dict:
        """What summary.json records of these options (beside what the result holds)."""
        return {"alpha": self.alpha, "costs_file": self.costs_file,
                "camera": self.camera.to_dict() if self.camera is not None else None,
                "kernel": self.kernel, "mask_file": self.mask_file,
                "orthographic": self.orthographic}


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

    if args.inpaint is not None:
        check_inpainter(args.inpaint)
    try:
        mode, _ = resolve_perception(args.perception, args.inpaint)
    except SkyrouteError as e:
        raise SkyrouteError(f"--perception/--inpaint: {e}") from None
    if mode != "inpaint" and (args.mask or args.trees or args.vehicles or args.kernel):
        raise SkyrouteError(f"--mask, --trees, --vehicles and --kernel shape the inpainting "
                            f"mask; they need --perception inpaint, not {mode}")
    class_costs = None
    if args.costs is not None:
        class_costs = read_class_costs(args.costs)
    return PerceptionOptions(
        perception=args.perception, mode=mode, inpainter=args.inpaint, mask_file=args.mask,
        trees=bool(args.trees), vehicles=bool(args.vehicles), kernel=kernel, alpha=alpha,
        costs_file=args.costs, class_costs=class_costs, samples=samples, seed=seed,
        camera=read_camera(args.camera), resolution=resolution,
        orthographic=bool(getattr(args, "orthographic", False)))



def parse_point(rc: str | None, xy: str | None, what: str, pixel: bool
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



@contextlib.contextmanager
def image_read_once(args: argparse.Namespace) -> Iterator[argparse.Namespace]:
    """`args` with `image` a regular file for the command's duration: a stream (`cat
    photo.jpg | skyroute plan /dev/stdin`, a named pipe) is copied once, capped in size
    (`io.files.regular_file`), since its size, pixels and checksum are each read; the name
    given stays `image_given` (what summary.json records)."""

    with regular_file(args.image, "image file") as path:
        given = getattr(args, "image_given", args.image)
        yield argparse.Namespace(**{**vars(args), "image": str(path), "image_given": given})


#: Peak bytes per pixel of building the cost map, by risk measure (tracemalloc, 1024², the
#: nine default classes; `pipeline.risk_cost`): CVaR sorts the classes' weights in float64
#: (K,H,W) arrays, the others need one or two (H,W) maps. CVaR keeps no MC sample: its
#: class weights are the mean probabilities (`planning.class_weights`).
RISK_BYTES_PER_PX = {"mean-var": 24, "expected": 104, "cvar": 226}


def plan_bytes(shape: tuple[int, int], samples: int, risk: str) -> int:
    """Estimated peak memory of `plan` in memory: the segmentation's peak
    (`perception.memory.predict_bytes`; no sample kept, for any risk), or after it the
    maps it leaves (mean probabilities, U, labels) and the cost map's own peak, whichever
    is larger. The search checks its own memory when it starts."""

    px = int(shape[0]) * int(shape[1])
    after = px * (4 * (NUM_CLASSES + 1) + 1 + RISK_BYTES_PER_PX.get(risk, max(
        RISK_BYTES_PER_PX.values())))
    return max(predict_bytes(shape, samples), after)


def check_plan_memory(shape: tuple[int, int], samples: int, risk: str) -> None:
    """Refuse, before any network runs, a `plan` whose estimate (`plan_bytes`) exceeds
    the memory available (`limits.check_memory`)."""
    limits.check_memory(plan_bytes(shape, samples, risk),
                        f"segmenting {shape[1]}x{shape[0]} pixels with {samples} MC samples "
                        f"and its {risk} cost map",
                        "use fewer samples (--samples) or a smaller image")


def read_camera(path: str | None):
    """A `Camera` from JSON: a camera dict or a scene JSON holding one under "camera"."""
    if path is None:
        return None

    p = Path(path)
    try:
        text = read_input(p, "camera file", max_bytes=1 << 20).decode("utf-8")
    except UnicodeDecodeError as e:
        raise SkyrouteError(f"cannot read camera file {p}: {e}") from None
    doc = parse_json(text, f"camera file {p}")
    if isinstance(doc, dict) and isinstance(doc.get("camera"), dict):
        doc = doc["camera"]
    if not isinstance(doc, dict):
        raise SkyrouteError(f"camera file {p} must hold a JSON object")
    return Camera.from_dict(doc)


def check_output_files(args: argparse.Namespace, *names: str) -> None:
    """Refuse now, before the work, an output file option (`--json`, `--figure`, ...)
    that could not be written at the end (`io.atomic.check_writable`)."""

    for name in names:
        path = getattr(args, name, None)
        if path:
            check_writable(path, "--" + name.replace("_", "-"))


def set_compute_threads(n: int) -> None:
    """`--threads` for numba (the segmenter's moments) and torch (training, the torch
    runtime); ONNX Runtime takes its count when a network is loaded
    (`load_segmenter(threads=)`, `load_inpainter(threads=)`). torch is not imported for
    it: where it is not loaded yet, its OpenMP pool is sized by `OMP_NUM_THREADS` when
    it is."""
    import numba

    n = max(1, int(n))
    numba.set_num_threads(min(n, numba.config.NUMBA_NUM_THREADS))
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(n)
    else:
        os.environ["OMP_NUM_THREADS"] = str(n)


def warm_planner_in_background():
    """Load the compiled kernels (numba, ~0.5 s each in a fresh process) on a thread while
    the main thread loads and runs the networks (which release the GIL): the segmenter's
    moments first (`perception.warmup`, needed first), then the planner's."""

    def work() -> None:
        try:
            perception.warmup()
            planning.warmup()
        except Exception:  # noqa: BLE001 - only a speed-up; the real call reports errors
            pass

    thread = threading.Thread(target=work, name="skyroute-planner-warmup", daemon=True)
    thread.start()
    return thread


def progress_printer(quiet: bool):
    if quiet or not sys.stderr.isatty():
        return None
    return lambda msg: print(f"skyroute: {msg} …", file=sys.stderr, flush=True)


def note(msg: str) -> None:
    print(f"skyroute: note: {msg}", file=sys.stderr)



def check_inpainter(name: str) -> None:
    from skyroute.occlusion import INPAINTERS  # lazy: cv2

    if name != "none" and name not in INPAINTERS:
        raise SkyrouteError(
            f"--inpaint must be one of none, {', '.join(INPAINTERS)}; got {name!r}")


def read_photo(path: str):
    """Image and (for a georeferenced GeoTIFF with the `[geo]` extra) its map frame."""

    if is_geotiff_path(path) and have_rasterio():
        return read_geotiff(path)
    return read_image(path), None


def metres_per_pixel(resolution, camera, frame, shape: tuple[int, int] | None = None
                     ) -> tuple[float, str]:
    """The photo's metres per pixel and where it came from. A `--camera` whose metres per
    pixel would be used (no `--resolution`, no GeoTIFF pixel size) must describe a photo
    of this size (`shape`): one side in pixels its `size`; another photo's camera would give
    that photo's lengths."""

    geo = frame is not None and frame.units in ("m", "metre", "meter")
    if (camera is not None and shape is not None and resolution is None and not geo
            and camera.size not in tuple(shape)):
        raise SkyrouteError(
            f"the --camera is for {camera.size}x{camera.size} photos, this photo is "
            f"{shape[1]}x{shape[0]}: its metres per pixel would be another photo's; give "
            "this photo's camera, or --resolution M")
    if camera is not None:  # its geometry shapes the mask even beside --resolution
        check_range(float(camera.metres_per_pixel), "the --camera's metres per pixel",
                    MIN_RESOLUTION_M, MAX_RESOLUTION_M)
    if resolution is not None:
        return float(resolution), "--resolution"
    if camera is not None:
        return float(camera.metres_per_pixel), "camera"
    if geo:
        return check_range(float(frame.pixel_size), "the GeoTIFF's pixel size in metres",
                           MIN_RESOLUTION_M, MAX_RESOLUTION_M), "geotiff"
    return ASSUMED_GSD_M, "assumed"


def sha256_of_file(path: str) -> str | None:
    """The input's SHA-256 for summary.json; None where it cannot be read again."""

    try:
        return sha256_of(path)
    except OSError:
        return None
