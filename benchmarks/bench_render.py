"""Render speed of the synthetic city: table of times at 256/512/1024 pixels.

Columns (median of --repeat runs, wall / CPU seconds): ``layout`` (procedural city → 2.5D
world), ``trace`` (numba ray march with empty-space skipping: what each pixel sees),
``render`` (trace + shadows + colours, both views), ``scene`` (make_scene end to end), and
baselines measured in the same run: ``ortho`` (top-down render with shadows, no
perspective), ``dense`` (the numba march evaluating every sample; identical result) and
``numpy`` (the march vectorised in plain numpy over all pixels at once). The ratios are of
CPU time against ``trace``.

    .venv/bin/python benchmarks/bench_render.py [--sizes 256 512 1024] [--repeat 3]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from skyroute.world import make_scene
from skyroute.world.layout import generate_world
from skyroute.world.render import GROUND, HIGH, ROOF, render_ortho_only, render_world, trace
from skyroute.world.scene import CAMERA_DEFAULTS, _camera_from


def numpy_trace(world, camera) -> np.ndarray:
    """Baseline: the same march, vectorised over pixels, stepping all rays together."""
    n = world.size
    a = camera.altitude_m
    hmax = world.max_height
    q = np.arange(n) + 0.5 - n / 2
    qr, qc = np.meshgrid(q, q, indexing="ij")
    qn = np.hypot(qr, qc).max()
    dh = min(0.25, 0.5 * a / qn)
    steps = int(np.ceil(hmax / dh))
    kind = np.full((n, n), GROUND, np.uint8)
    open_ = np.ones((n, n), bool)
    for k in range(steps + 1):
        h = 0.0 if k == steps else hmax - k * hmax / steps
        s = (a - h) / a
        ir = np.clip(np.floor(qr * s + n / 2).astype(np.int64), 0, n - 1)
        ic = np.clip(np.floor(qc * s + n / 2).astype(np.int64), 0, n - 1)
        lh = world.low_h[ir, ic]
        hit_low = open_ & (lh > 0) & (lh >= h)
        ht = world.high_top[ir, ic]
        hit_high = open_ & ~hit_low & (ht > 0) & (world.high_bot[ir, ic] <= h) & (h <= ht)
        kind[hit_low] = ROOF
        kind[hit_high] = HIGH
        open_ &= ~(hit_low | hit_high)
        if not open_.any():
            break
    return kind


def _median_time(fn, repeat: int) -> tuple[float, float]:
    """Median wall-clock and CPU seconds of ``fn()`` (CPU time is what a busy, shared
    machine does not distort)."""
    walls, cpus = [], []
    for _ in range(repeat):
        t, c = time.perf_counter(), time.process_time()
        fn()
        walls.append(time.perf_counter() - t)
        cpus.append(time.process_time() - c)
    return statistics.median(walls), statistics.median(cpus)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[256, 512, 1024])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--seed", type=int, default=200_000)
    args = ap.parse_args()

    make_scene(args.seed, 64)  # compile / load the numba kernels outside the timings
    cols = ["layout", "trace", "render", "scene", "ortho", "dense", "numpy"]
    print("seconds, median of", args.repeat, "runs, as wall / cpu")
    print(f"{'size':>5} " + " ".join(f"{c:>13}" for c in cols)
          + f" {'dense/trace':>11} {'numpy/trace':>11}")
    for n in args.sizes:
        cam = _camera_from(n, dict(CAMERA_DEFAULTS))
        world = generate_world(np.random.default_rng(args.seed), n, cam.metres_per_pixel)
        fast = trace(world, cam)["kind"]
        assert np.array_equal(fast, trace(world, cam, dense=True)["kind"])
        agree = float(((numpy_trace(world, cam) == GROUND) == (fast == GROUND)).mean())
        few = max(1, args.repeat - 1)
        t = {
            "layout": _median_time(lambda n=n, cam=cam: generate_world(
                np.random.default_rng(args.seed), n, cam.metres_per_pixel), args.repeat),
            "trace": _median_time(lambda w=world, c=cam: trace(w, c), args.repeat),
            "render": _median_time(lambda w=world, c=cam: render_world(w, c), args.repeat),
            "scene": _median_time(lambda n=n: make_scene(args.seed, n), args.repeat),
            "ortho": _median_time(lambda w=world, c=cam: render_ortho_only(w, c), args.repeat),
            "dense": _median_time(lambda w=world, c=cam: trace(w, c, dense=True), few),
            "numpy": _median_time(lambda w=world, c=cam: numpy_trace(w, c), few),
        }
        cells = " ".join(f"{t[c][0]:>6.3f}/{t[c][1]:<6.3f}" for c in cols)
        print(f"{n:>5} {cells} {t['dense'][1] / t['trace'][1]:>11.1f} "
              f"{t['numpy'][1] / t['trace'][1]:>11.1f}   (numpy march agrees on "
              f"{100 * agree:.2f}% of occlusion)")


if __name__ == "__main__":
    main()
