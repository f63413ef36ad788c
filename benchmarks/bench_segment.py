"""Speed of MC-dropout segmentation: n=1 against n samples, at several image sizes.

    .venv/bin/python benchmarks/bench_segment.py [--weights default] [--samples 20]
        [--sizes 256,512,1024] [--threads 2] [--repeats 5]
    .venv/bin/python benchmarks/bench_segment.py --noise [--weights amodal] [--sizes 512]
    .venv/bin/python benchmarks/bench_segment.py --layout [--weights amodal] [--sizes 512]

Prints one row per size: best-of-repeats wall time for n=1 and n=samples and their ratio
(the goal is n=20 <= 3x one pass at 512x512). Images come from `skyroute.world.make_scene`
(held-out test seeds) when the world part is installed, else from random pixels. Quality
figures come from `skyroute evaluate segment --data data/test`.

`--noise` prices the keyed dropout noise instead (`perception.noise.NoiseField`: a hash of
the absolute cell per mask element): n=`samples` with it against the same call with masks
from `torch.rand` and a generator (what `predict` drew before, restored in this process
only), interleaved, with their ratio.

`--layout` prices the trunk's input layout: the trunk as the torch runtime runs it
(`TorchRuntime.trunk`, channels-last input) against the plain NCHW pass, interleaved,
median of `repeats` each, with their ratio.

`--runtime` picks what runs the network for the main table (`load_segmenter`'s: auto, onnx
or torch); `--noise` and `--layout` price torch details, so they always run torch.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from skyroute.experiments.segmentation import time_predict
from skyroute.perception import load_segmenter


def test_image(size: int) -> np.ndarray:
    try:
        from skyroute.world import make_scene

        image = make_scene(200000).image
    except Exception:  # the world part is optional here; any image will do for timing
        image = np.random.default_rng(0).integers(0, 256, (512, 512, 3), dtype=np.uint8)
    reps = (-(-size // image.shape[0]), -(-size // image.shape[1]), 1)
    return np.ascontiguousarray(np.tile(image, reps)[:size, :size])


def noise_ratio(seg, sizes: list[int], n: int, repeats: int) -> None:
    """Best-of-`repeats` wall time of `predict` with keyed noise and with generator noise."""
    import time

    from skyroute.perception import predict

    keyed = predict.NoiseField

    def generator_noise(seed, row=0, col=0):  # dropout() draws torch.rand from a generator
        return torch.Generator().manual_seed(int(seed))

    print(f"{'size':>10} {'keyed (s)':>10} {'torch.rand (s)':>15} {'ratio':>7}")
    for size in sizes:
        image = test_image(size)
        best = {"keyed": [], "rand": []}
        for r in range(repeats + 1):
            for name, field in (("keyed", keyed), ("rand", generator_noise)):
                predict.NoiseField = field
                try:
                    t = time.perf_counter()
                    seg.predict(image, samples=n, seed=r)
                    if r:  # the first round warms up
                        best[name].append(time.perf_counter() - t)
                finally:
                    predict.NoiseField = keyed
        k, g = min(best["keyed"]), min(best["rand"])
        print(f"{size:>5}x{size:<4} {k:>10.3f} {g:>15.3f} {k / g:>7.3f}")


def layout_ratio(seg, sizes: list[int], repeats: int) -> None:
    """Median wall time of the trunk on channels-last input and on NCHW input."""
    import time

    from skyroute.perception.network import network_input

    nadir = (0.0, 0.0) if seg.reads_nadir else None
    print(f"{'size':>10} {'channels-last (s)':>18} {'NCHW (s)':>9} {'ratio':>7}")
    for size in sizes:
        x = torch.tensor(test_image(size)).permute(2, 0, 1)[None].float()
        with torch.inference_mode():
            xp = network_input(x, seg.net.config, nadir)
            xn = xp.numpy()
            times = {"last": [], "nchw": []}
            for r in range(repeats + 1):
                for name, run, arg in (("last", seg.runtime.trunk, xn),
                                       ("nchw", seg.net.trunk, xp)):
                    t = time.perf_counter()
                    run(arg)
                    if r:  # the first round warms up
                        times[name].append(time.perf_counter() - t)
        cl, nc = (float(np.median(times[k])) for k in ("last", "nchw"))
        print(f"{size:>5}x{size:<4} {cl:>18.3f} {nc:>9.3f} {cl / nc:>7.3f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--weights", default="default")
    ap.add_argument("--samples", type=int, default=20)
    ap.add_argument("--sizes", default="256,512,1024")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--noise", action="store_true",
                    help="keyed dropout noise against torch.rand masks, n=samples")
    ap.add_argument("--layout", action="store_true",
                    help="the trunk on channels-last input against NCHW input")
    ap.add_argument("--runtime", default="auto", choices=("auto", "onnx", "torch"))
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    runtime = "torch" if args.layout or args.noise else args.runtime
    seg = load_segmenter(args.weights, runtime=runtime, threads=args.threads)
    n = args.samples
    if args.layout:
        print(f"weights {args.weights}, {torch.get_num_threads()} threads, median of "
              f"{args.repeats}")
        layout_ratio(seg, [int(v) for v in args.sizes.split(",")], args.repeats)
        return
    if args.noise:
        print(f"weights {args.weights}, {torch.get_num_threads()} threads, n={n}, best of "
              f"{args.repeats}")
        noise_ratio(seg, [int(s) for s in args.sizes.split(",")], n, args.repeats)
        return
    print(f"weights {args.weights} on {type(seg.runtime).__name__}, {args.threads} threads, "
          f"best of {args.repeats}")
    print(f"{'size':>10} {'n=1 (s)':>9} {f'n={n} (s)':>10} {'ratio':>7} {'median ratio':>13}")
    for size in (int(s) for s in args.sizes.split(",")):
        t = time_predict(seg, test_image(size), samples=n, repeats=args.repeats)
        print(f"{size:>5}x{size:<4} {t['n1_s']:>9.3f} {t[f'n{n}_s']:>10.3f} {t['ratio']:>7.2f} "
              f"{t['ratio_median']:>13.2f}")


if __name__ == "__main__":
    main()
