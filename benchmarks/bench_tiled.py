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

The seams part compares tiled and untiled perception on 1024² VALIDATION scenes (seeds
100000-, the range of data/val, rendered at 1024²), not test scenes: its numbers choose
the default overlap and margin.

    .venv/bin/python benchmarks/bench_tiled.py                    # every part
    .venv/bin/python benchmarks/bench_tiled.py --parts memory --sizes 4096,8192
    .venv/bin/python benchmarks/bench_tiled.py --parts scaling,workers,seams,coarse
    .venv/bin/python benchmarks/bench_tiled.py --parts tilecost,survey --repeat 1

Issue 32's survey (`--parts survey`): a 4096² mosaic of 16 distinct held-out 1024² cities
(seeds 200000-200015) against the first of them alone, both through `skyroute plan` at the
defaults: time per pixel (goal ≤ 1.2 ×) and `--workers 2` against 1 (goal ≥ 1.5 ×).
`--parts tilecost` measures what the default tile side is chosen on, on a validation scene.

Goals (issue 15): peak ≤ 2 GB at 4096² and ≤ 3 GB at 8192² with the default settings;
time per pixel at 4096² ≤ 1.2 × that at 1024²; --workers 2 ≥ 1.5 × faster than 1; on 1024²
images the tiled cost map matches the untiled one within the tolerance of docs/pipeline.md
and route costs agree within 0.5 % (both measures: see `part_seams`).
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

