"""Dataset generation speed per city style: what `skyroute dataset make --style` costs.

For each style, the same seeds are rendered at one size and written as a dataset folder
(every view as PNG plus JSON, as `dataset make` does, one scene after the other in one
process). Columns: seconds per scene (wall / CPU), the ratio of CPU time against
``classic`` measured in the same run (classic runs first and again last, so that a warm-up
or a change of load shows; the ratio is against the mean of the two), and the regions
drawn. The numba kernels are compiled before the timings.

    .venv/bin/python benchmarks/bench_styles.py [--count 8] [--size 512] [--seed 0]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from skyroute.world import make_scene
from skyroute.world.dataset import make_dataset
from skyroute.world.style import STYLE_NAMES


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=8)
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    make_scene(args.seed, 64)  # compile / load the numba kernels outside the timings
    seeds = range(args.seed, args.seed + args.count)
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        for key in (*STYLE_NAMES, "classic again"):
            style = key.split()[0]
            out = Path(tmp) / key.replace(" ", "_")
            t, c = time.perf_counter(), time.process_time()
            make_dataset(out, seeds, size=args.size, progress=False, style=style)
            rows[key] = ((time.perf_counter() - t) / args.count,
                           (time.process_time() - c) / args.count,
                           sorted({json.loads(p.read_text())["style"]
                                   for p in (out / "scenes").glob("*.json")}))
    base = (rows["classic"][1] + rows["classic again"][1]) / 2
    print(f"{args.count} scenes of {args.size}² px from seed {args.seed}, written as a dataset")
    print(f"{'style':>13} {'s/scene wall':>12} {'s/scene cpu':>12} {'cpu/classic':>11}  drawn")
    for key, (wall, cpu, drawn) in rows.items():
        print(f"{key:>13} {wall:>12.3f} {cpu:>12.3f} {cpu / base:>11.2f}  {', '.join(drawn)}")


if __name__ == "__main__":
    main()
