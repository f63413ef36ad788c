"""Speed of `skyroute view`: time to first page and route query latency.

* Time to first page: from starting `skyroute view IMAGE --port 0 --no-browser` in a fresh
  process (as a user does) until GET / answers, then until the photo layer and a first
  route have come back. Baseline, in the same run: `skyroute plan` on the same image (the
  same perception, then one route and its files). Goals: page within 5 s at 512², 12 s at
  1024². Each is the median of `--repeat` runs, the two commands taking turns.
* Route latency: GET /api/route on a real uvicorn server at 1024², for 6 pairs of far-apart
  road points × 5 λ, against the same route through `skyroute.pipeline.route_on` called
  directly in this process (which builds the cost map every time). "after a λ change" is
  the first query at a new λ (cost map not cached yet: a slider move); "same λ" the others
  (a marker drag). Goal: median ≤ 0.3 s.
* Under load: 200 route queries, 20 at a time, at 1024² while 100 slow clients hold
  half-sent requests open (each sends the start of a request head and then nothing), against
  the same 200 queries with no slow client, in the same run. Goals: p95 ≤ 0.5 s, 0 errors.
  The 200 queries are 6 pairs of road points × 3 λ in turn, so most are repeats that the
  viewer's route cache answers; beside them, 200 queries that are all different (210 pairs
  of 21 points: every one a search), also with 100 slow clients. `--load-only` runs this
  part alone.

    .venv/bin/python benchmarks/bench_view.py [--sizes 512,1024] [--seed 200003] [--repeat 3]
        [--load-only]
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

LAMS = (0.0, 10.0, 1000.0, 10000.0, 100000.0)
LAYER_LAMS = (1.0, 100.0, 3000.0, 30000.0, 50000.0)  # not in LAMS: each builds its cost map
SKYROUTE = [sys.executable, "-m", "skyroute.cli"]


def get(url: str, timeout: float = 60.0) -> bytes:
    with urllib.request.urlopen(url, timeout=timeout) as r:
        return r.read()


def wait_get(url: str, deadline: float) -> bytes:
    while True:
        try:
            return get(url)
        except (ConnectionError, urllib.error.URLError):
            if time.monotonic() > deadline:
                raise
            time.sleep(0.02)


def first_page(image: Path, start, goal) -> dict[str, float]:
    """Seconds from launching `skyroute view` to the page, the photo and a first route."""
    t0 = time.perf_counter()
    proc = subprocess.Popen([*SKYROUTE, "view", str(image), "--port", "0", "--no-browser",
                             "--quiet"], stdout=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        if "viewer at " not in line:
            raise RuntimeError(f"skyroute view did not start: {line!r}")
        url = line.split("viewer at ")[1].split()[0]
        deadline = time.monotonic() + 120
        wait_get(url, deadline)
        out = {"page": time.perf_counter() - t0}
        get(url + "api/layers/photo.png")
        out["photo"] = time.perf_counter() - t0
        get(url + f"api/route?start={start[0]},{start[1]}&goal={goal[0]},{goal[1]}&snap=1")
        out["route"] = time.perf_counter() - t0
        return out
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=30)


def plan_wall(image: Path, start, goal) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        subprocess.run([*SKYROUTE, "plan", str(image), "--start", f"{start[0]},{start[1]}",
                        "--goal", f"{goal[0]},{goal[1]}", "--snap", "--quiet",
                        "--out", str(Path(tmp) / "o")], check=True)
        return time.perf_counter() - t


def latency(image: Path, pairs) -> dict[str, list[float]]:
    """Per-query seconds over HTTP and through `route_on`, at each λ for every pair."""
    from skyroute import pipeline
    from skyroute.cli import build_parser
    from skyroute.cli.options import parse_perception_options
    from skyroute.cli.view import build_viewer
    from skyroute.io.images import read_image
    from skyroute.web.app import create_app
    from skyroute.web.server import running

    opts = parse_perception_options(build_parser().parse_args(["view", str(image)]))
    viewer = build_viewer(read_image(image), None, opts, image_path=str(image))
    perception = viewer.perceptions[viewer.default_perception]
    for s, g in pairs[:1]:  # compile/load the planner's kernels before timing
        pipeline.route_on(perception, s, g, lam=1.0, snap=True)
    times: dict[str, list[float]] = {"cold": [], "warm": [], "direct": [], "layer": []}
    with running(create_app(viewer)) as url:
        for lam in LAYER_LAMS:
            t = time.perf_counter()
            get(url + f"api/layers/cost.png?lam={lam:g}")
            times["layer"].append(time.perf_counter() - t)
        for lam in LAMS:
            for i, (s, g) in enumerate(pairs):
                q = f"start={s[0]},{s[1]}&goal={g[0]},{g[1]}&lam={lam:g}&snap=1"
                t = time.perf_counter()
                d = json.loads(get(url + "api/route?" + q))
                times["cold" if i == 0 else "warm"].append(time.perf_counter() - t)
                t = time.perf_counter()
                r = pipeline.route_on(perception, s, g, lam=lam, snap=True)
                times["direct"].append(time.perf_counter() - t)
                if d["cells"] != r.path.cells.tolist():
                    raise RuntimeError(f"the API's route differs from route_on's for {q}")
    return times


#: λ of the queries under load: several users at a few λ (their cost maps stay cached).
LOAD_LAMS = (100.0, 1000.0, 10000.0)


def under_load(url: str, pairs, *, queries: int = 200, parallel: int = 20, slow: int = 0,
               lams: tuple[float, ...] = LOAD_LAMS) -> tuple[list[float], int]:
    """Seconds of each of `queries` route queries sent `parallel` at a time (the pairs in
    turn, each at the λ values in turn) while `slow` clients hold half-sent requests open;
    and the number of queries that failed."""
    import concurrent.futures
    import select
    import socket
    import threading

    host, port = url.split("//", 1)[1].rstrip("/").rsplit(":", 1)

    def slow_client() -> socket.socket:
        sock = socket.create_connection((host.strip("[]"), int(port)), timeout=30)
        sock.sendall(b"GET /api/route?start=1,1&goal=2,2 HTTP/1.1\r\nHo")
        return sock

    held = [slow_client() for _ in range(slow)]
    done = threading.Event()

    def keep_them_connected() -> None:  # the server times a half-sent head out: reconnect
        while not done.wait(0.2):
            answered, _, _ = select.select(held, [], [], 0)
            for sock in answered:
                held[held.index(sock)] = slow_client()
                sock.close()

    keeper = threading.Thread(target=keep_them_connected, daemon=True)
    keeper.start()

    def one(i: int) -> float | None:
        s, g = pairs[(i // len(lams)) % len(pairs)]
        lam = lams[i % len(lams)]
        t = time.perf_counter()
        try:
            json.loads(get(url + f"api/route?start={s[0]},{s[1]}&goal={g[0]},{g[1]}"
                                 f"&lam={lam:g}&snap=1", timeout=30))
        except (OSError, ValueError):
            return None
        return time.perf_counter() - t

    try:
        with concurrent.futures.ThreadPoolExecutor(parallel) as pool:
            got = list(pool.map(one, range(queries)))
    finally:
        done.set()
        keeper.join()
        for sock in held:
            sock.close()
    ok = [v for v in got if v is not None]
    return ok, len(got) - len(ok)


def p95(values: list[float]) -> float:
    return float(statistics.quantiles(values, n=20)[-1]) if len(values) > 1 else float("nan")


def load_rows(image: Path, scene, seed: int) -> list[tuple]:
    """The under-load rows: 100 slow clients against none, the same queries."""
    from skyroute.cli import build_parser
    from skyroute.cli.options import parse_perception_options
    from skyroute.cli.view import build_viewer
    from skyroute.experiments.common import pick_points
    from skyroute.io.images import read_image
    from skyroute.web.app import create_app
    from skyroute.web.server import running

    pairs = list(itertools.combinations(pick_points(scene, 4, seed), 2))
    # 210 pairs of 21 points, each asked once: no answer comes from the route cache
    fresh = list(itertools.combinations(pick_points(scene, 21, seed + 1), 2))
    opts = parse_perception_options(build_parser().parse_args(["view", str(image)]))
    viewer = build_viewer(read_image(image), None, opts, image_path=str(image))
    n = scene.image.shape[0]
    with running(create_app(viewer)) as url:
        under_load(url, pairs, queries=20)  # warm the kernels and the cost cache
        base, base_err = under_load(url, pairs)
        slow, slow_err = under_load(url, pairs, slow=100)
        misses, miss_err = under_load(url, fresh, slow=100, lams=(1000.0,))
    load = os.getloadavg()[0]
    return [(f"route query p95 (s), {n}², 200 queries 20 at a time, 100 slow clients",
             p95(slow), "no slow client", p95(base), "<= 0.5"),
            ("  ... errors (count)", float(slow_err), "no slow client", float(base_err), "0"),
            ("  ... median (s)", statistics.median(slow), "no slow client",
             statistics.median(base), ""),
            ("route query p95 (s), 200 different queries (each a search), 100 slow clients",
             p95(misses), "their median", statistics.median(misses), ""),
            ("  ... errors (count)", float(miss_err), "", float("nan"), "0"),
            ("  ... load average (1 min) at the end", load, "", float("nan"), "")]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="512,1024")
    ap.add_argument("--seed", type=int, default=200003)
    ap.add_argument("--repeat", type=int, default=3, help="runs of each start-up (median)")
    ap.add_argument("--load-only", action="store_true", help="only the under-load rows")
    args = ap.parse_args()
    from skyroute.experiments.common import pick_points
    from skyroute.io.images import write_png
    from skyroute.world import make_scene

    rows = []
    sizes = [int(v) for v in args.sizes.split(",")]
    with tempfile.TemporaryDirectory() as tmp:
        scenes = {}
        for n in sizes:
            scene = make_scene(args.seed, n)
            path = Path(tmp) / f"city{n}.png"
            write_png(path, scene.image)
            scenes[n] = (scene, path)
        if args.load_only:
            n = max(sizes)
            rows += load_rows(scenes[n][1], scenes[n][0], args.seed)
            sizes = []
        for n in sizes:
            scene, path = scenes[n]
            s, g = pick_points(scene, 2, args.seed)
            bases, views = [], []
            for _ in range(args.repeat):  # interleaved, so that a busy spell hits both
                bases.append(plan_wall(path, s, g))
                views.append(first_page(path, s, g))
            base = statistics.median(bases)
            view = {k: statistics.median(v[k] for v in views) for k in views[0]}
            goal = 5.0 if n <= 512 else 12.0
            rows.append((f"time to first page (s), {n}², median of {args.repeat}", view["page"],
                         "skyroute plan", base, f"<= {goal:g}"))
            rows.append((f"  ... with photo and first route (s), {n}²", view["route"],
                         "skyroute plan", base, ""))
        if not sizes:
            _table(rows)
            return
        n = max(sizes)
        scene, path = scenes[n]
        rows += load_rows(path, scene, args.seed)
        pts = pick_points(scene, 4, args.seed)
        pairs = list(itertools.combinations(pts, 2))
        t = latency(path, pairs)
        direct = statistics.median(t["direct"])
        both = t["cold"] + t["warm"]
        rows.append((f"route query, median (s), {n}², {len(both)} queries",
                     statistics.median(both), "route_on", direct, "<= 0.3"))
        rows.append((f"  ... after a λ change (s), {len(t['cold'])} queries",
                     statistics.median(t["cold"]), "route_on", direct, ""))
        rows.append((f"  ... at the same λ (s), {len(t['warm'])} queries",
                     statistics.median(t["warm"]), "route_on", direct, ""))
        rows.append(("  ... slowest (s)", max(both), "route_on", max(t["direct"]), ""))
        rows.append((f"cost layer PNG after a λ change, median (s), {n}²",
                     statistics.median(t["layer"]), "", float("nan"), ""))

    _table(rows)


def _table(rows: list[tuple]) -> None:
    print("| measure | skyroute view | baseline | baseline s | view / baseline | goal |")
    print("|---|---|---|---|---|---|")
    for name, value, bname, bvalue, goal in rows:
        ratio = "" if bvalue != bvalue or not bvalue else f"{value / bvalue:.2f}"
        bval = "" if bvalue != bvalue else f"{bvalue:.3f}"
        print(f"| {name} | {value:.3f} | {bname} | {bval} | {ratio} | {goal} |")


if __name__ == "__main__":
    main()
