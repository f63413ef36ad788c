"""One line on the machine a benchmark ran on, for its header.

Timings from two machines only compare when the line agrees: the CPU model and whether it
has AVX-512 change torch's import and convolution times (`plan`'s import of torch took
3.09 s on the sixth session's AVX2-only EPYC against 1.65 s on the AVX-512 machine before).
"""

from __future__ import annotations

import os

from skyroute.machine import cpu_model, vector_extension

_VECTOR = {"avx512": "AVX-512", "avx2": "AVX2, no AVX-512", None: "no AVX2"}


def describe() -> str:
    """`"2 CPUs (AMD EPYC, AVX2, no AVX-512), load average 0.9"` or as much as is known."""
    what = ", ".join(v for v in (cpu_model(), _VECTOR[vector_extension()]) if v)
    load = f", load average {os.getloadavg()[0]:.1f}" if hasattr(os, "getloadavg") else ""
    return f"{os.cpu_count()} CPUs ({what}){load}"
