"""`skyroute evaluate --quick` with the shipped networks, on small held-out scenes (few MC
samples, two λ) so that it stays fast."""

import csv
import io
import json

import pytest

from skyroute.cli import main

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def out(tmp_path_factory):
    d = tmp_path_factory.mktemp("real") / "report"
    code = main(["evaluate", "--quick", "--seed", "200010", "--size", "128", "--samples", "2",
                 "--table-samples", "2", "--lams", "0,50", "--threads", "1", "--quiet",
                 "--out", str(d)])
    assert code == 0
    return d


def test_quick_report_with_the_shipped_networks(out):
    from skyroute.experiments.common import load_experiment_models

    doc = json.loads((out / "results.json").read_text())
    models = load_experiment_models()
    assert doc["seeds"] == [200010, 200011]
    assert doc["models"]["segmenter"]["sha256"] == models.segmenter.card["sha256"]
    assert doc["planning_inpainter"] == next(iter(models.inpainters))
    routes = list(csv.DictReader(io.StringIO((out / "routes.csv").read_text())))
    inp = doc["planning_inpainter"]
    assert {r["image"] for r in routes} == {"none", inp, f"{inp} + trees"}
    assert all(float(r["regret"]) >= 1 - 1e-9 for r in routes)
    fills = {r["method"] for r in csv.DictReader(io.StringIO(
        (out / "inpainting.csv").read_text()))}
    assert set(models.inpainters) <= fills
    assert "Findings" in (out / "report.md").read_text()
