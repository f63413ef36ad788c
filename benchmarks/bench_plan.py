"""Wall time of `skyroute plan` on a 512² drone photo, from the shell, start-up included.

Renders a held-out synthetic city (test seeds), writes it as a PNG, runs the command as a
user would (a fresh process each time) and prints the per-stage breakdown that the command
records in summary.json, plus what start-up (interpreter, CLI, imports) costs. Goal: ≤ 5 s
with the default pipeline.

    .venv/bin/python benchmarks/bench_plan.py [--runs 3] [--size 512] [--inpaint pconv]
    .venv/bin/python benchmarks/bench_plan.py --sweep-lambda   # regret per λ (validation)
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def skyroute_exe() -> list[str]:
    exe = Path(sys.executable).with_name("skyroute")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "skyroute.cli"]


def timed(cmd: list[str]) -> float:
    t = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t


def timed_end(cmd: list[str]) -> tuple[float, float, float]:
    """Wall seconds of a command, the Unix time it ended, and its CPU seconds (user+sys):
    on a busy machine wall time mostly measures the others; CPU time much less so."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    wall, end = time.perf_counter() - t, time.time()
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, end, cpu


def sweep_lambda(seeds: list[int], lams: list[float], size: int, samples: int) -> None:
    """Mean regret, surprise and off-road share per λ, with and without inpainting, on
    `seeds` (use validation seeds, 100000-199999, to choose a default)."""
    import itertools

    import numpy as np

    from skyroute.pipeline import load_models, perceive, plan_routes
    from skyroute.pipeline_commands import pick_points, score_routes
    from skyroute.world import make_scene

    models = load_models("pconv")
    agg: dict = {}
    for seed in seeds:
        scene = make_scene(seed, size)
        pairs = list(itertools.combinations(pick_points(scene, 5, seed), 2))
        for inp in ("none", "pconv"):
            p = perceive(scene.image, inpainter=inp, samples=samples, seed=seed,
                         camera=scene.camera, models=models)
            for r in score_routes(plan_routes(p, pairs, lams), scene):
                agg.setdefault((inp, r["lam"]), []).append(
                    (r["regret"], r["surprise"], r["offroad"]))
    print(f"# seeds {seeds}, {size}x{size}, {samples} MC samples, 10 pairs per seed")
    print("| image | λ | mean regret | median regret | surprise | off-road |")
    print("|---|---|---|---|---|---|")
    for (inp, lam), v in sorted(agg.items()):
        v = np.array(v)
        print(f"| {inp} | {lam:g} | {v[:, 0].mean():.3f} | {np.median(v[:, 0]):.3f} "
              f"| {v[:, 1].mean():.3f} | {100 * v[:, 2].mean():.1f}% |")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sweep-lambda", action="store_true",
                    help="instead of timing: regret per lambda on validation seeds")
    ap.add_argument("--sweep-seeds", default="100010,100020,100030,100040")
    ap.add_argument("--sweep-lams", default="0,10,100,300,1000,3000,10000")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("--seed", type=int, default=200_000)
    ap.add_argument("--inpaint", default="pconv")
    ap.add_argument("--samples", type=int, default=20)
    args = ap.parse_args()
    if args.sweep_lambda:
        os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
        sweep_lambda([int(v) for v in args.sweep_seeds.split(",")],
                     [float(v) for v in args.sweep_lams.split(",")], args.size, args.samples)
        return 0

    from skyroute.io.images import write_png
    from skyroute.pipeline_commands import pick_points
    from skyroute.world import make_scene

    scene = make_scene(args.seed, args.size)
    a, b = pick_points(scene, 2, args.seed)
    tmp = Path(tempfile.mkdtemp(prefix="bench_plan_"))
    try:
        img = tmp / "photo.png"
        write_png(img, scene.image)
        cmd = [*skyroute_exe(), "plan", str(img), "--start", f"{a[0]},{a[1]}",
               "--goal", f"{b[0]},{b[1]}", "--inpaint", args.inpaint,
               "--samples", str(args.samples), "--quiet"]
        print(f"# skyroute plan on a {args.size}x{args.size} image (seed {args.seed}), "
              f"{args.samples} MC samples, inpaint {args.inpaint}; {os.cpu_count()} CPUs, "
              f"load average {os.getloadavg()[0]:.1f}")
        print("# " + " ".join(Path(c).name if i == 0 else c for i, c in enumerate(cmd)))
        timed([*cmd, "--out", str(tmp / "warm")])  # numba and torch caches, page cache
        walls, stages, exits, cpus = [], [], [], []
        for i in range(args.runs):
            out = tmp / f"run{i}"
            wall, end, cpu = timed_end([*cmd, "--out", str(out)])
            cpus.append(cpu)
            summary = json.loads((out / "summary.json").read_text())
            walls.append(wall)
            stages.append(summary["timings_s"])
            exits.append(end - summary["written_at_unix"])
        t_torch = statistics.median(timed([sys.executable, "-c", "import torch"])
                                    for _ in range(args.runs))
        t_help = statistics.median(timed([*skyroute_exe(), "--help"]) for _ in range(args.runs))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    names = list(dict.fromkeys(k for s in stages for k in s))
    print(f"\n{'stage':<22}{'median s':>10}{'min s':>9}{'max s':>9}")
    for k in names:
        v = [s.get(k, 0.0) for s in stages]
        label = "in-process total" if k == "total_in_process" else k
        print(f"{label:<22}{statistics.median(v):>10.3f}{min(v):>9.3f}{max(v):>9.3f}")
    startup = [w - s["total_in_process"] - x
               for w, s, x in zip(walls, stages, exits, strict=True)]
    print(f"{'start-up (interp+CLI)':<22}{statistics.median(startup):>10.3f}"
          f"{min(startup):>9.3f}{max(startup):>9.3f}")
    print(f"{'exit (teardown)':<22}{statistics.median(exits):>10.3f}"
          f"{min(exits):>9.3f}{max(exits):>9.3f}")
    print(f"{'WALL (shell)':<22}{statistics.median(walls):>10.3f}{min(walls):>9.3f}"
          f"{max(walls):>9.3f}")
    print(f"{'CPU (user+sys)':<22}{statistics.median(cpus):>10.3f}{min(cpus):>9.3f}"
          f"{max(cpus):>9.3f}")
    print(f"\nfor reference: `python -c 'import torch'` {t_torch:.2f} s, "
          f"`skyroute --help` {t_help:.2f} s")
    med = statistics.median(walls)
    print(f"goal <= 5 s wall: {'met' if med <= 5.0 else 'NOT met'} (median {med:.2f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
