"""Survey-sized images on the tiled path (`skyroute plan` with tiles on Dask): peak memory,
linear scaling, workers, seams and the coarse-to-fine planner, each against a baseline
measured in the same run.

Images are mosaics of four held-out synthetic cities (1024² each, test seeds 200001-200004)
repeated to the size asked for, written as projected GeoTIFFs (so the windowed reader and
the georeferencing are exercised). Every `plan` runs as a user would run it, in a fresh
process; peak memory is the largest sum of the resident set sizes of the command and all
its descendants (Dask nanny and worker processes), sampled every 0.1 s, an upper bound for
"how much memory the job needed". CPU time (user + sys of the whole tree) is given beside
wall time: on a shared machine wall time measures the neighbours as much as the job.

    .venv/bin/python benchmarks/bench_tiled.py                    # every part
    .venv/bin/python benchmarks/bench_tiled.py --parts memory --sizes 4096,8192
    .venv/bin/python benchmarks/bench_tiled.py --parts scaling,workers,seams,coarse

Goals (issue 15): peak ≤ 2 GB at 4096² and ≤ 3 GB at 8192² with the default settings;
time per pixel at 4096² ≤ 1.2 × that at 1024²; --workers 2 ≥ 1.5 × faster than 1; on 1024²
images the tiled cost map matches the untiled one within the tolerance of docs/pipeline.md
and optimal route costs agree within 0.5 %.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

SEEDS = (200001, 200002, 200003, 200004)
#: start and goal as fractions of the side (on road after --snap)
ENDS = ((0.05, 0.05), (0.95, 0.95))


def skyroute_exe() -> list[str]:
    exe = Path(sys.executable).with_name("skyroute")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "skyroute.cli"]


def make_mosaic(side: int, folder: Path) -> Path:
    """A `side`² GeoTIFF (UTM 33N, 0.25 m) tiled from four 1024² cities, written by rows."""
    import rasterio
    from affine import Affine
    from rasterio.windows import Window

    from skyroute.world import make_scene

    path = folder / f"mosaic{side}.tif"
    if path.exists():
        return path
    tiles = [make_scene(s, size=1024).image for s in SEEDS]
    with rasterio.open(path, "w", driver="GTiff", height=side, width=side, count=3,
                       dtype="uint8", crs="EPSG:32633", tiled=True, blockxsize=256,
                       blockysize=256, transform=Affine(0.25, 0, 500000, 0, -0.25, 4e6)) as d:
        for i in range(0, side, 1024):
            row = np.concatenate([tiles[(i // 1024 + j // 1024) % 4][: side - i, : side - j]
                                  for j in range(0, side, 1024)], axis=1)
            d.write(np.transpose(row, (2, 0, 1)), window=Window(0, i, side, row.shape[0]))
    return path


def run_measured(cmd: list[str]) -> dict:
    """Run a command; its wall time, CPU time and peak tree RSS (sampled), and summary."""
    import resource

    import psutil

    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    root = psutil.Process(proc.pid)
    peak, stop = [0], threading.Event()

    def sample() -> None:
        while not stop.is_set():
            try:
                procs = [root, *root.children(recursive=True)]
            except psutil.Error:
                break
            total = 0
            for p in procs:
                try:
                    total += p.memory_info().rss
                except psutil.Error:
                    pass
            peak[0] = max(peak[0], total)
            stop.wait(0.1)

    th = threading.Thread(target=sample, daemon=True)
    th.start()
    out, err = proc.communicate()
    wall = time.perf_counter() - t
    stop.set()
    th.join()
    after = resource.getrusage(resource.RUSAGE_CHILDREN)  # the whole tree, each once
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({proc.returncode}): {err[-2000:]}")
    return {"wall": wall, "peak_gb": peak[0] / 1e9, "cpu": cpu, "stdout": out}


def plan(image: Path, side: int, out: Path, *extra: str) -> dict:
    """`skyroute plan` on a mosaic, measured; with --keep, a finished measurement of the
    same command is read back instead of rerun (parts share the default 4096² run)."""
    (r0, c0), (r1, c1) = ENDS
    cmd = [*skyroute_exe(), "plan", str(image), "--start", f"{int(r0 * side)},{int(c0 * side)}",
           "--goal", f"{int(r1 * side)},{int(c1 * side)}", "--snap", "--quiet",
           "--out", str(out), *extra]
    record = out.with_name(out.name + ".measured.json")
    if record.exists() and json.loads(record.read_text()).get("cmd") == cmd:
        return json.loads(record.read_text())
    res = run_measured(cmd)
    res["summary"] = json.loads((out / "summary.json").read_text())
    res["cmd"] = cmd
    record.write_text(json.dumps(res))
    return res


def table(title: str, head: list[str], rows: list[list]) -> None:
    print(f"\n{title}\n")
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for r in rows:
        print("| " + " | ".join(f"{v:.3g}" if isinstance(v, float) else str(v) for v in r)
              + " |")
    sys.stdout.flush()


def part_memory(tmp: Path, sizes: list[int]) -> None:
    rows = []
    for side in sizes:
        img = make_mosaic(side, tmp)
        r = plan(img, side, tmp / f"mem{side}")
        t = r["summary"]["timings_s"]
        goal = 2.0 if side <= 4096 else 3.0
        rows.append([f"{side}²", f"{r['peak_gb']:.2f}", f"≤ {goal:g}",
                     "yes" if r["peak_gb"] <= goal else "NO", f"{r['wall']:.0f}",
                     f"{r['cpu']:.0f}", f"{t['segment']:.0f}", f"{t['plan']:.1f}",
                     r["summary"]["inputs"]["tiled"]["workers"]])
    table("Peak memory, `skyroute plan IMAGE --start … --goal … --snap` (defaults: amodal, "
          "20 samples, tiles 512, one worker per core, exact planner)",
          ["image", "peak RSS GB (tree)", "goal", "met", "wall s", "CPU s", "segment s",
           "plan s", "workers"], rows)


def part_scaling(tmp: Path, big: int) -> None:
    rows, per = [], {}
    for side in (1024, big):
        img = make_mosaic(side, tmp)
        # the large image takes the tiled path by default: the memory part's run is reused
        r = plan(img, side, tmp / f"mem{side}") if side * side > 2048 * 2048 else \
            plan(img, side, tmp / f"scale{side}", "--tiled")
        px = side * side
        per[side] = (r["wall"] / px, r["cpu"] / px,
                     r["summary"]["timings_s"]["segment"] / px)
        rows.append([f"{side}²", f"{r['wall']:.1f}", f"{1e6 * per[side][0]:.2f}",
                     f"{1e6 * per[side][1]:.2f}", f"{1e6 * per[side][2]:.2f}"])
    ratio = [per[big][i] / per[1024][i] for i in range(3)]
    rows.append([f"ratio {big}² / 1024²", "", f"**{ratio[0]:.2f}**", f"**{ratio[1]:.2f}**",
                 f"{ratio[2]:.2f}"])
    table(f"Time per pixel, `plan --tiled` at 1024² and {big}² (goal: ratio ≤ 1.2)",
          ["image", "wall s", "wall µs/px", "CPU µs/px", "segment µs/px"], rows)


def part_workers(tmp: Path, side: int) -> None:
    img = make_mosaic(side, tmp)
    rows, walls = [], {}
    for n in (1, 2):
        r = plan(img, side, tmp / f"workers{n}", "--workers", str(n))
        walls[n] = (r["wall"], r["summary"]["timings_s"]["segment"])
        rows.append([n, f"{r['wall']:.1f}", f"{walls[n][1]:.1f}", f"{r['cpu']:.0f}"])
    rows.append(["speed-up 2 vs 1", f"**{walls[1][0] / walls[2][0]:.2f}**",
                 f"**{walls[1][1] / walls[2][1]:.2f}**", ""])
    table(f"`plan --workers N` on {side}² (goal: ≥ 1.5 × with 2 workers on 2 cores; load "
          f"average at start {os.getloadavg()[0]:.1f})",
          ["workers", "wall s", "segment s", "CPU s"], rows)


def _pairs(cost: np.ndarray, labels: np.ndarray, count: int, seed: int) -> list:
    from skyroute.classes import navigable

    rr, cc = np.nonzero(navigable()[labels] & np.isfinite(cost))
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < count:
        i, j = rng.integers(len(rr), size=2)
        a, b = (int(rr[i]), int(cc[i])), (int(rr[j]), int(cc[j]))
        if abs(a[0] - b[0]) + abs(a[1] - b[1]) > cost.shape[0] // 2:
            out.append((a, b))
    return out


def _seam_rows(image, ref, other, tiled, pairs: int, seed: int, what: str) -> tuple[list, float]:
    """Cost maps (expected cost, λ 1000) and optimal route costs of `tiled` and `other`
    against `ref` on one photo."""
    from skyroute import planning
    from skyroute.pipeline import risk_cost

    base = risk_cost(ref, 1000.0)
    fin = np.isfinite(base)
    ends = _pairs(base, ref.prediction.labels, pairs, seed)
    rows, worst = [], 0.0
    for name, p in (("tiled", tiled), ("untiled, dropout seed 1", other)):
        if p is None:
            continue
        c = risk_cost(p, 1000.0)
        both = fin & np.isfinite(c)
        rel = np.abs(c[both] - base[both]) / base[both]
        gaps = [abs(planning.plan_path(c, a, b).cost / planning.plan_path(base, a, b).cost - 1)
                for a, b in ends]
        if name == "tiled":
            worst = max(gaps)
        same = float((np.asarray(p.prediction.labels) == ref.prediction.labels).mean())
        rows.append([seed, what, name, f"{np.median(rel):.5f}", f"{np.quantile(rel, 0.99):.4f}",
                     f"{np.quantile(rel, 0.999):.3f}", f"{(np.isfinite(c) == fin).mean():.5f}",
                     f"{same:.4f}", f"{100 * np.mean(gaps):.3f}", f"{100 * max(gaps):.3f}"])
    return rows, worst


def _tiled_in(image, client, *, samples: int, overlap: int):
    from skyroute.tiled.perceive import perceive_tiled
    from skyroute.tiled.store import Scratch

    scratch = Scratch().__enter__()
    scratch.create("image", image.shape, np.uint8)
    m = scratch.rows("image", 0, image.shape[0], write=True)
    m[:] = image
    del m
    out = perceive_tiled(scratch, image.shape[:2], client, mode="amodal", samples=samples,
                         seed=0, overlap=overlap)
    return out, scratch


def part_seams(tmp: Path, scenes: int, pairs: int, overlaps: list[int],
               settings: tuple[str, ...] = ("mc", "det")) -> None:
    """Tiled vs untiled perception of the same 1024² photos (one 1024² pass: what `plan`
    does in memory). Two settings: (a) as shipped (20 MC samples), beside the floor that
    MC sampling alone gives (untiled with another dropout seed); (b) dropout switched off
    (one deterministic pass; a benchmark-only patch of `network.dropout` in this process,
    tiles on in-process Dask workers), which leaves nothing but the seams."""
    from distributed import Client, LocalCluster

    from skyroute.perception import network
    from skyroute.pipeline import load_models, perceive
    from skyroute.tiled.perceive import OVERLAP, dask_client
    from skyroute.world import make_scene

    images = {seed: make_scene(seed, size=1024).image for seed in SEEDS[:scenes]}
    models = load_models("none", amodal=True)
    rows, worst = [], {}
    with dask_client(2) as client:  # (a) as shipped, worker processes
        for seed, image in images.items() if "mc" in settings else ():
            tiled, scratch = _tiled_in(image, client, samples=20, overlap=OVERLAP)
            r, wgap = _seam_rows(image, perceive(image, models=models, seed=0),
                                 perceive(image, models=models, seed=1), tiled, pairs, seed,
                                 f"MC n=20, overlap {OVERLAP}")
            scratch.close()
            rows += r
            worst["MC"] = max(worst.get("MC", 0.0), wgap)
    keep = network.dropout
    if "det" not in settings:
        overlaps = []
    network.dropout = lambda x, p, generator: x  # (b): no dropout anywhere in this process
    try:
        with LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                          dashboard_address="127.0.0.1:0") as cluster, Client(cluster) as client:
            for seed, image in images.items():
                ref = perceive(image, models=models, seed=0, samples=1)
                for ov in overlaps:
                    tiled, scratch = _tiled_in(image, client, samples=1, overlap=ov)
                    r, wgap = _seam_rows(image, ref, None, tiled, pairs, seed,
                                         f"no dropout, overlap {ov}")
                    scratch.close()
                    rows += r
                    worst[ov] = max(worst.get(ov, 0.0), wgap)
    finally:
        network.dropout = keep
    table("Seams: tiled (512² tiles) against untiled perception of 1024² photos, cost maps "
          f"(expected cost, λ 1000) and optimal route costs of {pairs} random road-to-road "
          "pairs per photo (goal: route costs within 0.5 %); worst tiled route gap: "
          + ", ".join(f"{k}: {100 * v:.3f} %" for k, v in worst.items()),
          ["scene", "setting", "compared with untiled", "median rel. cost diff", "99th pct",
           "99.9th pct", "same inf cells", "same labels", "mean route gap %",
           "max route gap %"], rows)


def part_coarse(tmp: Path, side: int, pairs: int) -> None:
    """Coarse-to-fine against the exact planner on the cost map of a tiled run."""
    import rasterio

    from skyroute import planning
    from skyroute.tiled.plan import plan_coarse_to_fine

    src = tmp / f"mem{side}" / "costmap.tif"
    if not src.exists():
        plan(make_mosaic(side, tmp), side, tmp / f"mem{side}")
    with rasterio.open(src) as d:
        cost = d.read(1).astype(np.float64)
    labels = np.zeros(cost.shape, np.uint8)  # any enterable cell may be an end here
    ends = _pairs(cost, labels, pairs, 0)
    exact, t_exact = [], 0.0
    for a, b in ends:
        t = time.perf_counter()
        exact.append(planning.plan_path(cost, a, b).cost)
        t_exact += time.perf_counter() - t
    rows = []
    for factor in (4, 8, 16):
        gaps, t_coarse = [], 0.0
        for (a, b), best in zip(ends, exact, strict=True):
            t = time.perf_counter()
            approx = plan_coarse_to_fine(cost, a, b, factor=factor)
            t_coarse += time.perf_counter() - t
            gaps.append(approx.cost / best - 1.0)
        rows.append([factor, f"{100 * np.mean(gaps):.2f}", f"{100 * np.max(gaps):.2f}",
                     f"{t_exact / pairs:.2f}", f"{t_coarse / pairs:.2f}"])
    table(f"Coarse-to-fine (`--coarse F`) against the exact planner on a {side}² risk cost "
          f"map, {pairs} random pairs (optimality gap = cost / optimal − 1)",
          ["F", "mean gap %", "max gap %", "exact s/route", "coarse-to-fine s/route"], rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--parts", default="memory,scaling,workers,seams,coarse")
    ap.add_argument("--sizes", default="4096,8192", help="sides for the memory part")
    ap.add_argument("--big", type=int, default=4096, help="large side of the scaling part")
    ap.add_argument("--workers-side", type=int, default=2048)
    ap.add_argument("--scenes", type=int, default=3)
    ap.add_argument("--pairs", type=int, default=10)
    ap.add_argument("--seam-overlaps", default="64,128",
                    help="overlaps of the deterministic seam comparison")
    ap.add_argument("--seam-settings", default="mc,det",
                    help="mc: as shipped, with the MC floor; det: dropout off")
    ap.add_argument("--keep", default=None, help="folder for images and outputs (kept)")
    args = ap.parse_args()
    parts = args.parts.split(",")
    with tempfile.TemporaryDirectory(prefix="bench-tiled-") as t:
        tmp = Path(args.keep or t)
        tmp.mkdir(parents=True, exist_ok=True)
        print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}")
        if "memory" in parts:
            part_memory(tmp, [int(s) for s in args.sizes.split(",")])
        if "scaling" in parts:
            part_scaling(tmp, args.big)
        if "workers" in parts:
            part_workers(tmp, args.workers_side)
        if "seams" in parts:
            part_seams(tmp, args.scenes, args.pairs,
                       [int(v) for v in args.seam_overlaps.split(",")],
                       tuple(args.seam_settings.split(",")))
        if "coarse" in parts:
            part_coarse(tmp, args.big, args.pairs)


if __name__ == "__main__":
    main()
