"""The segmentation network run by torch: where onnxruntime is missing, or asked for.

Same numbers as `onnx_runtime` to about 1e-5 (tests/test_onnx_runtime.py); torch stays the
network of training and of every tool that needs gradients.
"""

from __future__ import annotations

import numpy as np
import torch

from skyroute.perception.netconfig import NetConfig
from skyroute.perception.network import SegNet
from skyroute.perception.noise import NoiseField


class TorchRuntime:
    """`protocols.NetRuntime` over a torch `SegNet` (put in eval mode).

    Examples
    --------
    >>> from skyroute.perception.netconfig import NetConfig
    >>> rt = TorchRuntime(SegNet(NetConfig(num_classes=3, widths=(4, 4, 8, 8, 8),
    ...                                    branch_width=4)))
    >>> fine, f3, f4 = rt.trunk(np.zeros((1, 3, 32, 48), np.float32))
    >>> fine.shape, f3.shape, f4.shape
    ((1, 3, 32, 48), (1, 8, 4, 6), (1, 8, 2, 3))
    """

    def __init__(self, net: SegNet) -> None:
        self.net = net.eval()

    @property
    def config(self) -> NetConfig:
        return self.net.config

    @property
    def temperature(self) -> float:
        return float(self.net.temperature)

    def torch_module(self) -> SegNet:
        return self.net

    def trunk(self, xp: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The trunk on channels-last input: oneDNN runs it faster so (0.87 × and 0.94 ×
        the time for the shipped networks at 512² on an AVX2 CPU, `bench_segment.py
        --layout`; logits within 1e-5 of the NCHW pass)."""
        with torch.inference_mode():
            x = torch.from_numpy(xp).contiguous(memory_format=torch.channels_last)
            fine, f3, f4 = self.net.trunk(x)
            fine = fine.mul(1.0 / self.temperature)
            return tuple(np.ascontiguousarray(t.contiguous().numpy()) for t in (fine, f3, f4))

    def branch(self, f3: np.ndarray, f4: np.ndarray, n: int, noise: NoiseField
               ) -> np.ndarray:
        with torch.inference_mode():
            coarse = self.net.branch(torch.from_numpy(f3), torch.from_numpy(f4), n, noise)
            return coarse.mul_(1.0 / self.temperature).contiguous().numpy()
