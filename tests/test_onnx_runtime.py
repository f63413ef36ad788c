"""The ONNX Runtime network (`perception.onnx_runtime`) computes what the torch SegNet does.

Random networks get random BatchNorm statistics and affine parameters and a temperature
other than 1, so that the folding of both into the convolutions is really checked; the
shipped networks are compared at 96×128 (and with `Segmenter._moments` end to end).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("onnxruntime")
torch = pytest.importorskip("torch")


import skyroute  # noqa: E402
from skyroute.classes import NUM_CLASSES  # noqa: E402
from skyroute.errors import SkyrouteError  # noqa: E402
from skyroute.perception import netconfig  # noqa: E402
from skyroute.perception import onnx_runtime as orx  # noqa: E402
from skyroute.perception.netconfig import NetConfig, input_array  # noqa: E402
from skyroute.perception.network import SegNet  # noqa: E402
from skyroute.perception.noise import NoiseField  # noqa: E402

pytestmark = pytest.mark.usefixtures("one_torch_thread")

LOGIT_TOL = 1e-4
PROB_TOL = 1e-5
CONFIGS = {
    "default": NetConfig(),
    "lean": NetConfig(lean_field=True, widths=(8, 12, 16, 20, 24), branch_width=8),
    "context2": NetConfig(context_blocks=2, widths=(8, 12, 16, 20, 24), branch_width=8,
                          num_classes=5),
    "odd_p0": NetConfig(widths=(5, 7, 9, 11, 13), branch_width=6, num_classes=4, dropout=0.0),
    "amodal_like": NetConfig(lean_field=True, context_blocks=3, widths=(6, 10, 14, 18, 22),
                             branch_width=7, dropout=0.5),
}


def random_net(cfg: NetConfig, seed: int = 0) -> SegNet:
    """A SegNet with random weights, BN statistics and affine parameters, and T = 0.8."""
    torch.manual_seed(seed)
    net = SegNet(cfg).eval()
    g = torch.Generator().manual_seed(seed + 1)
    with torch.no_grad():
        for name, v in net.state_dict().items():
            if name.endswith(("running_mean", ".bias")):
                v.copy_(torch.randn(v.shape, generator=g) * 0.3)
            elif name.endswith("running_var"):
                v.copy_(torch.rand(v.shape, generator=g) + 0.5)
            elif name.endswith(".weight") and v.ndim == 1:  # BN gamma (bn2 starts at 0)
                v.copy_(torch.rand(v.shape, generator=g) + 0.5)
        net.temperature.fill_(0.8)
    return net


def arrays(net: SegNet) -> dict[str, np.ndarray]:
    return {k: v.numpy() for k, v in net.state_dict().items()}


def shipped(name: str) -> tuple[SegNet, dict[str, np.ndarray], NetConfig]:
    """The torch network and the grown numpy tensors of a shipped segmenter."""
    from skyroute.io.weights import load_weights
    from skyroute.perception.load import load_segmenter

    tensors, card = load_weights(f"segmenter-{name}", framework="numpy")  # checksummed
    tensors, cfg = netconfig.grow_class_arrays(tensors, NetConfig.from_dict(card["config"]),
                                               NUM_CLASSES)
    return load_segmenter(name).net.eval(), tensors, cfg


def compare(net: SegNet, rt: orx.OrtRuntime, x: np.ndarray, n: int, noise: NoiseField
            ) -> None:
    """trunk and branch of `rt` against `net` (torch, eval, inference mode)."""
    with torch.inference_mode():
        fine, f3, f4 = net.trunk(torch.from_numpy(x))
        inv_t = 1.0 / float(net.temperature)
        fine = fine * inv_t
        coarse = net.branch(f3, f4, n, noise) * inv_t
    o_fine, o_f3, o_f4 = rt.trunk(x)
    for ours, theirs in ((o_fine, fine), (o_f3, f3), (o_f4, f4)):
        assert ours.dtype == np.float32 and ours.flags.c_contiguous
        np.testing.assert_allclose(ours, theirs.numpy(), rtol=0, atol=LOGIT_TOL)
    o_coarse = rt.branch(f3.numpy(), f4.numpy(), n, noise)
    assert o_coarse.shape == tuple(coarse.shape) and o_coarse.flags.c_contiguous
    np.testing.assert_allclose(o_coarse, coarse.numpy(), rtol=0, atol=LOGIT_TOL)


@pytest.mark.parametrize("cfg", [*CONFIGS.values(), NetConfig(num_classes=2)],
                         ids=[*CONFIGS, "two_classes"])
def test_param_shapes_are_the_state_dicts(cfg):
    with torch.device("meta"):
        want = [(k, tuple(v.shape)) for k, v in SegNet(cfg).state_dict().items()]
    assert list(netconfig.param_shapes(cfg).items()) == want


@pytest.mark.parametrize("name", [k for k in CONFIGS if k != "default"])
def test_random_networks_match_torch(name):
    cfg = CONFIGS[name]
    net = random_net(cfg)
    rt = orx.OrtRuntime(arrays(net), cfg, threads=1)
    assert rt.temperature == pytest.approx(0.8) and rt.config == cfg
    rng = np.random.default_rng(3)
    for shape in ((48, 64), (16, 32)):  # 16 × 32: f4 is 1 × 2
        x = rng.uniform(-1, 1, (1, cfg.in_channels) + shape).astype(np.float32)
        compare(net, rt, x, 3, NoiseField(11, 32, 16))


def test_default_width_random_network_matches_torch():
    cfg = CONFIGS["default"]
    net = random_net(cfg, seed=4)
    rt = orx.OrtRuntime(arrays(net), cfg, threads=1)
    x = np.random.default_rng(5).uniform(-1, 1, (1, 3, 32, 48)).astype(np.float32)
    compare(net, rt, x, 4, NoiseField(2))


def test_without_dropout_the_samples_are_one():
    cfg = CONFIGS["odd_p0"]
    net = random_net(cfg)
    rt = orx.OrtRuntime(arrays(net), cfg, threads=1)
    _, f3, f4 = rt.trunk(np.zeros((1, 3, 32, 32), np.float32))
    coarse = rt.branch(f3, f4, 3, NoiseField(0))
    assert coarse.shape[0] == 3 and (coarse == coarse[:1]).all()


@pytest.mark.parametrize("name", ["default", "amodal"])
def test_shipped_networks_match_torch(name):
    net, tensors, cfg = shipped(name)
    rt = orx.OrtRuntime(tensors, cfg)
    rgb = np.random.default_rng(7).integers(0, 256, (1, 3, 90, 120)).astype(np.float32)
    x = input_array(rgb, cfg, (40.0, 70.0))
    assert x.shape[-2:] == (96, 128)
    compare(net, rt, x, 5, NoiseField(123, 64, 48))


@pytest.mark.parametrize("name", ["default", "amodal"])
def test_both_runtimes_give_the_same_prediction(name):
    """`load_segmenter(runtime=...)`: ONNX Runtime and torch give one `Prediction`, tiles
    and out-of-domain score included (the tolerance is the folded weights' rounding)."""
    from skyroute.perception.load import load_segmenter
    from skyroute.perception.predict import Segmenter

    rgb = np.random.default_rng(8).integers(0, 256, (150, 200, 3), dtype=np.uint8)
    fast, slow = load_segmenter(name, runtime="onnx"), load_segmenter(name, runtime="torch")
    assert isinstance(fast.runtime, orx.OrtRuntime)
    assert not isinstance(slow.runtime, orx.OrtRuntime)
    for tile in (1024, 96):  # whole, and in-memory tiles
        a = Segmenter(fast.runtime, fast.card, tile=tile, overlap=32, ood=fast.ood)
        b = Segmenter(slow.runtime, slow.card, tile=tile, overlap=32, ood=slow.ood)
        pa = a.predict(rgb, samples=5, seed=3, keep_samples=True)
        pb = b.predict(rgb, samples=5, seed=3, keep_samples=True)
        for field in ("mean_probs", "uncertainty", "sample_probs"):
            np.testing.assert_allclose(getattr(pa, field), getattr(pb, field), rtol=0,
                                       atol=PROB_TOL, err_msg=field)
        for field in ("entropy", "mutual_information"):
            np.testing.assert_allclose(getattr(pa, field), getattr(pb, field), rtol=0,
                                       atol=1e-4, err_msg=field)
        assert (pa.labels != pb.labels).mean() < 1e-3
        if a.ood is not None:
            assert pa.ood.score == pytest.approx(pb.ood.score, abs=1e-4)
    # a Segmenter on ONNX Runtime pickles (another process rebuilds its sessions)
    import pickle

    again = pickle.loads(pickle.dumps(fast))
    np.testing.assert_array_equal(again.predict(rgb, samples=2, seed=1).mean_probs,
                                  fast.predict(rgb, samples=2, seed=1).mean_probs)
    # the torch network of an ONNX runtime is the same network
    np.testing.assert_allclose(fast.net.state_dict()["head.weight"].numpy(),
                               slow.net.state_dict()["head.weight"].numpy())


def test_a_grown_network_predicts_what_it_did():
    """Classes appended by `grow_class_arrays` get probability 0 and change nothing else."""
    cfg = replace(CONFIGS["lean"], num_classes=3)
    net = random_net(cfg)
    grown, gcfg = netconfig.grow_class_arrays(arrays(net), cfg, 6)
    assert gcfg.num_classes == 6
    small, big = orx.OrtRuntime(arrays(net), cfg), orx.OrtRuntime(grown, gcfg)
    x = np.random.default_rng(0).uniform(-1, 1, (1, 5, 32, 32)).astype(np.float32)
    (fa, a3, a4), (fb, _, _) = small.trunk(x), big.trunk(x)
    np.testing.assert_array_equal(fb[:, :3], fa)
    assert (fb[:, 3:] < fa.min() - 20).all()  # about e^-30 of the others after softmax
    ca, cb = small.branch(a3, a4, 2, NoiseField(1)), big.branch(a3, a4, 2, NoiseField(1))
    np.testing.assert_allclose(cb[:, :3], ca, atol=1e-6)
    np.testing.assert_array_equal(cb[:, 3:], 0.0)
    with pytest.raises(SkyrouteError, match="cannot shrink"):
        netconfig.grow_class_arrays(arrays(net), cfg, 2)


def test_bad_tensors_are_refused():
    cfg = CONFIGS["odd_p0"]
    good = arrays(random_net(cfg))
    bad = dict(good, **{"enc2.1.1.running_var": np.ones(3, np.float32)})
    with pytest.raises(SkyrouteError,
                       match=r"'enc2\.1\.1\.running_var' is \[3\] in the file, \[9\]"):
        orx.OrtRuntime(bad, cfg)
    missing = {k: v for k, v in good.items() if k != "ctx3.0.weight"}
    with pytest.raises(SkyrouteError, match="'ctx3.0.weight' missing from the file"):
        orx.OrtRuntime(missing, cfg)
    with pytest.raises(SkyrouteError, match="'extra' not in the network"):
        orx.OrtRuntime(dict(good, extra=np.zeros(1)), cfg)
    for t in (0.0, np.nan):
        with pytest.raises(SkyrouteError, match="temperature must be > 0"):
            orx.OrtRuntime(dict(good, temperature=np.float32(t)), cfg)
    rt = orx.OrtRuntime(good, cfg, threads=1)
    with pytest.raises(SkyrouteError, match="multiple of 16"):
        rt.trunk(np.zeros((1, 3, 24, 32), np.float32))
    with pytest.raises(SkyrouteError, match=r"must be \(B, 3, H, W\)"):
        rt.trunk(np.zeros((1, 5, 32, 32), np.float32))


def test_models_pass_the_onnx_checker():
    onnx = pytest.importorskip("onnx")
    cfg = CONFIGS["amodal_like"]
    t = arrays(random_net(cfg))
    for model in (orx.trunk_model(cfg, t), orx.branch_model(cfg, t)):
        proto = onnx.load_from_string(model)
        onnx.checker.check_model(proto, full_check=True)
        assert proto.ir_version == 8 and proto.opset_import[0].version == 17


def test_tensors_keep_their_values_through_the_writer():
    """`tensor` and `model` join their pieces once (no nested copies): every initializer,
    contiguous or not, empty or a scalar, reads back as it was given."""
    onnx = pytest.importorskip("onnx")
    from onnx import numpy_helper

    from skyroute.io import onnx_proto as pb

    rng = np.random.default_rng(0)
    given = {"w": rng.normal(size=(3, 4, 5)).astype(np.float32),
             "t": rng.normal(size=(6, 4)).astype(np.float32).T,  # not C-contiguous
             "s": rng.normal(size=(9,)).astype(np.float32)[::2],  # strided
             "e": np.zeros((2, 0, 3), np.float32),  # empty
             "c": np.array(2.5, np.float32),  # a scalar
             "i": np.arange(-3, 4, dtype=np.int64)}
    inits = [pb.tensor(k, v) for k, v in given.items()]
    nodes = [pb.node("Identity", [k], [f"{k}_out"]) for k in given]
    outs = [pb.value_info(f"{k}_out", list(v.shape), pb.INT64 if k == "i" else pb.FLOAT)
            for k, v in given.items()]
    proto = onnx.load_from_string(pb.model(nodes, "g", [], outs, inits))
    onnx.checker.check_model(proto, full_check=True)
    back = {t.name: numpy_helper.to_array(t) for t in proto.graph.initializer}
    for k, v in given.items():
        np.testing.assert_array_equal(back[k], v)
        assert back[k].shape == v.shape


def test_a_default_segmenter_imports_neither_torch_nor_onnx():
    program = (
        "import sys, numpy as np\n"
        "from skyroute.perception import load_segmenter\n"
        "seg = load_segmenter('amodal')\n"
        "p = seg.predict(np.zeros((40, 50, 3), np.uint8), samples=2, seed=0)\n"
        "print(sorted(m for m in ('torch', 'onnx') if m in sys.modules), p.mean_probs.shape,\n"
        "      type(seg.runtime).__name__)\n"
    )
    src = str(Path(skyroute.__file__).resolve().parent.parent)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [src] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]))
    out = subprocess.run([sys.executable, "-c", program], capture_output=True, text=True,
                         env=env, timeout=60, check=True)
    assert out.stdout.strip() == f"[] ({NUM_CLASSES}, 40, 50) OrtRuntime"


