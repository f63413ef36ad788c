"""Record a fixed set of outputs, or compare two recordings byte for byte.

The outputs of a structure change must stay the same. This writes, with the code on
PYTHONPATH: a rendered scene (`skyroute render`), a one-scene dataset (`skyroute dataset
make`), a `skyroute plan` run on examples/synthetic.jpg with a fixed seed, the demo on a
small fixed scene and a small `skyroute evaluate --quick`. Then `compare A B` says which
files match byte for byte and, for the rest, whether they match once the measured times are
left out (JSON keys in `TIMING_KEYS`, HTML lines that list timings), and which lines differ.
Every command runs inside the recording folder with relative output paths, so that the
command lines recorded in the outputs are the same in both recordings.

    PYTHONPATH=/path/to/old/src python tools/identical_check.py record /tmp/before
    PYTHONPATH=src python tools/identical_check.py record /tmp/after
    python tools/identical_check.py compare /tmp/before /tmp/after
"""

from __future__ import annotations

import difflib
import json
import re
import subprocess
import sys
from pathlib import Path

EXAMPLE = str(Path(__file__).resolve().parents[1] / "examples" / "synthetic.jpg")
#: What is measured, not computed: left out by the second comparison.
TIMING_KEYS = {"timings_s", "seconds", "seconds_per_scene", "written_at_unix"}
TIMING_LINE = re.compile(r"Timings:|seconds|timings", re.IGNORECASE)
#: The evaluation's report states its run time in its first paragraph ("12 s in all").
RUN_TIME = re.compile(r"\d+ s in all")

COMMANDS = {
    "render": ["render", "--seed", "200003", "--size", "256", "--out", "render.png"],
    "dataset": ["dataset", "make", "--out", "dataset", "--count", "1", "--seed",
                "200001", "--size", "128", "--quiet"],
    "plan": ["plan", EXAMPLE, "--start", "40,495", "--goal", "495,16",
             "--seed", "3", "--samples", "4", "--out", "plan", "--quiet"],
    "plan-inpaint": ["plan", EXAMPLE, "--start", "40,495", "--goal",
                     "495,16", "--perception", "inpaint", "--seed", "3", "--samples", "4",
                     "--out", "plan-inpaint", "--quiet"],
    "demo": ["demo", "--seed", "200007", "--size", "128", "--points", "3", "--samples", "4",
             "--out", "demo", "--quiet"],
    "evaluate": ["evaluate", "--quick", "--size", "128", "--samples", "4",
                 "--table-samples", "2", "--lams", "0,1000", "--out", "evaluate",
                 "--quiet"],
}


def record(out: Path, only: list[str]) -> int:
    out.mkdir(parents=True, exist_ok=True)
    skyroute = [sys.executable, "-c", "import sys; from skyroute.cli import main; "
                "sys.exit(main())"]
    for name, args in COMMANDS.items():
        if only and name not in only:
            continue
        done = subprocess.run(skyroute + list(args), capture_output=True, text=True, cwd=out)
        (out / f"{name}.stdout").write_text(done.stdout)
        (out / f"{name}.stderr").write_text(done.stderr)
        print(f"{name}: exit {done.returncode}")
        if done.returncode:
            print(done.stderr[-2000:])
    return 0


def compare(a: Path, b: Path) -> int:
    files_a = {p.relative_to(a) for p in a.rglob("*") if p.is_file()}
    files_b = {p.relative_to(b) for p in b.rglob("*") if p.is_file()}
    same = timing_only = differ = 0
    for rel in sorted(files_a | files_b):
        if rel not in files_a or rel not in files_b:
            print(f"ONLY IN {'A' if rel in files_a else 'B'}: {rel}")
            differ += 1
            continue
        x, y = (a / rel).read_bytes(), (b / rel).read_bytes()
        if x == y:
            same += 1
            continue
        if _untimed(x, rel.suffix) == _untimed(y, rel.suffix):
            timing_only += 1
            print(f"SAME APART FROM TIMINGS: {rel}")
            continue
        differ += 1
        print(f"DIFFERS: {rel}")
        try:
            lines = difflib.unified_diff(x.decode().splitlines(), y.decode().splitlines(),
                                         lineterm="", n=0)
            for line in list(lines)[2:40]:
                print(f"    {line[:160]}")
        except UnicodeDecodeError:
            print("    (binary)")
    print(f"{same} files identical, {timing_only} identical apart from measured times, "
          f"{differ} differ")
    return 1 if differ else 0


def _untimed(data: bytes, suffix: str):
    """The file without what is measured rather than computed."""
    if suffix == ".json":
        def drop(v):
            if isinstance(v, dict):
                return {k: drop(x) for k, x in v.items() if k not in TIMING_KEYS}
            if isinstance(v, list):
                return [drop(x) for x in v]
            return v
        return drop(json.loads(data))
    try:
        lines = data.decode().splitlines()
    except UnicodeDecodeError:
        return data
    return [RUN_TIME.sub("N s in all", line) for line in lines if not TIMING_LINE.search(line)]


if __name__ == "__main__":
    if len(sys.argv) >= 3 and sys.argv[1] == "record":
        sys.exit(record(Path(sys.argv[2]).resolve(), sys.argv[3:]))
    if len(sys.argv) == 4 and sys.argv[1] == "compare":
        sys.exit(compare(Path(sys.argv[2]), Path(sys.argv[3])))
    sys.exit(__doc__)
