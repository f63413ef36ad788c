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

import torch.nn.functional as F  # noqa: E402

import skyroute  # noqa: E402
from skyroute.classes import NUM_CLASSES  # noqa: E402
from skyroute.errors import SkyrouteError  # noqa: E402
from skyroute.perception import onnx_runtime as orx  # noqa: E402
from skyroute.perception.netconfig import NetConfig, input_array  # noqa: E402
from skyroute.perception.network import SegNet, grow_classes  # noqa: E402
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
WEIGHTS = Path(skyroute.__file__).parent / "weights"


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
    from safetensors.numpy import load_file

    from skyroute.perception.predict import load_segmenter

    card = json.loads((WEIGHTS / f"segmenter-{name}.json").read_text())
    tensors = load_file(str(WEIGHTS / f"segmenter-{name}.safetensors"))
    tensors, cfg = orx.grow_class_arrays(tensors, NetConfig.from_dict(card["config"]),
                                         NUM_CLASSES)
    return load_segmenter(name).net.eval(), tensors, cfg


def torch_fuse(coarse: torch.Tensor, fine: torch.Tensor, size: tuple[int, int]):
    """Per-sample p and log p as `Segmenter._moments` computes them (fine cropped)."""
    h, w = fine.shape[-2:]
    ps, logps = [], []
    for s in range(coarse.shape[0]):
        logits = F.interpolate(coarse[s:s + 1], size=size, mode="bilinear")
        logp = torch.log_softmax(logits[0, :, :h, :w] + fine[0], 0)
        ps.append(logp.exp())
        logps.append(logp)
    return torch.stack(ps).numpy(), torch.stack(logps).numpy()


def compare(net: SegNet, rt: orx.OrtRuntime, x: np.ndarray, crop: tuple[int, int],
            n: int, noise: NoiseField) -> None:
    """trunk, branch and fuse of `rt` against `net` (torch, eval, inference mode)."""
    with torch.inference_mode():
        fine, f3, f4 = net.trunk(torch.from_numpy(x))
        inv_t = 1.0 / float(net.temperature)
        fine = fine * inv_t
        coarse = net.branch(f3, f4, n, noise) * inv_t
        h, w = crop
        fine_c = fine[..., :h, :w]
        p, logp = torch_fuse(coarse, fine_c, tuple(x.shape[-2:]))
    o_fine, o_f3, o_f4 = rt.trunk(x)
    for ours, theirs in ((o_fine, fine), (o_f3, f3), (o_f4, f4)):
        assert ours.dtype == np.float32 and ours.flags.c_contiguous
        np.testing.assert_allclose(ours, theirs.numpy(), rtol=0, atol=LOGIT_TOL)
    o_coarse = rt.branch(f3.numpy(), f4.numpy(), n, noise)
    assert o_coarse.shape == tuple(coarse.shape) and o_coarse.flags.c_contiguous
    np.testing.assert_allclose(o_coarse, coarse.numpy(), rtol=0, atol=LOGIT_TOL)
    p0 = p[:1]
    o_p, o_sum_p, o_d2, o_plogp = rt.fuse(coarse.numpy(), fine_c.numpy(), p0)
    np.testing.assert_allclose(o_p, p, rtol=0, atol=PROB_TOL)
    np.testing.assert_allclose(o_sum_p, p.sum(0), rtol=0, atol=n * PROB_TOL)
    np.testing.assert_allclose(o_d2, ((p - p0) ** 2).sum((0, 1)), rtol=0, atol=n * PROB_TOL)
    np.testing.assert_allclose(o_plogp, (p * logp).sum((0, 1)), rtol=0, atol=n * 1e-4)
    first = rt.fuse(coarse.numpy()[:1], fine_c.numpy(), None)
    np.testing.assert_array_equal(first[2], 0.0)
    np.testing.assert_allclose(first[0], p[:1], rtol=0, atol=PROB_TOL)


@pytest.mark.parametrize("cfg", [*CONFIGS.values(), NetConfig(num_classes=2)],
                         ids=[*CONFIGS, "two_classes"])
def test_param_shapes_are_the_state_dicts(cfg):
    with torch.device("meta"):
        want = [(k, tuple(v.shape)) for k, v in SegNet(cfg).state_dict().items()]
    assert list(orx.param_shapes(cfg).items()) == want


@pytest.mark.parametrize("name", [k for k in CONFIGS if k != "default"])
def test_random_networks_match_torch(name):
    cfg = CONFIGS[name]
    net = random_net(cfg)
    rt = orx.OrtRuntime(arrays(net), cfg, threads=1)
    assert rt.temperature == pytest.approx(0.8) and rt.config == cfg
    rng = np.random.default_rng(3)
    for shape, crop in (((48, 64), (41, 64)), ((16, 32), (16, 29))):  # 16²: f4 is 1×2
        x = rng.uniform(-1, 1, (1, cfg.in_channels) + shape).astype(np.float32)
        compare(net, rt, x, crop, 3, NoiseField(11, 32, 16))


def test_default_width_random_network_matches_torch():
    cfg = CONFIGS["default"]
    net = random_net(cfg, seed=4)
    rt = orx.OrtRuntime(arrays(net), cfg, threads=1)
    x = np.random.default_rng(5).uniform(-1, 1, (1, 3, 32, 48)).astype(np.float32)
    compare(net, rt, x, (32, 45), 4, NoiseField(2))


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
    compare(net, rt, x, (90, 120), 5, NoiseField(123, 64, 48))


