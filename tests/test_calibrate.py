"""Two-temperature calibration (`training.calibrate`, `skyroute train calibrate`)."""

import json

import numpy as np
import pytest
import torch

from fakes import tiny_segmenter_file
from skyroute.cli import main
from skyroute.errors import SkyrouteError
from skyroute.io.weights import load_weights, save_weights
from skyroute.perception import load_segmenter
from skyroute.perception.noise import NoiseField
from skyroute.training.calibrate import calibrate_file, fit_temperatures, fold_temperatures
from skyroute.world.dataset import make_dataset

pytestmark = pytest.mark.usefixtures("one_torch_thread")

@pytest.fixture
def tiny_weights(tmp_path):
    return tiny_segmenter_file(tmp_path / "seg.safetensors", seed=1, temperature=0.7,
                               name="tiny", reproduce=["train it"])


@pytest.mark.parametrize("runtime", ["torch", "onnx"])
def test_folded_weights_give_the_two_temperatures_in_either_runtime(tiny_weights, runtime):
    if runtime == "onnx":
        pytest.importorskip("onnxruntime")
    raw = load_segmenter(tiny_weights, runtime="torch").net
    x = torch.rand(1, 3, 32, 32) * 2 - 1
    with torch.inference_mode():
        fine, f3, f4 = raw.trunk(x)
        coarse = raw.branch(f3, f4, 3, NoiseField(seed=4))
    tensors, card = load_weights(tiny_weights)
    folded = tiny_weights.parent / "folded.safetensors"
    save_weights(fold_temperatures(tensors, 1.9, 0.6), folded, card)
    rt = load_segmenter(folded, runtime=runtime).runtime
    got_fine, g3, g4 = rt.trunk(x.numpy())
    got_coarse = rt.branch(g3, g4, 3, NoiseField(seed=4))
    np.testing.assert_allclose(got_fine, fine.numpy() / 1.9, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(got_coarse, coarse.numpy() / 0.6, rtol=1e-4, atol=1e-5)


def test_fit_recovers_the_temperatures_that_made_the_labels():
    # labels drawn from softmax(fine / 2 + coarse / 0.5): the fit must find about (2, 0.5)
    g = torch.Generator().manual_seed(0)
    fine = 3.0 * torch.randn(1, 4, 20000, generator=g)
    coarse = torch.randn(1, 4, 20000, generator=g).expand(2, -1, -1)
    p = torch.softmax(fine / 2.0 + coarse / 0.5, 1)[0]
    labels = torch.multinomial(p.T, 1, generator=g)[:, 0]
    tf, tc, nll = fit_temperatures(fine, coarse, labels)
    assert 1.7 < tf < 2.4 and 0.42 < tc < 0.6
    assert nll < fit_temperatures(fine, coarse, labels, grid=(1.0,))[2]


def test_calibrate_file_writes_a_loadable_card_and_lowers_the_nll(tmp_path):
    tiny_weights = tiny_segmenter_file(tmp_path / "amodal.safetensors", seed=1,
                                       temperature=0.7, target="ground_labels",
                                       reproduce=["train it"])
    val = tmp_path / "val"
    make_dataset(val, [100000, 100001], size=64, progress=False)
    out = tmp_path / "cal.safetensors"
    rec = calibrate_file(tiny_weights, val, out, pixels="hidden",
                         images=2, mc=2, per_image=500, command="skyroute train calibrate …")
    assert rec["nll_after"] <= rec["nll_before"]
    assert rec["pixels"] == "hidden" and rec["seeds"] == [100000, 100001]
    card = json.loads(out.with_suffix(".json").read_text())
    assert card["calibration"] == rec
    assert rec["input_sha256"] == json.loads(tiny_weights.with_suffix(".json")
                                             .read_text())["sha256"]
    assert card["reproduce"] == ["train it", "skyroute train calibrate …"]
    before, after = load_weights(tiny_weights)[0], load_weights(out)[0]
    tf, tb = float(after["temperature"]), rec["branch_temperature"]
    assert tf == pytest.approx(rec["fine_temperature"], rel=1e-3)
    for key, value in before.items():  # only the branch's head is rescaled
        want = value * tf / tb if key.startswith("ctx_head.") else value
        if key != "temperature":
            torch.testing.assert_close(after[key], want, rtol=1e-3, atol=1e-6)


def test_the_fit_never_leaves_the_network_worse_than_it_was():
    # logits already calibrated at t = 1, which the grid does not hold
    g = torch.Generator().manual_seed(3)
    fine = 2.0 * torch.randn(1, 3, 5000, generator=g)
    coarse = torch.zeros(2, 3, 5000)
    labels = torch.multinomial(torch.softmax(fine[0], 0).T, 1, generator=g)[:, 0]
    at_one = fit_temperatures(fine, coarse, labels, grid=(1.0,))[2]
    assert 1.0 not in fit_temperatures.__defaults__[0]
    assert fit_temperatures(fine, coarse, labels, start=1.0)[2] <= at_one


def test_cli_calibrate_writes_the_file_and_says_what_it_fitted(tiny_weights, tmp_path,
                                                               capsys):
    val = tmp_path / "val"
    make_dataset(val, [100002], size=32, progress=False)
    out = tmp_path / "cal.safetensors"
    rc = main(["train", "calibrate", "--weights", str(tiny_weights), "--val", str(val),
               "--out", str(out), "--samples", "2", "--threads", "1", "--quiet"])
    got = capsys.readouterr()
    assert rc == 0, got.err
    assert "temperatures: trunk" in got.out and str(out) in got.out
    assert load_segmenter(out).card["calibration"]["target"] == "labels"  # the card's


def test_calibrate_refuses_test_seeds_wrong_targets_and_bad_outputs(tiny_weights, tmp_path):
    test = tmp_path / "test"
    make_dataset(test, [200000], size=32, progress=False)
    out = tmp_path / "x.safetensors"
    with pytest.raises(SkyrouteError, match="held-out .*200000"):
        calibrate_file(tiny_weights, test, out)
    with pytest.raises(SkyrouteError, match="needs target ground_labels"):
        calibrate_file(tiny_weights, test, out, pixels="hidden")
    with pytest.raises(SkyrouteError, match="predicts labels, not ground_labels"):
        calibrate_file(tiny_weights, test, out, target="ground_labels")
    with pytest.raises(SkyrouteError, match="must be a .safetensors file"):
        calibrate_file(tiny_weights, test, tmp_path / "x.bin")


def test_cli_calibrate_bad_input_is_one_line_exit_2(tiny_weights, tmp_path, capsys):
    rc = main(["train", "calibrate", "--weights", str(tiny_weights), "--val",
               str(tmp_path / "missing"), "--out", str(tmp_path / "x.safetensors"),
               "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_calibrating_on_real_photos_scores_their_partial_labels(tmp_path):
    from skyroute.training.calibrate import members
    from skyroute.training.losses import mc_nll
    from test_perception_lite import make_hot
    from test_perception_real import make_real

    weights = tiny_segmenter_file(tmp_path / "seg.safetensors", seed=1, temperature=0.7)
    val = tmp_path / "val"
    make_dataset(val, [100000], size=64, progress=False)
    dubai = make_real(tmp_path / "dubai", groups=("t1",), n=1)
    hot = make_hot(tmp_path / "hot", areas=("a1",), n=2)
    out = tmp_path / "cal.safetensors"
    rec = calibrate_file(weights, val, out, images=1, mc=2, per_image=400,
                         real=[dubai, hot], mapping=["dubai", "hot"], real_groups=["t1", "a1"])
    assert [(r["set"], r["images"]) for r in rec["real"]] == [("dubai", 1), ("hot", 2)]
    assert rec["pixels_used"] > 400 and rec["nll_after"] <= rec["nll_before"]
    # a set allowing every class costs nothing; one class is the ordinary NLL
    logits = torch.randn(2, 3, 5)
    labels = torch.tensor([0, 1, 2, 1, 0])
    assert mc_nll(logits, members(labels, 3)) == pytest.approx(mc_nll(logits, labels))
    assert mc_nll(logits, torch.ones(3, 5, dtype=torch.bool)) == pytest.approx(0.0, abs=1e-6)
