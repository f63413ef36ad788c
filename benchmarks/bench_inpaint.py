"""Speed of every inpainter on a 512x512 scene (seconds per image, median of repeats).

    .venv/bin/python benchmarks/bench_inpaint.py [--weights default] [--threads 2] [--repeat 5]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from skyroute.occlusion import INPAINTERS, auto_mask, inpaint, load_inpainter
from skyroute.world import make_scene


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--weights", default="default")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--seed", type=int, default=200000)
    args = ap.parse_args()
    scene = make_scene(args.seed)
    masks = {
        "hidden ground": scene.hidden_ground,
        "auto mask": auto_mask(scene.labels, camera=scene.camera, trees=True, vehicles=True),
    }
    net = load_inpainter(args.weights, threads=args.threads)  # ONNX Runtime
    print(f"512x512, pconv on ONNX Runtime with {args.threads} threads, median of {args.repeat}")
    print(f"{'method':14s}" + "".join(f"{name:>16s}" for name in masks))
    for method in INPAINTERS:
        row = []
        for mask in masks.values():
            inpaint(scene.image, mask, method, seed=0, inpainter=net)  # warm-up
            ts = []
            for r in range(args.repeat):
                t = time.perf_counter()
                inpaint(scene.image, mask, method, seed=r, inpainter=net)
                ts.append(time.perf_counter() - t)
            row.append(float(np.median(ts)))
        print(f"{method:14s}" + "".join(f"{t:16.3f}" for t in row))
    t = time.perf_counter()
    net.inpaint(scene.image, masks["auto mask"], seed=0, samples=8)
    print(f"pconv, 8 samples (one call): {time.perf_counter() - t:.3f} s")


if __name__ == "__main__":
    main()
