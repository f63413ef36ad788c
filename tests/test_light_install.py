"""`pip install skyroute` has no torch (the `train` extra): `plan` in every perception mode
on the shipped examples and the viewer's API, run where torch cannot be imported, give what
the normal run gives, file for file (apart from measured times)."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
#: The examples and their end points (examples/README.md).
PHOTOS = {"synthetic": ("synthetic.jpg", ["--start", "40,495", "--goal", "495,16"]),
          "dubai": ("dubai.jpg", ["--start-xy", "131,451", "--goal-xy", "392,510"])}
#: Few samples: the networks' full work, in a fraction of the time.
FLAGS = ["--samples", "4", "--seed", "3"]
#: What a run measures rather than computes (summary.json keys).
MEASURED = {"timings_s", "written_at_unix"}

#: Runs the CLI with torch made unimportable before skyroute is imported, as in an
#: environment without it (the finder raises what Python raises for a missing module).
NO_TORCH = '''
import importlib.abc
import sys


class NoTorch(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path, target=None):
        if name == "torch" or name.startswith("torch."):
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        return None


sys.meta_path.insert(0, NoTorch())
if __name__ == "__main__":
    from skyroute.cli import main

    code = main(sys.argv[1:])
    assert not any(m == "torch" or m.startswith("torch.") for m in sys.modules)
    sys.exit(code)
'''


@pytest.fixture(scope="module")
def no_torch(tmp_path_factory) -> Path:
    script = tmp_path_factory.mktemp("no_torch") / "no_torch.py"
    script.write_text(NO_TORCH)
    return script


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}


def _command(script: Path | None) -> list[str]:
    return [sys.executable, *([str(script)] if script else ["-m", "skyroute.cli"])]


def test_the_no_torch_finder_blocks_torch(no_torch, tmp_path):
    """The finder does what the tests below rely on: torch (and its parts) cannot be
    imported, and a command that needs it says so in one line."""
    probe = tmp_path / "probe.py"
    probe.write_text(NO_TORCH.split("if __name__")[0] + "import torch.nn\n")
    done = subprocess.run([sys.executable, str(probe)], capture_output=True, text=True,
                          env=_env())
    assert done.returncode == 1 and "ModuleNotFoundError: No module named 'torch'" in done.stderr
    done = subprocess.run([*_command(no_torch), "train", "inpaint", "--data", str(tmp_path),
                           "--out", str(tmp_path / "w.safetensors")],
                          capture_output=True, text=True, env=_env(), cwd=tmp_path)
    assert done.returncode == 2 and done.stderr.count("\n") == 1, done.stderr
    assert "needs torch" in done.stderr and "pip install 'skyroute[train]'" in done.stderr


@pytest.mark.parametrize("args, written", [
    (["demo", "--seed", "200007", "--size", "128", "--points", "2", "--samples", "2",
      "--out", "out", "--quiet"], ["index.html", "routes_pconv.png", "results.json"]),
    (["evaluate", "drive", "--seed", "200000", "--scenes", "1", "--size", "128", "--points",
      "2", "--samples", "2", "--out", "out", "--quiet"], ["drive.json", "drive.md"]),
])
def test_demo_and_drive_run_without_torch(no_torch, tmp_path, args, written):
    """The demo (every perception, the pconv fill among them) and the driving evaluation."""
    done = subprocess.run([*_command(no_torch), *args], capture_output=True, text=True,
                          env=_env(), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    for name in written:
        assert (tmp_path / "out" / name).stat().st_size > 0, name


def _plan(script: Path | None, photo: str, mode: str, where: Path) -> Path:
    """`skyroute plan` in its own process and folder (relative --out, so that the paths
    the outputs record are the same in both runs); returns the output folder."""
    name, points = PHOTOS[photo]
    where.mkdir(parents=True)
    done = subprocess.run([*_command(script), "plan", str(EXAMPLES / name), *points,
                           "--perception", mode, *FLAGS, "--out", "out", "--quiet"],
                          capture_output=True, text=True, env=_env(), cwd=where)
    assert done.returncode == 0, done.stderr
    (where / "out" / "stderr.txt").write_text(done.stderr)
    return where / "out"


def _computed(path: Path) -> object:
    """A file's content without what was measured."""
    if path.suffix != ".json":
        return path.read_bytes()
    summary = json.loads(path.read_text())
    return {k: v for k, v in summary.items() if k not in MEASURED}


@pytest.fixture(scope="module")
def normal_runs(tmp_path_factory):
    """`plan` outputs of the normal environment, run once per (photo, mode) when asked."""
    root = tmp_path_factory.mktemp("normal")
    runs: dict[tuple[str, str], Path] = {}

    def get(photo: str, mode: str) -> Path:
        if (photo, mode) not in runs:
            runs[photo, mode] = _plan(None, photo, mode, root / f"{photo}-{mode}")
        return runs[photo, mode]

    return get


@pytest.mark.parametrize("photo, mode", [("synthetic", "auto"), ("synthetic", "amodal"),
                                         ("synthetic", "raw"), ("synthetic", "inpaint"),
                                         ("dubai", "auto")])
def test_plan_without_torch_gives_the_same_outputs(photo, mode, no_torch, normal_runs,
                                                   tmp_path):
    light = _plan(no_torch, photo, mode, tmp_path / "light")
    normal = normal_runs(photo, mode)
    files = sorted(p.relative_to(normal) for p in normal.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(light) for p in light.rglob("*") if p.is_file())
    assert {"route.png", "panels.png", "route.csv", "summary.json"} <= {str(f) for f in files}
    for rel in files:
        assert _computed(light / rel) == _computed(normal / rel), rel


def _get(url: str) -> bytes:
    deadline = time.monotonic() + 30
    while True:
        try:
            with urllib.request.urlopen(url, timeout=30) as r:
                return r.read()
        except (ConnectionError, urllib.error.URLError):
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)


def test_the_viewer_without_torch_serves_the_plans_routes(no_torch, normal_runs):
    """`skyroute view --compare` (every mode) where torch cannot be imported: its health
    and, for each perception, the route `plan` wrote in the normal environment."""
    name, _ = PHOTOS["synthetic"]
    proc = subprocess.Popen([*_command(no_torch), "view", str(EXAMPLES / name), "--port", "0",
                             "--no-browser", "--compare", *FLAGS],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=_env())
    try:
        line = proc.stdout.readline()
        assert "viewer at http://127.0.0.1:" in line, (line, proc.stderr.read())
        url = line.split("viewer at ")[1].split()[0]
        health = json.loads(_get(url + "api/health"))
        assert health == {"status": "ok", "perceptions": ["amodal", "inpaint", "raw"]}
        for mode in health["perceptions"]:
            d = json.loads(_get(f"{url}api/route?start=40,495&goal=495,16&perception={mode}"))
            with open(normal_runs("synthetic", mode) / "route.csv", newline="") as f:
                cells = [[int(r["row"]), int(r["col"])] for r in csv.DictReader(f)]
            assert d["cells"] == cells, mode
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=30) == 0
        assert "Traceback" not in proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
