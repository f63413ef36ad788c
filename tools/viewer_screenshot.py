"""docs/figures/viewer.png: the viewer on a synthetic test city, shot by headless Chromium.

    .venv/bin/python tools/viewer_screenshot.py [--out docs/figures/viewer.png]

Renders the scene, perceives it with `skyroute view`'s defaults, serves the page on
127.0.0.1 and has `chromium --headless --screenshot` open it with a start, a goal, a λ and
the hidden-ground overlay set in the URL's #hash (the page reads its state from there).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs/figures/viewer.png")
    ap.add_argument("--seed", type=int, default=200003)
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("--lam", default="10000")
    ap.add_argument("--layers", default="hidden")
    args = ap.parse_args()
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        print("needs chromium: apt-get install chromium", file=sys.stderr)
        return 2
    from skyroute.cli import build_parser
    from skyroute.cli.options import parse_perception_options
    from skyroute.cli.view import build_viewer
    from skyroute.experiments.common import pick_points
    from skyroute.io.images import write_png
    from skyroute.web.app import create_app
    from skyroute.web.server import running
    from skyroute.world import make_scene

    scene = make_scene(args.seed, args.size)
    with tempfile.TemporaryDirectory() as tmp:
        photo = Path(tmp) / f"city-{args.seed}.png"
        write_png(photo, scene.image)
        opts = parse_perception_options(build_parser().parse_args(
            ["view", str(photo), "--camera", _camera_file(scene, tmp)]))
        viewer = build_viewer(scene.image, None, opts, image_path=str(photo))
        start, goal = _telling_pair(viewer, pick_points(scene, 6, args.seed))
        with running(create_app(viewer)) as url:
            page = (f"{url}#start={start[0]},{start[1]}&goal={goal[0]},{goal[1]}"
                    f"&lam={args.lam}&snap=1&layers={args.layers}")
            out = Path(args.out).resolve()
            subprocess.run([chromium, "--headless", "--no-sandbox", "--disable-gpu",
                            "--disable-quic", "--no-first-run",
                            "--disable-background-networking", "--disable-component-update",
                            "--disable-sync", f"--user-data-dir={Path(tmp) / 'profile'}",
                            "--hide-scrollbars", "--window-size=1280,760",
                            "--virtual-time-budget=10000", f"--screenshot={out}", page],
                           check=True, capture_output=True, timeout=120)
    print(f"wrote {out}")
    return 0


def _telling_pair(viewer, points):
    """The pair of points whose λ = 0 route runs longest over hidden ground (where λ
    matters)."""
    import itertools

    from skyroute.web.viewer import RouteQuery

    def score(pair):
        d = viewer.route_info(RouteQuery(viewer.default_perception, *pair, 0.0, snap=True))
        return d["hidden_share"] * d["length_px"]

    return max(itertools.combinations(points, 2), key=score)


def _camera_file(scene, tmp: str) -> str:
    import json

    path = Path(tmp) / "camera.json"
    path.write_text(json.dumps(scene.camera.to_dict()))
    return str(path)


if __name__ == "__main__":
    sys.exit(main())
