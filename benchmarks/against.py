"""`plan_path` of another checkout, timed in a worker process, for `bench_planning.py
--against DIR` (one interpreter cannot import two versions of skyroute)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np

WORKER = """
import sys, time
import numpy as np
from skyroute.planning import plan_path, warmup
warmup()
print("ready", flush=True)
cost = None
for line in sys.stdin:
    cmd = line.split()
    if cmd[0] == "load":
        cost = np.load(cmd[1])
        print("ok", flush=True)
    else:
        r0, c0, r1, c1 = map(int, cmd[1:])
        t = time.perf_counter()
        p = plan_path(cost, (r0, c0), (r1, c1))
        print((time.perf_counter() - t) * 1e3, repr(p.cost), flush=True)
"""


class Against:
    """`plan_path` of another checkout, in a worker process: it times each query itself
    (pipes excluded) on maps it loads from .npy files."""

    def __init__(self, root: str, tmp: str) -> None:
        env = dict(os.environ, PYTHONPATH=str(Path(root).resolve() / "src"))
        self.proc = subprocess.Popen([sys.executable, "-c", WORKER], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, text=True, env=env)
        self.tmp = tmp
        assert self.proc.stdout.readline().strip() == "ready"

    def _ask(self, line: str) -> str:
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()
        return self.proc.stdout.readline().strip()

    def load(self, cost: np.ndarray) -> None:
        path = os.path.join(self.tmp, "map.npy")
        np.save(path, cost)
        assert self._ask(f"load {path}") == "ok"

    def plan(self, s, g) -> tuple[float, float]:
        ms, cost = self._ask(f"plan {s[0]} {s[1]} {g[0]} {g[1]}").split()
        return float(ms), float(cost)

    def close(self) -> None:
        self.proc.stdin.close()
        self.proc.wait()
