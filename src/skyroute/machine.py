"""What the CPU computes with: its model and its widest vector extension.

The last bits of numpy's and OpenCV's transcendental functions (sin, exp, …) and the speed
of torch's import and convolutions depend on them, so a bit-identical check or a timing
only compares with one made on the same kind of machine.
"""

from __future__ import annotations

from pathlib import Path

try:
    from numpy._core._multiarray_umath import __cpu_features__ as _CPU
except ImportError:  # numpy 1.x
    from numpy.core._multiarray_umath import __cpu_features__ as _CPU


def vector_extension() -> str | None:
    """`"avx512"`, `"avx2"` or None (another CPU): numpy's own dispatch choice.

    Examples
    --------
    >>> vector_extension() in ("avx512", "avx2", None)
    True
    """
    if _CPU.get("AVX512F"):
        return "avx512"
    return "avx2" if _CPU.get("AVX2") else None


def cpu_model() -> str | None:
    """The CPU's model name from /proc/cpuinfo (None where there is none).

    Examples
    --------
    >>> cpu_model() is None or isinstance(cpu_model(), str)
    True
    """
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return None
