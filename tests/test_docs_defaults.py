"""The viewer's docs and docstrings state the pipeline's defaults as the code has them (issue
32, case 10): the default λ and the risk measures offered."""

from __future__ import annotations

import inspect
import json
import re
from pathlib import Path

import skyroute.pipeline as pipeline
import skyroute.web.viewer as viewer_module
from skyroute import planning

ROOT = Path(__file__).resolve().parent.parent
VIEWER_MD = (ROOT / "docs" / "viewer.md").read_text(encoding="utf-8")
SUPERSCRIPTS = str.maketrans("⁰¹²³⁴⁵⁶⁷⁸⁹⁻", "0123456789-")


def number(text: str) -> float:
    """`10⁴` / `10^4` / `1e4` / `1000` as a float."""
    text = text.strip().rstrip(",.;)")
    m = re.fullmatch(r"10([⁰¹²³⁴⁵⁶⁷⁸⁹⁻]+)", text)
    if m:
        return 10.0 ** int(m.group(1).translate(SUPERSCRIPTS))
    return float(text.replace("^", "e").replace("10e", "1e"))


def stated_default_lambdas(text: str) -> list[float]:
    """Every default λ a text states: "default λ = X", "λ … (default X" on one line."""
    found = [number(m) for m in re.findall(r"default λ = (\S+)", text)]
    for line in text.splitlines():
        if "λ" in line:
            found += [number(m) for m in re.findall(r"\(default (10\S+?|\d+)[,)]", line)]
    return found


def test_the_viewer_docs_state_the_default_lambda():
    stated = stated_default_lambdas(VIEWER_MD)
    assert len(stated) >= 3  # the slider, the lam parameter, the uncertain threshold
    assert set(stated) == {pipeline.DEFAULT_LAMBDA}, stated
    src = inspect.getsource(viewer_module)
    assert set(stated_default_lambdas(src)) <= {pipeline.DEFAULT_LAMBDA}


def test_the_viewer_docs_list_the_risks_it_offers():
    m = re.search(r"`risks` \(`(\[.*?\])`", VIEWER_MD)
    assert m, "docs/viewer.md names the risks of /api/info"
    listed = json.loads(m.group(1))
    assert listed[0] == pipeline.DEFAULT_RISK and sorted(listed) == sorted(planning.RISKS)
    row = next(line for line in VIEWER_MD.splitlines() if line.startswith("| `risk` |"))
    assert all(f"`{r}`" in row for r in planning.RISKS)
    assert f"`{pipeline.DEFAULT_RISK}` (default)" in row


def test_pages_state_the_default_class_costs_in_full():
    """Where a page states the default class costs, the same paragraph (or table row) gives
    all of `default_costs()`: 1 navigable, 10 the rest, bare ground 3 and water never
    entered."""
    from skyroute.classes import default_costs, id_of

    costs = default_costs()
    assert costs[id_of("bare_ground")] == 3 and costs[id_of("water")] == float("inf")
    pages = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
    stated = [(page.name, " ".join(para.split())) for page in pages
              for para in re.split(r"\n\s*\n|\n(?=\|)", page.read_text(encoding="utf-8"))
              if re.search(r"\b1 (for )?navigable", para)]
    assert len(stated) >= 3
    for name, para in stated:
        assert "bare ground 3" in para and "water" in para, f"{name}: {para[:200]}"
