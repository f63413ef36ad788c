"""Speed of the segmentation network on ONNX Runtime (`perception.onnx_runtime`) against torch.

    .venv/bin/python benchmarks/bench_runtime.py [--weights default,amodal]
        [--sizes 512,1024] [--samples 20] [--threads N] [--repeats 5]

Prints one row per shipped network, image size and step: the median wall time over
`repeats` (after one warm-up) of torch (`SegNet`, the trunk on channels-last input as
`TorchRuntime` runs it; the fusion of the samples one at a time in torch, as `predict` did
before the moments kernel) and of the runtime `predict` uses now (`OrtRuntime`'s trunk and
branch; the fusion in one numba pass, `_moments.fused_moments`), and their ratio; then the
time to build an `OrtRuntime` (graphs and sessions). Both use `threads` threads (default:
the CPUs this process may use). Images are random pixels: the work does not depend on them.
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable

import numpy as np

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # as the CLI runs torch

import torch  # noqa: E402
import torch.nn.functional as F  # noqa: E402

from skyroute.classes import NUM_CLASSES  # noqa: E402
from skyroute.perception._moments import fused_moments  # noqa: E402
from skyroute.perception.load import load_segmenter  # noqa: E402
from skyroute.perception.netconfig import NetConfig, grow_class_arrays, input_array  # noqa: E402
from skyroute.perception.noise import NoiseField  # noqa: E402
from skyroute.perception.onnx_runtime import OrtRuntime  # noqa: E402


def median_time(fn: Callable[[], object], repeats: int) -> float:
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def shipped_arrays(name: str) -> tuple[dict[str, np.ndarray], NetConfig]:
    from skyroute.io.weights import load_weights

    tensors, card = load_weights(f"segmenter-{name}", framework="numpy")  # checksummed
    return grow_class_arrays(tensors, NetConfig.from_dict(card["config"]), NUM_CLASSES)


def torch_fuse(fine: torch.Tensor, coarse: torch.Tensor, size: tuple[int, int]) -> None:
    """`Segmenter._moments`'s loop over the samples (running sums, no kept samples)."""
    k, h, w = fine.shape[1:]
    sum_p, sum_d2, sum_plogp = torch.zeros((k, h, w)), torch.zeros((h, w)), torch.zeros((h, w))
    p0 = None
    for s in range(coarse.shape[0]):
        logits = F.interpolate(coarse[s:s + 1], size=size, mode="bilinear")
        logp = torch.log_softmax(logits[0, :, :h, :w].add_(fine[0]), 0)
        p = logp.exp()
        sum_plogp += (p * logp).sum(0)
        sum_p += p
        if p0 is None:
            p0 = p
        else:
            d = p - p0
            sum_d2 += (d * d).sum(0)


def fused(fine: np.ndarray, coarse: np.ndarray) -> None:
    """The fusion as `predict` runs it now: one numba pass (no kept samples)."""
    k, h, w = fine.shape[1:]
    fused_moments(coarse, fine[0], np.empty((0, k, h, w), np.float32))


def bench_size(net: torch.nn.Module, rt: OrtRuntime, size: int, n: int,
               repeats: int) -> list[tuple[str, float, float]]:
    """`(step, torch s, ORT s)` rows of one network at `size`²."""
    rgb = np.random.default_rng(size).integers(0, 256, (1, 3, size, size), np.uint8)
    xp = input_array(rgb, rt.config, (size / 2 - 0.5, size / 2 - 0.5))
    noise = NoiseField(1)
    inv_t = 1.0 / float(net.temperature)
    with torch.inference_mode():
        xt = torch.from_numpy(xp)

        def t_trunk() -> tuple[torch.Tensor, ...]:
            return tuple(t.contiguous() for t in net.trunk(
                xt.contiguous(memory_format=torch.channels_last)))

        fine, f3, f4 = t_trunk()
        coarse = net.branch(f3, f4, n, noise).mul_(inv_t)
        fine = fine.mul_(inv_t)
        tt = median_time(t_trunk, repeats)
        tb = median_time(lambda: net.branch(f3, f4, n, noise).mul_(inv_t), repeats)
        tf = median_time(lambda: torch_fuse(fine, coarse, (size, size)), repeats)
    o_fine, o_f3, o_f4 = rt.trunk(xp)
    o_coarse = rt.branch(o_f3, o_f4, n, noise)
    ot = median_time(lambda: rt.trunk(xp), repeats)
    ob = median_time(lambda: rt.branch(o_f3, o_f4, n, noise), repeats)
    of = median_time(lambda: fused(o_fine, o_coarse), repeats)
    return [("trunk", tt, ot), (f"branch (n={n})", tb, ob),
            (f"fuse (n={n})", tf, of), ("total", tt + tb + tf, ot + ob + of)]


def bench(name: str, sizes: list[int], n: int, threads: int, repeats: int
          ) -> list[tuple[str, int, str, float, float]]:
    """Rows `(network, size, step, torch s, ORT s)`; size 0: the session creation."""
    net = load_segmenter(name).net.eval()
    tensors, cfg = shipped_arrays(name)
    create = median_time(lambda: OrtRuntime(tensors, cfg, threads), repeats)
    rt = OrtRuntime(tensors, cfg, threads)
    rows = [(name, 0, "create session", float("nan"), create)]
    for size in sizes:
        rows += [(name, size, *r) for r in bench_size(net, rt, size, n, repeats)]
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--weights", default="default,amodal")
    ap.add_argument("--sizes", default="512,1024")
    ap.add_argument("--samples", type=int, default=20)
    ap.add_argument("--threads", type=int, default=len(os.sched_getaffinity(0)))
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    import numba

    numba.set_num_threads(min(a.threads, numba.config.NUMBA_NUM_THREADS))
    print(f"threads {a.threads}, median of {a.repeats}, torch {torch.__version__}")
    print(f"{'network':>8} {'size':>5} {'step':<24} {'torch (s)':>10} {'now (s)':>9} "
          f"{'now/torch':>9}")
    for name in a.weights.split(","):
        for net, size, step, t, o in bench(name, [int(s) for s in a.sizes.split(",")],
                                           a.samples, a.threads, a.repeats):
            side = f"{size}²" if size else ""
            ratio = f"{o / t:9.2f}" if np.isfinite(t) else f"{'':>9}"
            tcol = f"{t:10.3f}" if np.isfinite(t) else f"{'':>10}"
            print(f"{net:>8} {side:>5} {step:<24} {tcol} {o:9.3f} {ratio}", flush=True)


if __name__ == "__main__":
    main()
