"""ONNX Runtime on the CPU: the one way skyroute runs its graphs (no torch at inference).

The segmentation networks (`perception.onnx_runtime`) and the learned inpainter
(`occlusion.inpainter`) are ONNX graphs written by `io.onnx_proto` from their shipped
weights; `cpu_session` opens one with the options both rely on. `onnxruntime` is imported
on the first session, so importing this module costs nothing.
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING

import numpy as np

from skyroute.errors import SkyrouteError

if TYPE_CHECKING:
    import onnxruntime


def usable_threads(threads: int | None = None) -> int:
    """`threads`, checked (>= 1), or with None the CPUs this process may use.

    Examples
    --------
    >>> usable_threads(3), usable_threads() >= 1
    (3, True)
    """
    if threads is None:
        try:
            return len(os.sched_getaffinity(0))
        except AttributeError:  # macOS, Windows
            return os.cpu_count() or 1
    if isinstance(threads, bool) or not isinstance(threads, int | np.integer) or threads < 1:
        raise SkyrouteError(f"threads must be an integer >= 1, got {threads!r}")
    return int(threads)


def cpu_session(model: bytes, threads: int | None = None) -> onnxruntime.InferenceSession:
    """An ONNX Runtime session of `model` (ModelProto bytes) on the CPU.

    `threads` is the intra-op thread count (None: the CPUs this process may use). The
    session is sequential and does not spin while waiting (on a shared, busy core spinning
    threads only steal time from the one that works).

    Examples
    --------
    >>> from skyroute.io import onnx_proto as pb
    >>> g = pb.Graph()
    >>> _ = g.op("Neg", ["x"], "y")
    >>> s = cpu_session(g.model("neg", [pb.value_info("x", ["n"])],
    ...                         [pb.value_info("y", ["n"])]), threads=1)
    >>> s.run(None, {"x": np.ones(2, np.float32)})[0].tolist()
    [-1.0, -1.0]
    """
    import onnxruntime as ort  # 0.1-0.25 s: only when a network is loaded

    opts = ort.SessionOptions()
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.intra_op_num_threads = usable_threads(threads)
    opts.inter_op_num_threads = 1
    opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
    opts.log_severity_level = 3
    # no memory pattern: it pre-plans one block for every intermediate of the largest
    # run and keeps it (a 512² tile pair, amodal n = 20 and segmenter n = 2: peak RSS
    # 0.72 GB with it, 0.48 GB without, and 0.51 s against 0.67-0.76 s on 2 threads;
    # tiled 4096²: 2.38 GB with it, over the 2 GB goal)
    opts.enable_mem_pattern = False
    return ort.InferenceSession(model, opts, providers=["CPUExecutionProvider"])