def test_pick_runtime_and_its_errors(monkeypatch):
    from skyroute.perception import load

    assert load.pick_runtime() == "onnx" and load.pick_runtime("torch") == "torch"
    with pytest.raises(SkyrouteError, match="runtime must be one of"):
        load.pick_runtime("tensorrt")
    real = load.importlib.util.find_spec
    monkeypatch.setattr(load.importlib.util, "find_spec",
                        lambda name: None if name == "onnxruntime" else real(name))
    assert load.pick_runtime() == "torch"  # auto falls back
    with pytest.raises(SkyrouteError, match="needs the onnxruntime package"):
        load.pick_runtime("onnx")


def test_threads_reach_onnx_runtime_and_are_checked():
    from skyroute.ort import usable_threads
    from skyroute.perception.load import load_segmenter

    seg = load_segmenter("default", threads=1)
    assert seg.runtime._trunk.get_session_options().intra_op_num_threads == 1
    for bad in (0, -2, 1.5, True):
        with pytest.raises(SkyrouteError, match="threads must be an integer >= 1"):
            usable_threads(bad)


def test_dropout_zero_with_one_sample_runs_the_cached_kernel():
    """Read-only or broadcast arrays must not reach numba (a second compile, seconds)."""
    from skyroute.perception import _moments
    from skyroute.perception.predict import Segmenter

    cfg = CONFIGS["odd_p0"]
    seg = Segmenter(orx.OrtRuntime(arrays(random_net(cfg)), cfg, threads=1))
    _moments.warmup()  # the types every real call has
    kernels = (_moments._fused_moments, _moments._labels_entropy, _moments._keep_cells)
    before = [len(k.signatures) for k in kernels]
    assert min(before) >= 1
    seg.predict(np.zeros((20, 30, 3), np.uint8), samples=1, seed=0)
    assert [len(k.signatures) for k in kernels] == before


