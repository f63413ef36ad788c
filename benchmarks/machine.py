"""One line on the machine a benchmark ran on, for its header.

Timings from two machines only compare when the line agrees: the CPU model and whether it
has AVX-512 change torch's import and convolution times (`plan`'s import of torch took
3.09 s on the sixth session's AVX2-only EPYC against 1.65 s on the AVX-512 machine before).
"""

from __future__ import annotations

import os
from pathlib import Path


def describe() -> str:
    """`"2 CPUs (AMD EPYC, AVX2, no AVX-512), load average 0.9"` or as much as is known."""
    model = None
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        try:
            from numpy._core._multiarray_umath import __cpu_features__ as cpu
        except ImportError:  # numpy 1.x
            from numpy.core._multiarray_umath import __cpu_features__ as cpu
        vector = "AVX-512" if cpu.get("AVX512F") else ("AVX2, no AVX-512" if cpu.get("AVX2")
                                                       else "no AVX2")
    except ImportError:
        vector = None
    what = ", ".join(v for v in (model, vector) if v)
    load = f", load average {os.getloadavg()[0]:.1f}" if hasattr(os, "getloadavg") else ""
    return f"{os.cpu_count()} CPUs" + (f" ({what})" if what else "") + load
