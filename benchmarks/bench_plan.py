"""Wall time of `skyroute plan` on a 512² drone photo, from the shell, start-up included.

Renders a held-out synthetic city (test seeds), writes it as a PNG, runs the command as a
user would (a fresh process each time) and prints the per-stage breakdown that the command
records in summary.json, plus what start-up (interpreter, CLI, imports) costs, for each
perception mode in the same run, with the ratio to the paper's pipeline (inpaint, the
default before the amodal network). Goal: ≤ 3 s wall with the default (auto, which runs
the amodal network on this synthetic photo) at n = 20.

    .venv/bin/python benchmarks/bench_plan.py [--runs 3] [--size 512] [--perceptions auto,inpaint]

On a photo of your own (`--photo FILE --start R,C --goal R,C`), e.g. a real one, where auto
runs raw: `--perceptions auto,raw` shows what auto's decision costs (one trunk pass for
both, `Segmenter.trunk_pass`).

Against another revision (`--against DIR`, a checkout such as `git worktree add
/tmp/before 3057f3f`): the first mode is also timed with DIR's code and weights
(`PYTHONPATH=DIR/src`), and every command's runs are interleaved, one run of each in turn,
so that a slow spell of the machine falls on all of them alike.

(Regret per λ and risk measure, formerly `--sweep-lambda` here, is `skyroute evaluate
perception` on validation seeds.)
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

from machine import describe


def skyroute_exe() -> list[str]:
    exe = Path(sys.executable).with_name("skyroute")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "skyroute.cli"]


def timed(cmd: list[str], env: dict | None = None) -> float:
    t = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, env=env)
    return time.perf_counter() - t


def timed_end(cmd: list[str], env: dict | None = None) -> tuple[float, float, float]:
    """Wall seconds of a command, the Unix time it ended, and its CPU seconds (user+sys):
    on a busy machine wall time mostly measures the others; CPU time much less so."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, env=env)
    wall, end = time.perf_counter() - t, time.time()
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, end, cpu


def time_commands(cmds: list[tuple[list[str], dict | None]], tmp: Path, runs: int
                  ) -> list[dict]:
    """A warm run of each `(command, environment)`, then `runs` timed runs of each, one of
    each in turn: per command its walls, stages, exits and CPU times."""
    for cmd, env in cmds:  # numba and torch caches, page cache
        timed([*cmd, "--out", str(tmp / "warm")], env)
        shutil.rmtree(tmp / "warm", ignore_errors=True)
    results = [{"walls": [], "stages": [], "exits": [], "cpus": []} for _ in cmds]
    for i in range(runs):
        for (cmd, env), r in zip(cmds, results, strict=True):
            out = tmp / f"run{i}"
            wall, end, cpu = timed_end([*cmd, "--out", str(out)], env)
            summary = json.loads((out / "summary.json").read_text())
            r["cpus"].append(cpu)
            r["walls"].append(wall)
            r["stages"].append(summary["timings_s"])
            r["exits"].append(end - summary["written_at_unix"])
            shutil.rmtree(out, ignore_errors=True)
    return results


