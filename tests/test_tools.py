"""The development tools in tools/ that the docs quote figures from."""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import pytest

TOOLS = Path(__file__).resolve().parents[1] / "tools"


def _load(name: str):
    spec = importlib.util.spec_from_file_location(name, TOOLS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _table(text: str, heading: str) -> list[list[str]]:
    """The rows (cells) of the first table after `heading`, header and rule left out."""
    section = text.split(heading, 1)[1]
    rows = [ln for ln in section.split("\n## ")[0].splitlines() if ln.startswith("|")]
    return [[c.strip() for c in ln.strip("|").split("|")] for ln in rows[2:]]


def test_hidden_diagnosis_scores_as_the_evaluation_does():
    """Its per-scene figures are `experiments.perceptions.ground_scores`' for the amodal
    network's own prediction (the same IoU, ECE and AUROC of U)."""
    import numpy as np

    from skyroute.experiments.perceptions import ground_scores
    from skyroute.perception.load import load_segmenter
    from skyroute.world import make_scene

    diag = _load("hidden_diagnosis")
    scene = make_scene(100001, 128)
    amodal = load_segmenter("amodal")
    pred = amodal.predict(scene.image, samples=3, seed=1, keep_samples=True)
    hidden = np.asarray(scene.hidden_ground)
    truth = np.asarray(scene.ground_labels)[hidden].astype(np.int64)
    sp = diag._hidden_samples(amodal, np.asarray(scene.image), hidden, 3, 1)
    np.testing.assert_allclose(sp, pred.sample_probs[:, :, hidden])
    got, want = diag._scores(sp, truth), ground_scores(pred, scene)
    assert got["iou"] == pytest.approx(want["hidden_nav_iou"])
    assert got["ece"] == pytest.approx(want["hidden_ece"], abs=1e-6)  # float32 sums
    assert got["auroc U"] == pytest.approx(want["hidden_auroc_u"], abs=1e-6)


def test_hidden_diagnosis_reports_each_part_and_fits_on_set_a_only(monkeypatch):
    diag = _load("hidden_diagnosis")
    fitted_on = []
    fit = diag._fit_depth_temperature
    monkeypatch.setattr(diag, "_fit_depth_temperature",
                        lambda scenes: fitted_on.extend(s["seed"] for s in scenes) or fit(scenes))
    text = diag.diagnose(scenes=4, samples=2, fit_scenes=1, size=128)
    assert fitted_on == [100000, 100001]
    for n in range(1, 7):
        assert f"\n## {n}. " in text
    assert "validation seeds 100000-100003, 128², 2 MC samples" in text
    covers = _table(text, "## 2. ")
    # hidden ground is occluded: the camera sees an occluder there, never the ground
    assert covers and {c[0] for c in covers} <= {"tree", "building", "vehicle"}
    # every hidden pixel is covered by something and lies at some depth: shares sum to 1
    assert sum(float(c[1]) for c in covers) == pytest.approx(1.0, abs=2e-3)
    depths = [r for r in _table(text, "## 3. ") if r[1] != "0.000"]
    assert sum(float(r[1]) for r in _table(text, "## 3. ")) == pytest.approx(1.0, abs=3e-3)
    assert all(0.0 <= float(r[2]) <= 1.0 and 0.0 <= float(r[3]) <= 1.0 for r in depths)
    aurocs = _table(text, "## 4. ")
    assert [r[0] for r in aurocs] == ["U (the goal's)", "1 - max p", "entropy",
                                      "mutual information"]
    assert all(0.0 <= float(v) <= 1.0 for r in aurocs for v in r[1:] if v != "nan")
    temps = re.search(r"px: ([\d., ]+)\.", text.split("## 5. ")[1]).group(1).split(", ")
    assert len(temps) == len(diag.KNOTS) and all(float(t) > 0 for t in temps)


def test_hidden_diagnosis_refuses_too_few_scenes(capsys):
    diag = _load("hidden_diagnosis")
    with pytest.raises(SystemExit) as e:
        diag.main(["--scenes", "2"])
    assert e.value.code == 2
    assert "--scenes >= 4" in capsys.readouterr().err
