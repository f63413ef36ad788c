"""Moving AI benchmarks (octile, no corner cutting): the planner reproduces optimal lengths."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from skyroute.cli import main
from skyroute.errors import SkyrouteError
from skyroute.planning import plan_path
from skyroute.planning.movingai import read_map, read_scen, run_scenarios

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "benchmarks" / "movingai"
if not DATA.is_dir() and os.environ.get("CI"):
    raise RuntimeError(f"CI must run the Moving AI conformance tests, but {DATA} is missing")
pytestmark = pytest.mark.skipif(not DATA.is_dir(), reason="Moving AI data not present")


def _load(name):
    return read_map(DATA / f"{name}.map"), read_scen(DATA / f"{name}.map.scen")


def test_reader_axes_and_passability():
    cost, scen = _load("den312d")
    assert cost.shape == (scen.height, scen.width) == (81, 65)
    assert set(np.unique(cost)) <= {1.0, np.inf}
    # every start and goal is on a passable cell (catches swapped x/y)
    assert np.isfinite(cost[scen.start[:, 0], scen.start[:, 1]]).all()
    assert np.isfinite(cost[scen.goal[:, 0], scen.goal[:, 1]]).all()
    lines = (DATA / "den312d.map.scen").read_text().splitlines()[1].split("\t")
    assert tuple(scen.start[0]) == (int(lines[5]), int(lines[4]))  # (row=y, col=x)


def test_every_den312d_instance():
    cost, scen = _load("den312d")
    res = run_scenarios(cost, scen, rtol=1e-6)
    assert len(res.cost) == len(scen) > 200
    bad = np.flatnonzero(res.mismatch)
    assert bad.size == 0, f"instances {bad[:10]}: {res.cost[bad[:10]]} vs {res.optimal[bad[:10]]}"


@pytest.mark.parametrize(("name", "count"), [("Boston_0_512", 60), ("maze512-4-6", 25)])
def test_sample_of_the_large_maps(name, count):
    cost, scen = _load(name)
    rng = np.random.default_rng(0)
    # stratified over buckets so that long instances are included
    order = np.argsort(scen.bucket, kind="stable")
    idx = np.sort(order[np.linspace(0, len(order) - 1, count).astype(int)])
    idx = np.unique(np.concatenate([idx, rng.integers(len(scen), size=5)]))
    res = run_scenarios(cost, scen, indices=idx, rtol=1e-6)
    assert res.mismatches == 0, res.cost[res.mismatch] - res.optimal[res.mismatch]
    assert res.optimal.max() > 400  # long ones were sampled


def test_corner_cutting_would_be_wrong():
    """Moving AI forbids cutting corners: allowing it finds shorter, wrong lengths."""
    cost, scen = _load("den312d")
    shorter = 0
    for i in range(0, len(scen), 5):
        p = plan_path(cost, tuple(scen.start[i]), tuple(scen.goal[i]), corner_cutting=True)
        assert p.cost <= scen.optimal[i] + 1e-6
        shorter += p.cost < scen.optimal[i] - 1e-6
    assert shorter > 0


def test_cli_movingai_ok_and_mismatch(tmp_path, capsys):
    m, s = DATA / "den312d.map", DATA / "den312d.map.scen"
    assert main(["movingai", str(m), str(s)]) == 0
    out = capsys.readouterr().out
    assert "0 mismatches" in out and "ms per instance" in out and "start-up" in out
    lines = s.read_text().splitlines()
    parts = lines[3].split("\t")
    parts[8] = f"{float(parts[8]) + 1:.8f}"
    lines[3] = "\t".join(parts)
    bad = tmp_path / "bad.scen"
    bad.write_text("\n".join(lines) + "\n")
    assert main(["movingai", str(m), str(bad), "--limit", "10"]) == 1
    out = capsys.readouterr().out
    assert "1 mismatches" in out and "mismatch: instance 2" in out


def test_cli_bad_files(tmp_path, capsys):
    m = DATA / "den312d.map"
    assert main(["movingai", str(m), str(tmp_path / "missing.scen")]) == 2
    assert "skyroute: error:" in capsys.readouterr().err
    other = DATA / "Boston_0_512.map.scen"
    assert main(["movingai", str(m), str(other), "--limit", "1"]) == 2  # size mismatch
    junk = tmp_path / "junk.map"
    junk.write_text("hello\n")
    with pytest.raises(SkyrouteError):
        read_map(junk)