from machine import describe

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
    table("Peak memory, `skyroute plan IMAGE --start … --goal … --snap` (defaults: auto, "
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


def part_workers(tmp: Path, side: int, repeat: int = 3) -> None:
    """`--workers 1` against `--workers 2`, in `repeat` interleaved pairs (1, 2, 2, 1, 1, 2,
    …) so that a slow spell of the shared machine falls on both settings; the speed-up is
    the ratio of the median wall times, each pair's ratio beside it."""
    img = make_mosaic(side, tmp)
    runs: dict[int, list] = {1: [], 2: []}
    for k in range(repeat):
        for n in ((1, 2) if k % 2 == 0 else (2, 1)):
            r = plan(img, side, tmp / f"workers{n}-{k}", "--workers", str(n))
            runs[n].append((r["wall"], r["summary"]["timings_s"]["segment"], r["cpu"]))
    rows, med = [], {}
    for n in (1, 2):
        w, sg, cpu = (np.array([x[i] for x in runs[n]]) for i in range(3))
        med[n] = (np.median(w), np.median(sg))
        rows.append([n, ", ".join(f"{v:.1f}" for v in w), f"{med[n][0]:.1f}",
                     ", ".join(f"{v:.1f}" for v in sg), f"{med[n][1]:.1f}",
                     ", ".join(f"{v:.0f}" for v in cpu)])
    pairs = [(a[0] / b[0], a[1] / b[1]) for a, b in zip(runs[1], runs[2], strict=True)]
    rows.append(["speed-up 2 vs 1", "pairs: " + ", ".join(f"{v[0]:.2f}" for v in pairs),
                 f"**{med[1][0] / med[2][0]:.2f}**",
                 "pairs: " + ", ".join(f"{v[1]:.2f}" for v in pairs),
                 f"**{med[1][1] / med[2][1]:.2f}**", ""])
    table(f"`plan --workers N` on {side}², {repeat} interleaved pairs (goal: ≥ 1.5 × with 2 "
          f"workers on 2 cores; load average at the end {os.getloadavg()[0]:.1f})",
          ["workers", "wall s", "median", "segment s", "median", "CPU s"], rows)


#: The survey of issue 32: sixteen distinct held-out cities in a 4x4 mosaic.
SURVEY_SEEDS = tuple(range(200000, 200016))
#: Tile sides whose per-pixel cost `part_tilecost` measures (validation scene).
TILE_SIDES = (512, 640, 768, 1024)


def make_survey(folder: Path) -> tuple[Path, Path]:
    """A 4096² GeoTIFF of 16 distinct 1024² test cities (`SURVEY_SEEDS`, row-major) and
    the first of them alone as a PNG: the survey and its one photo."""
    import rasterio
    from affine import Affine

    from skyroute.io.images import write_png
    from skyroute.world import make_scene

    path, one = folder / "survey4096.tif", folder / "survey-one.png"
    if path.exists() and one.exists():
        return path, one
    with rasterio.open(path, "w", driver="GTiff", height=4096, width=4096, count=3,
                       dtype="uint8", crs="EPSG:32633", tiled=True, blockxsize=256,
                       blockysize=256, transform=Affine(0.25, 0, 500000, 0, -0.25, 4e6)) as d:
        from rasterio.windows import Window

        for i in range(4):
            row = [make_scene(SURVEY_SEEDS[4 * i + j], size=1024).image for j in range(4)]
            if i == 0:
                write_png(one, row[0])
            d.write(np.transpose(np.concatenate(row, axis=1), (2, 0, 1)),
                    window=Window(0, 1024 * i, 4096, 1024))
    return path, one


def part_survey(tmp: Path, repeat: int) -> None:
    """Issue 32's survey: `skyroute plan` at the defaults on the 4096² mosaic of 16
    held-out cities against one of them (in memory, its own defaults), per pixel; and
    `--workers 2` against `--workers 1` on the mosaic, in interleaved pairs. Wall and CPU
    time (the whole process tree) both: on a shared machine wall time measures the
    neighbours as well."""
    survey, one = make_survey(tmp)
    rows, per = [], {}
    for name, img, side in (("one photo", one, 1024), ("survey", survey, 4096)):
        runs = [plan(img, side, tmp / f"survey-{side}-{k}") for k in range(repeat)]
        wall = float(np.median([r["wall"] for r in runs]))
        cpu = float(np.median([r["cpu"] for r in runs]))
        per[side] = (wall / side**2, cpu / side**2)
        tiled = runs[0]["summary"]["inputs"].get("tiled") or {}
        rows.append([f"{name}, {side}²", f"{wall:.1f}", f"{1e6 * per[side][0]:.2f}",
                     f"{cpu:.0f}", f"{1e6 * per[side][1]:.2f}",
                     tiled.get("tile", "in memory"), tiled.get("workers", "")])
    rows.append(["ratio survey / one photo (goal ≤ 1.2)", "",
                 f"**{per[4096][0] / per[1024][0]:.2f}**", "",
                 f"{per[4096][1] / per[1024][1]:.2f}", "", ""])
    table(f"Time per pixel, `plan` at the defaults, median of {repeat} (load average "
          f"{os.getloadavg()[0]:.1f})",
          ["image", "wall s", "wall µs/px", "CPU s", "CPU µs/px", "tile", "workers"], rows)
    runs: dict[int, list] = {1: [], 2: []}
    for k in range(repeat):
        for n in ((1, 2) if k % 2 == 0 else (2, 1)):
            runs[n].append(plan(survey, 4096, tmp / f"survey-w{n}-{k}", "--workers", str(n)))
    med = {n: float(np.median([r["wall"] for r in runs[n]])) for n in (1, 2)}
    rows = [[n, ", ".join(f"{r['wall']:.0f}" for r in runs[n]), f"{med[n]:.0f}",
             ", ".join(f"{r['cpu']:.0f}" for r in runs[n])] for n in (1, 2)]
    rows.append(["speed-up 2 vs 1 (goal ≥ 1.5)", "", f"**{med[1] / med[2]:.2f}**", ""])
    table(f"`plan --workers N` on the 4096² survey, {repeat} interleaved pairs (load average "
          f"{os.getloadavg()[0]:.1f})", ["workers", "wall s", "median", "CPU s"], rows)


def part_tilecost(sides: tuple[int, ...] = TILE_SIDES, seed: int = 100000) -> None:
    """CPU seconds per pixel of one tile's perception (amodal, 20 samples, one thread) at
    each tile side, on a 1024² VALIDATION scene, times the network pixels per photo pixel
    of a 4096² image at the default overlap: what the default tile is chosen on. CPU time,
    not wall time: it is what a busy machine disturbs least."""
    import numba

    from skyroute.perception.tiles import OVERLAP
    from skyroute.pipeline import load_models
    from skyroute.tiled.perceive import network_pixels
    from skyroute.tiled.task import tile_prediction
    from skyroute.world import make_scene

    numba.set_num_threads(1)
    models = load_models("none", amodal=True, threads=1)
    img = make_scene(seed, size=1024).image
    tile_prediction(models, img[:256, :256], "amodal", 20, 0, (0, 0), 0.25, (128.0, 128.0))
    rows = []
    for side in sides:
        px = np.ascontiguousarray(img[:side, :side])
        cpu = []
        for _ in range(2):
            t = time.process_time()
            tile_prediction(models, px, "amodal", 20, 0, (0, 0), 0.25, (side / 2, side / 2))
            cpu.append(time.process_time() - t)
        us = 1e6 * min(cpu) / side**2
        ratio = network_pixels((4096, 4096), side, OVERLAP)
        rows.append([side, f"{us:.2f}", f"{ratio:.2f}", f"{us * ratio:.2f}"])
    table(f"One tile's CPU cost (validation seed {seed}, amodal, 20 samples, 1 thread; "
          f"load average {os.getloadavg()[0]:.1f})",
          ["tile", "CPU µs per tile pixel", "tile pixels per photo pixel at 4096²",
           "CPU µs per photo pixel"], rows)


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


VAL_SEEDS = tuple(range(100000, 100040))


def _seam_gaps(base: np.ndarray, cost: np.ndarray, ends: list) -> tuple[list, list]:
    """Per route: (i) |optimal cost on `cost` / optimal cost on `base` − 1|; (ii) the route
    planned on `cost`, costed on `base`, over the optimum on `base`, − 1 (≥ 0)."""
    from skyroute import planning

    opt, route_gap = [], []
    for a, b in ends:
        best = planning.plan_path(base, a, b).cost
        p = planning.plan_path(cost, a, b)
        opt.append(abs(p.cost / best - 1.0))
        route_gap.append(planning.route_cost(p.cells, base) / best - 1.0)
    return opt, route_gap


def _blended(tiles: list, shape: tuple[int, int], tile: int, overlap: int, margin: int):
    """The tiled path's blend (`perceive._blend`, `_finish`) of tile results in memory-mapped
    scratch arrays: a prediction-like object with mean probs, labels and U."""
    from types import SimpleNamespace

    from skyroute.classes import NUM_CLASSES
    from skyroute.tiled import perceive as tp
    from skyroute.tiled.store import Scratch

    h, w = shape
    with Scratch() as s:
        for name, shp in (("probs", (h, NUM_CLASSES, w)), ("u", (h, w)), ("mi", (h, w)),
                          ("mask_sum", (h, w))):
            s.create(name, shp, np.float32)
        for win, res in tiles:
            tp._blend(s, win, res, overlap, margin)
        tp._finish(s, shape, tile, overlap, "raw", margin)
        pred = SimpleNamespace(mean_probs=np.array(s.full("probs")).transpose(1, 0, 2),
                               labels=np.array(s.full("labels")),
                               uncertainty=np.array(s.full("u")))
    return SimpleNamespace(prediction=pred)


def part_seams(tmp: Path, scenes: int, pairs: int, overlaps: list[int], margins: list[int],
               samples: int = 20) -> None:
    """Tiled against untiled perception of the same 1024² VALIDATION photos (seeds from
    100000; the untiled pass is what `plan` does in memory: one 1024² tile). Dropout is
    keyed to absolute cells, so both draw the same masks and differ only where a tile's
    network saw its border instead of the image. Tiles run in this process
    (`tiled.task.tile_prediction`, what a Dask worker runs); each overlap's tiles are
    blended once per margin. Beside them, the MC floor: untiled with another seed."""
    from skyroute.perception.network import image_centre
    from skyroute.pipeline import load_models, perceive, risk_cost
    from skyroute.tiled.perceive import TILE, tile_grid, tile_nadir
    from skyroute.tiled.task import tile_prediction
    from skyroute.world import make_scene

    models = load_models("none", amodal=True)
    rows, worst = [], {}
    for seed in VAL_SEEDS[:scenes]:
        image = make_scene(seed, size=1024).image
        shape = image.shape[:2]
        ref = perceive(image, models=models, seed=0, samples=samples)
        base = risk_cost(ref, 1000.0)
        fin = np.isfinite(base)
        ends = _pairs(base, ref.prediction.labels, pairs, seed)
        settings = [("untiled, dropout seed 1", perceive(image, models=models, seed=1,
                                                         samples=samples))]
        for ov in overlaps:
            t = time.perf_counter()
            # the photo's nadir (its centre) in each tile's pixels, as `plan --tiled` gives a
            # non-georeferenced photo and as the untiled pass sees it
            tiles = [(win, tile_prediction(models, image[win.r0:win.r1, win.c0:win.c1],
                                           "amodal", samples, 0, (win.r0, win.c0), None,
                                           tile_nadir(image_centre(shape), win)))
                     for win in tile_grid(shape, TILE, ov)]
            print(f"  scene {seed}, overlap {ov}: {len(tiles)} tiles in "
                  f"{time.perf_counter() - t:.0f} s", file=sys.stderr)
            settings += [(f"tiled, overlap {ov}, margin {m}",
                          _blended(tiles, shape, TILE, ov, m))
                         for m in margins if m <= ov // 2]
        for name, p in settings:
            c = risk_cost(p, 1000.0)
            both = fin & np.isfinite(c)
            rel = np.abs(c[both] - base[both]) / base[both]
            opt, route = _seam_gaps(base, c, ends)
            w = worst.setdefault(name, [0.0, 0.0, 0.0, 0.0, 0])
            w[0], w[1] = max(w[0], max(opt)), max(w[1], max(route))
            w[2] += sum(opt)
            w[3] += sum(route)
            w[4] += len(opt)
            same = float((np.asarray(p.prediction.labels) == ref.prediction.labels).mean())
            rows.append([seed, name, f"{np.median(rel):.5f}", f"{np.quantile(rel, 0.99):.4f}",
                         f"{np.quantile(rel, 0.999):.3f}",
                         f"{(np.isfinite(c) == fin).mean():.5f}", f"{same:.4f}",
                         f"{100 * np.mean(opt):.3f}", f"{100 * max(opt):.3f}",
                         f"{100 * np.mean(route):.3f}", f"{100 * max(route):.3f}"])
    table(f"Seams: tiled ({TILE}² tiles) against untiled perception of 1024² validation "
          f"photos ({samples} MC samples, keyed dropout), cost maps (expected cost, λ 1000) "
          f"and {pairs} random road-to-road routes per photo; (i) optimal cost on the tiled "
          "map vs on the untiled map; (ii) the tiled map's route costed on the untiled map "
          "vs the untiled optimum",
          ["scene", "compared with untiled (seed 0)", "median rel. cost diff", "99th pct",
           "99.9th pct", "same inf cells", "same labels", "(i) mean %", "(i) max %",
           "(ii) mean %", "(ii) max %"], rows)
    step = {ov: TILE - ov for ov in overlaps}
    table(f"Seams over all {scenes} scenes × {pairs} routes (goal: every route within 0.5 %); "
          "network pixels per image pixel on a large image = (tile / step)²",
          ["setting", "(i) mean %", "(i) worst %", "(ii) mean %", "(ii) worst %",
           "network px per px"],
          [[k, f"{100 * v[2] / v[4]:.3f}", f"**{100 * v[0]:.3f}**", f"{100 * v[3] / v[4]:.3f}",
            f"**{100 * v[1]:.3f}**",
            f"{(TILE / step[int(k.split()[2].rstrip(','))]) ** 2:.2f}" if k.startswith("tiled")
            else ""] for k, v in worst.items()])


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
    ap.add_argument("--parts", default="memory,scaling,workers,seams,coarse,tilecost,survey")
    ap.add_argument("--sizes", default="4096,8192", help="sides for the memory part")
    ap.add_argument("--big", type=int, default=4096, help="large side of the scaling part")
    ap.add_argument("--workers-side", type=int, default=2048)
    ap.add_argument("--repeat", type=int, default=3,
                    help="interleaved pairs of the workers part (1 vs 2 workers)")
    ap.add_argument("--scenes", type=int, default=3)
    ap.add_argument("--pairs", type=int, default=8)
    ap.add_argument("--seam-overlaps", default="128,192,224",
                    help="overlaps of the seam comparison")
    ap.add_argument("--seam-margins", default="0,32,64",
                    help="discarded margins of the seam comparison")
    ap.add_argument("--keep", default=None, help="folder for images and outputs (kept)")
    args = ap.parse_args()
    if args.repeat < 1:
        ap.error("--repeat must be at least 1")
    parts = args.parts.split(",")
    with tempfile.TemporaryDirectory(prefix="bench-tiled-") as t:
        tmp = Path(args.keep or t)
        tmp.mkdir(parents=True, exist_ok=True)
        print(f"machine: {describe()}")
        if "memory" in parts:
            part_memory(tmp, [int(s) for s in args.sizes.split(",")])
        if "scaling" in parts:
            part_scaling(tmp, args.big)
        if "workers" in parts:
            part_workers(tmp, args.workers_side, args.repeat)
        if "seams" in parts:
            part_seams(tmp, args.scenes, args.pairs,
                       [int(v) for v in args.seam_overlaps.split(",")],
                       [int(v) for v in args.seam_margins.split(",")])
        if "coarse" in parts:
            part_coarse(tmp, args.big, args.pairs)
        if "tilecost" in parts:
            part_tilecost()
        if "survey" in parts:
            part_survey(tmp, args.repeat)


if __name__ == "__main__":
    main()
