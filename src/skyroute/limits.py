"""What skyroute accepts: the bounds of every numeric option, and the memory check.

A bound here is the line between a job that makes sense and one that would overflow, run
for days or eat the machine's memory; each says why it sits where it does. Every command
reads its limits from this module, so the CLI, the library and docs/pipeline.md agree.
"""

from __future__ import annotations

import math
import numbers
import os

from skyroute.errors import SkyrouteError

#: Seeds feed numpy's and torch's generators, whose seeds are at most 64 bits.
MAX_SEED = 2**64 - 1
#: MC-dropout samples: the paper uses 20; past a thousand the mean and variance no longer
#: change in the third digit, and memory grows with every sample.
MAX_SAMPLES = 1000
#: Image side in pixels: of an input image (at most `MAX_SIDE`² pixels; larger ones would
#: need gigabytes for the per-class probability maps) and of a rendered scene. The networks
#: need some context to see a road.
MIN_SIDE = 16
MAX_SIDE = 4096
#: Mask dilation kernel side: past twice the largest image side every kernel covers the
#: whole image anyway.
MAX_KERNEL = 2 * MAX_SIDE + 1
#: Metres per pixel: from 0.1 mm (a close-up) to 10 km (coarser than any map); outside this
#: lengths and map coordinates overflow or vanish.
MIN_RESOLUTION_M = 1e-4
MAX_RESOLUTION_M = 1e4
#: Largest finite class cost (and risk weight λ): a route's cost sums up to millions of
#: cells, and larger costs would overflow to inf or drown every other difference.
MAX_COST = 1e6
MAX_LAMBDA = 1e9
#: Memory below this needs no check (reading the free memory costs more than it saves).
SMALL_JOB_BYTES = 256 << 20


def check_range(value, what: str, lo: float | None = None, hi: float | None = None, *,
                integer: bool = False, above: bool = False):
    """`value` itself when it is a finite number in `[lo, hi]` (`(lo, hi]` with
    `above`), else a `SkyrouteError` naming `what` and the range."""
    problem = range_problem(value, lo, hi, integer=integer, above=above)
    if problem:
        raise SkyrouteError(f"{what} {problem}, got {value!r}")
    return value


def check_cost(value, what: str) -> float:
    """A class cost as a float: a number in 0..`MAX_COST`, or inf (lethal: never entered).
    Strings, booleans and NaN are refused; the message names `what` and the value exactly.

    Examples
    --------
    >>> check_cost(5, "road"), check_cost(float("inf"), "water")
    (5.0, inf)
    >>> check_cost("5", "road")
    Traceback (most recent call last):
    ...
    skyroute.errors.SkyrouteError: road must be a number or inf, got '5'
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise SkyrouteError(f"{what} must be a number or inf, got {value!r}")
    if value == math.inf:
        return math.inf
    if math.isnan(value) or not 0 <= value <= MAX_COST:
        raise SkyrouteError(f"{what} must be >= 0 and <= {_fmt(MAX_COST)} (or inf: lethal), "
                            f"got {value!r}")
    return float(value)


def check_seed(seed, what: str = "seed") -> int:
    """A seed as an int in 0..2**64-1 (what numpy and torch accept)."""
    return int(check_range(seed, what, 0, MAX_SEED, integer=True))


def range_problem(value, lo, hi, *, integer: bool, above: bool) -> str | None:
    """What is wrong with `value` for the range, or None."""
    ok_type = numbers.Integral if integer else numbers.Real
    if isinstance(value, bool) or not isinstance(value, ok_type) \
            or (not integer and not math.isfinite(value)):
        return "must be a whole number" if integer else "must be a finite number"
    if lo is not None and (value <= lo if above else value < lo):
        return f"must be {'>' if above else '>='} {_fmt(lo)}"
    if hi is not None and value > hi:
        return f"must be <= {_fmt(hi)}"
    return None


def _fmt(v: float) -> str:
    return str(v) if isinstance(v, int) else f"{v:g}"


# --------------------------------------------------------------------------- memory


def available_bytes() -> int | None:
    """Memory this process may still take: the smaller of the system's available memory and
    what its cgroup (container) limit leaves; `None` where neither can be read."""
    found = []
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    found.append(int(line.split()[1]) * 1024)
                    break
    except (OSError, ValueError, IndexError):
        try:
            found.append(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
        except (OSError, ValueError, AttributeError):
            pass
    try:
        with open("/sys/fs/cgroup/memory.max") as f:
            limit = f.read().strip()
        if limit != "max":
            with open("/sys/fs/cgroup/memory.current") as f:
                found.append(int(limit) - int(f.read().strip()))
    except (OSError, ValueError):
        pass
    return min(found) if found else None


def check_memory(need_bytes: float, job: str, hint: str) -> None:
    """Refuse, before it starts, a job whose estimated memory exceeds what is available.

    `job` says what would run ("segmenting 4096x4096 pixels with 1000 MC samples"), `hint`
    what to change ("use fewer --samples or a smaller image").
    """
    if need_bytes < SMALL_JOB_BYTES:
        return
    have = available_bytes()
    if have is not None and need_bytes > have:
        raise SkyrouteError(
            f"not enough memory: {job} needs about {_size(need_bytes)}, this machine has "
            f"{_size(max(have, 0))} available; {hint}")


def _size(n: float) -> str:
    for unit, scale in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6)):
        if n >= scale:
            return f"{n / scale:.1f} {unit}"
    return f"{n / 1e3:.0f} kB"
