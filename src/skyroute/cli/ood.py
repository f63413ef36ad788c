"""`skyroute train ood` and `skyroute evaluate ood`: fit and measure the out-of-domain check
(heavy imports inside the handlers)."""

from __future__ import annotations

import argparse
import shlex
import sys

from skyroute.cli.options import check_output_files, set_compute_threads
from skyroute.datasets.colourmasks import open_colour_dataset
from skyroute.errors import SkyrouteError
from skyroute.io.atomic import write_text
from skyroute.io.routes import to_json
from skyroute.io.weights import resolve
from skyroute.parsing import parse_number
from skyroute.perception.load import load_segmenter
from skyroute.perception.ood import stats_path
from skyroute.pipeline import load_models, perception_needs, resolve_perception


def register(cli) -> None:
    """Add the out-of-domain subcommands to the CLI router (see `skyroute.cli`)."""
    t = cli.train.add_parser(
        "ood", help="fit the out-of-domain statistics of a segmenter",
        description="Fit a Gaussian to the segmenter's trunk features on training photos "
                    "(synthetic scenes of the training seeds, rendered on the fly, plus any "
                    "--train-images folders) and pick the threshold on validation photos "
                    "only. Writes NAME.ood.safetensors and its card beside the weights.")
    t.add_argument("--weights", default="default",
                   help="segmenter: a shipped name or a .safetensors path (default)")
    t.add_argument("--train-scenes", default="200", metavar="N",
                   help="synthetic training scenes, seeds 0..N-1 (200)")
    t.add_argument("--val-scenes", default="100", metavar="N",
                   help="synthetic validation scenes for the threshold, seeds "
                        "100000..100000+N-1 (100)")
    t.add_argument("--size", default="512", metavar="PX",
                   help="side of the training scenes in pixels (512)")
    t.add_argument("--val-sizes", default="128,256,512", metavar="PX,…",
                   help="sides of the validation scenes; one threshold each, since small "
                        "photos score noisier (128,256,512)")
    t.add_argument("--train-images", nargs="*", default=[], metavar="DIR",
                   help="folders of photos the segmenter was trained on (none)")
    t.add_argument("--val-images", nargs="*", default=[], metavar="DIR",
                   help="folders of held-out photos of the same kind, for the threshold (none)")
    t.add_argument("--out", default=None, metavar="FILE",
                   help="output .ood.safetensors (default: beside the segmenter's weights)")
    t.add_argument("--threads", default="2", metavar="N", help="CPU threads (2)")
    t.add_argument("--quiet", action="store_true", help="no progress lines")
    t.set_defaults(handler=_train)

    e = cli.evaluate.add_parser(
        "ood", help="who the out-of-domain warning flags: test scenes, real and non-aerial",
        description="Run the pipeline's perception on held-out synthetic test scenes, real "
                    "aerial validation photos (--real) and photos that are not aerial at all "
                    "(scikit-image's bundled samples, matplotlib charts), and print the share "
                    "of each that `skyroute plan` would warn about, and the AUROC of U for "
                    "navigability errors on the real photos.")
    e.add_argument("--test-scenes", default="40", metavar="N",
                   help="synthetic test scenes, seeds 200000..200000+N-1 (40)")
    e.add_argument("--sizes", default="512,256,128", metavar="PX,…",
                   help="scene sides to render the test scenes at (512,256,128)")
    e.add_argument("--real", default=None, metavar="DIR",
                   help="a folder in the Dubai layout (tileN/images, tileN/masks), e.g. "
                        "../shared/realdata/dubai (default: none)")
    e.add_argument("--tiles", default="1,5", metavar="T,…",
                   help="the real validation tiles of --real (1,5)")
    e.add_argument("--perception", default=None, metavar="auto|amodal|inpaint|raw",
                   help="perception mode, as in `skyroute plan` (default auto)")
    e.add_argument("--samples", default="8", metavar="N", help="MC-dropout samples (8)")
    e.add_argument("--json", default=None, metavar="FILE", help="also write every row here")
    e.add_argument("--threads", default="2", metavar="N", help="CPU threads (2)")
    e.add_argument("--quiet", action="store_true", help="no progress lines")
    e.set_defaults(handler=_evaluate)


def _say(quiet: bool):
    return (lambda _m: None) if quiet else \
        (lambda m: print(f"skyroute: {m}", file=sys.stderr, flush=True))


def _ints(text: str, what: str) -> list[int]:
    return [parse_number(v, what, integer=True, minimum=0) for v in str(text).split(",") if v]


def _train(args: argparse.Namespace) -> int:
    n_train = parse_number(args.train_scenes, "--train-scenes", integer=True, minimum=0)
    n_val = parse_number(args.val_scenes, "--val-scenes", integer=True, minimum=0)
    size = parse_number(args.size, "--size", integer=True, minimum=64, maximum=2048)
    threads = parse_number(args.threads, "--threads", integer=True, minimum=1)
    val_sizes = _ints(args.val_sizes, "--val-sizes")
    if not val_sizes or min(val_sizes) < 64:
        raise SkyrouteError(f"--val-sizes must be sides >= 64, got {args.val_sizes!r}")
    if args.out is not None and not str(args.out).endswith(".ood.safetensors"):
        raise SkyrouteError(f"--out must end in .ood.safetensors, got {args.out}")
    check_output_files(args, "out")

    from skyroute.training.ood import fit_ood, save_ood  # lazy: cv2, numba

    set_compute_threads(threads)
    seg = load_segmenter(args.weights, threads=threads)
    name = str(args.weights)
    if not name.endswith(".safetensors"):
        name = name if name.startswith("segmenter-") else f"segmenter-{name}"
    out = args.out or stats_path(resolve(name)[0])
    stats, _ = fit_ood(seg, train_seeds=range(n_train), val_seeds=range(100_000, 100_000 + n_val),
                       size=size, val_sizes=val_sizes, train_folders=args.train_images,
                       val_folders=args.val_images,
                       command="skyroute " + " ".join(shlex.quote(a) for a in sys.argv[1:]),
                       progress=_say(args.quiet))
    path = save_ood(stats, out)
    print(f"threshold {stats.threshold:.4f} (validation scores "
          f"{stats.card['val_scores']['min']:.3f}-{stats.card['val_scores']['max']:.3f}); "
          f"wrote {path}")
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    n_test = parse_number(args.test_scenes, "--test-scenes", integer=True, minimum=0)
    sizes = _ints(args.sizes, "--sizes")
    if any(s < 64 for s in sizes):
        raise SkyrouteError(f"--sizes must be >= 64, got {args.sizes}")
    tiles = _ints(args.tiles, "--tiles")
    check_output_files(args, "json")
    samples = parse_number(args.samples, "--samples", integer=True, minimum=1)
    threads = parse_number(args.threads, "--threads", integer=True, minimum=1)
    if args.real is not None:
        # a bad folder fails before any network runs
        open_colour_dataset(args.real, "dubai", [f"tile{t}" for t in tiles])

    mode, inpainter = resolve_perception(args.perception, None)

    from skyroute.experiments.ood import evaluate_ood, format_report  # lazy: cv2, numba

    set_compute_threads(threads)
    models = load_models(inpainter, amodal="amodal" in perception_needs(mode), threads=threads)
    result = evaluate_ood(models=models, perception=mode, samples=samples,
                          test_seeds=range(200_000, 200_000 + n_test), sizes=sizes,
                          real=args.real, real_tiles=tiles, progress=_say(args.quiet))
    print(format_report(result))
    if args.json:
        write_text(args.json, to_json(result, indent=1) + "\n")
    return 0
