"""SIGTERM and Ctrl-C at many points of a real `skyroute plan` (the shipped networks, 200
MC samples of the example photo): exit 143 or 130, one line, no traceback, nothing left in
--out (issue 32, case 1). The signal may land anywhere, inside a compiled numba call
included; a run that finished before its signal came must have written everything."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PHOTO = ROOT / "examples" / "synthetic.jpg"
#: The whole test stops sending signals after this many seconds (the machine is shared).
BUDGET_S = 150.0
EXPECTED = {signal.SIGTERM: (143, "skyroute: terminated"),
            signal.SIGINT: (130, "skyroute: interrupted")}


def _plan(out: Path) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    code = "import sys; from skyroute.cli import run; sys.argv[0] = 'skyroute'; run()"
    return subprocess.Popen(
        [sys.executable, "-c", code, "plan", str(PHOTO), "--start", "40,495", "--goal",
         "495,16", "--samples", "200", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)


@pytest.mark.skipif(not PHOTO.exists(), reason="needs the example photo")
def test_a_signal_anywhere_in_a_run_is_one_line_and_leaves_nothing(tmp_path):
    t0 = time.monotonic()
    proc = _plan(tmp_path / "whole")
    proc.communicate(timeout=300)
    whole = time.monotonic() - t0  # how long a run takes on this machine now
    assert proc.returncode == 0
    # signals spread over the run (the first two while the modules and networks load),
    # scaled to its length so that a busy machine shifts them all alike
    points = [max(0.5, whole * f) for f in (0.04, 0.08, 0.15, 0.25, 0.35, 0.45, 0.55, 0.65,
                                            0.75, 0.85, 0.95)]
    cases, i = [], 0
    while time.monotonic() - t0 < BUDGET_S and i < 2 * len(points):
        sig = (signal.SIGTERM, signal.SIGINT)[i % 2]
        delay = points[i // 2]
        out = tmp_path / f"o{i}"
        proc = _plan(out)
        time.sleep(delay)
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=120)
        cases.append((sig.name, round(delay, 2), proc.returncode))
        if proc.returncode == 0:  # it finished first: then every file is there
            assert len(list(out.iterdir())) >= 7, err
        else:
            code, line = EXPECTED[sig]
            lines = err.strip().splitlines()
            # the signal adds one line; notes the run printed before it may precede it
            assert (proc.returncode, lines[-1]) == (code, line), (sig.name, delay, err)
            assert all(x.startswith("skyroute: note: ") for x in lines[:-1]), err
            assert not out.exists(), (sig.name, delay, list(out.iterdir()))
        i += 1
    interrupted = [c for c in cases if c[2] != 0]
    assert len(interrupted) >= 8, cases  # most signals landed mid-run