def test_bfloat16_weights_load_as_float32(tmp_path, monkeypatch):
    from skyroute.io.weights import load_weights, save_weights
    from skyroute.perception.load import load_segmenter

    cfg = CONFIGS["lean"]
    net = random_net(cfg)
    state = {k: v.to(torch.bfloat16) if v.is_floating_point() else v
             for k, v in net.state_dict().items()}
    path = tmp_path / "bf16.safetensors"
    from safetensors.torch import save_file

    save_weights(net.state_dict(), path, {"config": cfg.to_dict()})  # the card
    save_file(state, str(path))  # the same network in bfloat16
    card = json.loads(path.with_suffix(".json").read_text())
    from skyroute.io.files import sha256_of

    card["sha256"] = sha256_of(path)
    path.with_suffix(".json").write_text(json.dumps(card))
    arrays_, _ = load_weights(path, framework="numpy")
    assert arrays_["head.weight"].dtype == np.float32
    import safetensors.numpy

    def no_bf16(*args, **kwargs):  # numpy without ml_dtypes
        raise TypeError("data type 'bfloat16' not understood")

    with monkeypatch.context() as mp:
        mp.setattr(safetensors.numpy, "load_file", no_bf16)
        again, _ = load_weights(path, framework="numpy")
    np.testing.assert_array_equal(again["head.weight"], arrays_["head.weight"])
    rgb = np.random.default_rng(0).integers(0, 256, (40, 50, 3), dtype=np.uint8)
    a = load_segmenter(path).predict(rgb, samples=2, seed=0)
    b = load_segmenter(path, runtime="torch").predict(rgb, samples=2, seed=0)
    np.testing.assert_allclose(a.mean_probs, b.mean_probs, atol=PROB_TOL)


def test_grow_classes_keeps_a_bfloat16_files_dtype():
    from skyroute.perception.network import grow_classes

    cfg = replace(CONFIGS["lean"], num_classes=3)
    state = {k: v.to(torch.bfloat16) if v.is_floating_point() else v
             for k, v in random_net(cfg).state_dict().items()}
    grown, gcfg = grow_classes(state, cfg, 5)
    assert gcfg.num_classes == 5 and grown["head.bias"].dtype == torch.bfloat16
    assert grown["head.bias"][3:].tolist() == [-30.0, -30.0]
    assert torch.equal(grown["ctx_head.weight"][:3], state["ctx_head.weight"])
