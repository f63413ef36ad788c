"""Every ```bash and ```python block of README.md runs as written, so the README cannot drift.

Shell blocks run with bash in a temporary copy of the repository (what a fresh clone has:
README, examples, src with its weights), `.venv` linked to the environment running these
tests and the copy's `src` on PYTHONPATH. Python blocks run in order, in one namespace,
from the same folder. Lines in `SKIPPED` are not run (each says why); the skyroute
commands among them are still parsed by the real argument parser, and the make targets
must exist, so a skipped line cannot rot either.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"

#: Lines (by their start) that are not run, and why.
SKIPPED = {
    "make setup": "creates .venv and pip-installs torch and the package (minutes, network)",
    "make demo": "sets up .venv (minutes) and then runs the demo, which `skyroute demo` "
                 "tests cover",
    "make test": "runs this very test suite (would recurse)",
    "make bench": "runs every benchmark (minutes)",
    "source .venv/bin/activate": "changes the reader's shell only; the blocks use "
                                 ".venv/bin/skyroute",
    ".venv/bin/skyroute dataset make": "renders 40-300 scenes to disk (minutes)",
    ".venv/bin/skyroute train": "trains a model (minutes to an hour)",
    ".venv/bin/skyroute evaluate": "scores a model on many scenes (minutes)",
    ".venv/bin/skyroute movingai": "needs the Moving AI maps, which are not shipped",
    ".venv/bin/python benchmarks/": "benchmarks take minutes",
    ".venv/bin/skyroute view": "serves until stopped; tests/test_web_api.py and "
                               "tests/test_web_browser.py run it",
    "curl ": "asks the viewer started by the line above, which is not run here",
}


def blocks(text: str, lang: str) -> list[str]:
    return re.findall(rf"^```{lang}\n(.*?)^```", text, flags=re.S | re.M)


def logical_lines(block: str) -> list[str]:
    """Lines with backslash continuations joined."""
    return block.replace("\\\n", " ").splitlines()


def skip_reason(line: str) -> str | None:
    stripped = line.strip()
    return next((why for start, why in SKIPPED.items() if stripped.startswith(start)), None)


def test_readme_has_the_quick_start_blocks():
    text = README.read_text()
    shell = "\n".join(blocks(text, "bash"))
    assert blocks(text, "python"), "README has no python block"
    assert "examples/synthetic.jpg" in shell and "examples/dubai.jpg" in shell
    for line in logical_lines(shell):
        words = line.split()
        if words and "skyroute" in words[0]:
            assert words[0] == ".venv/bin/skyroute", f"not .venv/bin/skyroute: {line}"


def test_skipped_lines_still_parse():
    from skyroute.cli import build_parser

    makefile = (ROOT / "Makefile").read_text()
    for block in blocks(README.read_text(), "bash"):
        for line in logical_lines(block):
            if not skip_reason(line):
                continue
            words = shlex.split(line, comments=True)
            if words[0] == "make":
                assert re.search(rf"^{words[1]}:", makefile, re.M), f"no make target: {line}"
            elif words[0].endswith("skyroute"):
                build_parser().parse_args(words[1:])  # SystemExit (and a failure) if stale
            elif words[0].endswith("python"):
                assert (ROOT / words[1]).is_file(), f"no such script: {line}"


@pytest.fixture(scope="module")
def clone(tmp_path_factory):
    """A copy of the repository as a fresh clone has it, with `.venv` linked."""
    venv = Path(sys.prefix)
    if not (venv / "bin" / "skyroute").exists():
        pytest.skip("tests do not run inside a virtualenv with skyroute installed")
    dst = tmp_path_factory.mktemp("clone") / "skyroute"
    ignore = shutil.ignore_patterns(".git", ".venv", "data", "runs", "out", "*_out", ".*cache",
                                    "__pycache__", "*.egg-info")
    shutil.copytree(ROOT, dst, ignore=ignore)
    (dst / ".venv").symlink_to(venv, target_is_directory=True)
    return dst


def test_every_readme_block_runs_as_written(clone, monkeypatch):
    env = {**os.environ, "PYTHONPATH": str(clone / "src")}
    text = (clone / "README.md").read_text()
    outputs = []
    for block in blocks(text, "bash"):
        script = "\n".join(line for line in logical_lines(block) if not skip_reason(line))
        if not script.strip():
            continue
        done = subprocess.run(["bash", "-e", "-c", script], cwd=clone, env=env,
                              capture_output=True, text=True, timeout=600)
        assert done.returncode == 0, f"block failed:\n{script}\n{done.stdout}\n{done.stderr}"
        outputs.append(done.stdout + done.stderr)
    monkeypatch.chdir(clone)
    namespace: dict = {}
    for block in blocks(text, "python"):
        exec(compile(block, "README.md", "exec"), namespace)  # noqa: S102 - our own README
    # what the quick start promises: a route on the synthetic photo, in domain, and a
    # warning on the real one
    synthetic = json.loads((clone / "out/synthetic/summary.json").read_text())
    dubai = json.loads((clone / "out/dubai/summary.json").read_text())
    assert synthetic["in_domain"] is True and dubai["in_domain"] is False
    assert "skyroute: warning: this photo looks unlike" in "\n".join(outputs)
    assert (clone / "out/dubai_grid.png").is_file()