def test_fused_moments_are_segmenters():
    """The ORT steps, chained as `Segmenter._moments` chains torch's, give its maps."""
    from skyroute.perception.predict import Segmenter

    net, tensors, cfg = shipped("default")
    rt = orx.OrtRuntime(tensors, cfg)
    rgb = np.random.default_rng(8).integers(0, 256, (1, 3, 70, 100)).astype(np.float32)
    n, noise = 6, NoiseField(9)
    with torch.inference_mode():
        mp, u, ment, _ = Segmenter(net)._moments(torch.from_numpy(rgb), n, noise, False)
    fine, f3, f4 = rt.trunk(input_array(rgb, cfg))
    fine = fine[..., :70, :100]
    coarse = rt.branch(f3, f4, n, noise)
    p0, sum_p, _, sum_plogp = rt.fuse(coarse[:1], fine, None)
    _, sp, sum_d2, spl = rt.fuse(coarse[1:], fine, p0[:1])
    mean_p = (sum_p + sp) / n
    shift = mean_p - p0[0]
    ours_u = np.clip((sum_d2 / n - (shift * shift).sum(0)) / cfg.num_classes, 0, None)
    np.testing.assert_allclose(mean_p, mp, rtol=0, atol=PROB_TOL)
    np.testing.assert_allclose(ours_u, u, rtol=0, atol=PROB_TOL)
    np.testing.assert_allclose((sum_plogp + spl) / -n, ment, rtol=0, atol=1e-4)


def test_grow_class_arrays_is_grow_classes():
    cfg = replace(CONFIGS["lean"], num_classes=3)
    net = random_net(cfg)
    want, want_cfg = grow_classes(net.state_dict(), cfg, 6)
    got, got_cfg = orx.grow_class_arrays(arrays(net), cfg, 6)
    assert got_cfg == want_cfg and list(got) == list(want)
    for k in want:
        np.testing.assert_array_equal(got[k], want[k].numpy())
    with pytest.raises(SkyrouteError, match="cannot shrink"):
        orx.grow_class_arrays(arrays(net), cfg, 2)


def test_bad_tensors_are_refused():
    cfg = CONFIGS["odd_p0"]
    good = arrays(random_net(cfg))
    bad = dict(good, **{"enc2.1.1.running_var": np.ones(3, np.float32)})
    with pytest.raises(SkyrouteError, match=r"'enc2\.1\.1\.running_var' is \[3\], not \[9\]"):
        orx.OrtRuntime(bad, cfg)
    missing = {k: v for k, v in good.items() if k != "ctx3.0.weight"}
    with pytest.raises(SkyrouteError, match="'ctx3.0.weight' is missing"):
        orx.OrtRuntime(missing, cfg)
    with pytest.raises(SkyrouteError, match="'extra' is not in the network"):
        orx.OrtRuntime(dict(good, extra=np.zeros(1)), cfg)
    with pytest.raises(SkyrouteError, match="temperature must be > 0"):
        orx.OrtRuntime(dict(good, temperature=np.float32(0.0)), cfg)
    rt = orx.OrtRuntime(good, cfg, threads=1)
    with pytest.raises(SkyrouteError, match="multiple of 16"):
        rt.trunk(np.zeros((1, 3, 24, 32), np.float32))
    with pytest.raises(SkyrouteError, match=r"must be \(1, 3, H, W\)"):
        rt.trunk(np.zeros((1, 5, 32, 32), np.float32))


def test_models_pass_the_onnx_checker():
    onnx = pytest.importorskip("onnx")
    cfg = CONFIGS["amodal_like"]
    t = arrays(random_net(cfg))
    for model in (orx.trunk_model(cfg, t), orx.branch_model(cfg, t), orx.fuse_model(cfg)):
        proto = onnx.load_from_string(model)
        onnx.checker.check_model(proto, full_check=True)
        assert proto.ir_version == 8 and proto.opset_import[0].version == 17


def test_runtime_imports_neither_torch_nor_onnx():
    program = (
        "import sys, numpy as np\n"
        "from skyroute.perception.netconfig import NetConfig\n"
        "from skyroute.perception.noise import NoiseField\n"
        "from skyroute.perception.onnx_runtime import OrtRuntime, param_shapes\n"
        "cfg = NetConfig(num_classes=3, widths=(4, 4, 4, 4, 4), branch_width=4)\n"
        "t = {k: np.full(s, 0.5, np.float32) for k, s in param_shapes(cfg).items()}\n"
        "rt = OrtRuntime(t, cfg, threads=1)\n"
        "fine, f3, f4 = rt.trunk(np.zeros((1, 3, 32, 32), np.float32))\n"
        "out = rt.fuse(rt.branch(f3, f4, 2, NoiseField(0)), fine, None)\n"
        "print(sorted(m for m in ('torch', 'onnx') if m in sys.modules), out[0].shape)\n"
    )
    src = str(Path(skyroute.__file__).resolve().parent.parent)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [src] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]))
    out = subprocess.run([sys.executable, "-c", program], capture_output=True, text=True,
                         env=env, timeout=60, check=True)
    assert out.stdout.strip() == "[] (2, 3, 32, 32)"
