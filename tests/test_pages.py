"""The pages for users keep their shape: a short README whose links land on real headings,
API pages that name modules that exist, and no development history in the pages or the
model cards (what changed goes in CHANGELOG.md, by version).

`mkdocs build --strict` (run by `make test`) checks the links inside docs/; these tests
check what it does not see: the README, the model cards and the API pages' targets.
"""

from __future__ import annotations

import importlib.util
import json
import re
import unicodedata
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
DOCS = ROOT / "docs"
CARDS = sorted((ROOT / "src" / "skyroute" / "weights").glob("*.json"))

#: Words that tell how the work went rather than what the tool does.
HISTORY = re.compile(
    r"\b(sessions?|eleventh|twelfth|we tried|r[256][abc]|stage [a-z]\d)\b", re.IGNORECASE)


def slug(heading: str) -> str:
    """The anchor Python-Markdown's toc (MkDocs) gives a heading."""
    text = re.sub(r"[`*]", "", heading)
    text = unicodedata.normalize("NFKD", text).encode("ascii", "ignore").decode("ascii")
    text = re.sub(r"[^\w\s-]", "", text).strip().lower()
    return re.sub(r"[-\s]+", "-", text)


def anchors(page: Path) -> set[str]:
    text = re.sub(r"^```.*?^```", "", page.read_text(encoding="utf-8"), flags=re.S | re.M)
    return {slug(m) for m in re.findall(r"^#{1,6} (.+)$", text, flags=re.M)}


def test_slug_matches_mkdocs_for_a_heading_with_code():
    assert slug("Routes: `skyroute evaluate perception`") == "routes-skyroute-evaluate-perception"
    assert slug("The paper's experiments") == "the-papers-experiments"


def test_readme_is_short_and_has_one_results_table():
    text = README.read_text(encoding="utf-8")
    assert len(text.splitlines()) <= 250
    results = text.split("## Results", 1)[1].split("\n## ", 1)[0]
    header_rows = [line for line in results.splitlines() if line.startswith("|---")]
    assert len(header_rows) == 1, "the headline results are one table"
    rows = [line for line in results.splitlines() if line.startswith("| ") and "---" not in line]
    assert all("`" in row.split("|")[-3] for row in rows[1:]), "every row names its command"


def test_readme_links_land_on_pages_and_headings():
    links = re.findall(r"\]\((docs/[^)#\s]+)(?:#([^)\s]+))?\)", README.read_text(encoding="utf-8"))
    assert links
    for path, anchor in links:
        page = ROOT / path
        assert page.is_file(), path
        if anchor:
            assert anchor in anchors(page), f"{path}#{anchor}"


def test_api_pages_name_modules_that_exist():
    targets = [m for page in sorted((DOCS / "api").glob("*.md"))
               for m in re.findall(r"^::: (\S+)$", page.read_text(encoding="utf-8"), re.M)]
    assert "skyroute.pipeline" in targets and "skyroute.planning" in targets
    for name in targets:
        assert importlib.util.find_spec(name) is not None, name


def test_pages_and_model_cards_tell_no_development_history():
    pages = [README, ROOT / "examples" / "README.md", *sorted(DOCS.rglob("*.md"))]
    for page in pages:
        for n, line in enumerate(page.read_text(encoding="utf-8").splitlines(), 1):
            assert not HISTORY.search(line), f"{page.relative_to(ROOT)}:{n}: {line.strip()}"
    for card in CARDS:
        for key, value in json.loads(card.read_text(encoding="utf-8")).items():
            if isinstance(value, str):
                assert not HISTORY.search(value), f"{card.name} {key}: {HISTORY.search(value)[0]}"


def test_changelog_is_by_version():
    text = (ROOT / "CHANGELOG.md").read_text(encoding="utf-8")
    versions = re.findall(r"^## (.+)$", text, flags=re.M)
    assert versions[0] == "Unreleased"
    assert all(re.fullmatch(r"\d+\.\d+\.\d+ — \d{4}-\d\d-\d\d", v) for v in versions[1:])
    assert len(versions) >= 2