def print_stages(r: dict) -> None:
    stages, walls, exits, cpus = r["stages"], r["walls"], r["exits"], r["cpus"]
    names = list(dict.fromkeys(k for s in stages for k in s))
    print(f"{'stage':<22}{'median s':>10}{'min s':>9}{'max s':>9}")
    for k in names:
        v = [s.get(k, 0.0) for s in stages]
        label = "in-process total" if k == "total_in_process" else k
        print(f"{label:<22}{statistics.median(v):>10.3f}{min(v):>9.3f}{max(v):>9.3f}")
    startup = [w - s["total_in_process"] - x
               for w, s, x in zip(walls, stages, exits, strict=True)]
    for label, v in (("start-up (interp+CLI)", startup), ("exit (teardown)", exits),
                     ("WALL (shell)", walls), ("CPU (user+sys)", cpus)):
        print(f"{label:<22}{statistics.median(v):>10.3f}{min(v):>9.3f}{max(v):>9.3f}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("--seed", type=int, default=200_000)
    ap.add_argument("--perceptions", default="auto,inpaint",
                    help="modes to time (the first is held to the goal: the default); the "
                         "last one is the baseline of the ratio")
    ap.add_argument("--samples", type=int, default=20)
    ap.add_argument("--photo", help="time this photo instead of a rendered city")
    ap.add_argument("--start", help="R,C on --photo (default: near its top-left corner; "
                                    "both are snapped to a drivable cell)")
    ap.add_argument("--goal", help="R,C on --photo (default: near its bottom-right corner)")
    ap.add_argument("--against", metavar="DIR",
                    help="also time the first mode with the code and weights of DIR/src "
                         "(a checkout of another revision), interleaved")
    args = ap.parse_args()
    if args.against and not (Path(args.against) / "src" / "skyroute").is_dir():
        ap.error(f"--against {args.against}: no src/skyroute there")

    from skyroute.experiments.common import pick_points
    from skyroute.io.images import write_png
    from skyroute.world import make_scene

    modes = [m.strip() for m in args.perceptions.split(",") if m.strip()]
    tmp = Path(tempfile.mkdtemp(prefix="bench_plan_"))
    results = {}
    try:
        if args.photo:
            from skyroute.io.images import read_image

            img = Path(args.photo)
            h, w = read_image(img).shape[:2]
            a = tuple(int(v) for v in (args.start or f"{h // 10},{w // 10}").split(","))
            b = tuple(int(v) for v in (args.goal or f"{h - h // 10},{w - w // 10}").split(","))
            what = f"{img.name} ({w}x{h})"
        else:
            scene = make_scene(args.seed, args.size)
            a, b = pick_points(scene, 2, args.seed)
            img = tmp / "photo.png"
            write_png(img, scene.image)
            what = f"a {args.size}x{args.size} image (seed {args.seed})"
        print(f"# skyroute plan on {what}, {args.samples} MC samples; {describe()}")
        cmds = {mode: ([*skyroute_exe(), "plan", str(img), "--start", f"{a[0]},{a[1]}",
                        "--goal", f"{b[0]},{b[1]}", "--perception", mode,
                        "--samples", str(args.samples), "--quiet",
                        *(["--snap"] if args.photo else [])], None) for mode in modes}
        if args.against:
            src = str((Path(args.against) / "src").resolve())
            env = {**os.environ, "PYTHONPATH": src}
            cmds[f"{modes[0]} @ {args.against}"] = (cmds[modes[0]][0], env)
        for label, r in zip(cmds, time_commands(list(cmds.values()), tmp, args.runs),
                            strict=True):
            cmd = cmds[label][0]
            print("\n## " + ("" if label in modes else f"[{args.against}] ") + " ".join(
                Path(c).name if i == 0 else c for i, c in enumerate(cmd)))
            results[label] = r
            print_stages(r)
        t_torch = statistics.median(timed([sys.executable, "-c", "import torch"])
                                    for _ in range(args.runs))
        t_help = statistics.median(timed([*skyroute_exe(), "--help"]) for _ in range(args.runs))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    print(f"\nfor reference: `python -c 'import torch'` {t_torch:.2f} s, "
          f"`skyroute --help` {t_help:.2f} s")
    base = modes[-1]
    base_wall = statistics.median(results[base]["walls"])
    print(f"\n| perception | median wall s | ratio to {base} |")
    print("|---|---|---|")
    for mode in results:
        med = statistics.median(results[mode]["walls"])
        print(f"| {mode} | {med:.2f} | {med / base_wall:.2f} |")
    med = statistics.median(results[modes[0]]["walls"])
    if args.against:
        new, old = results[modes[0]], results[f"{modes[0]} @ {args.against}"]
        cpu = statistics.median(new["cpus"]) / statistics.median(old["cpus"])
        print(f"{modes[0]} against {args.against}: ratio "
              f"{med / statistics.median(old['walls']):.2f} (wall), {cpu:.2f} (CPU)")
    print(f"goal <= 3 s wall for {modes[0]}: {'met' if med <= 3.0 else 'NOT met'} "
          f"(median {med:.2f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
