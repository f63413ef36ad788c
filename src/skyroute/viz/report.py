"""Pages of sections as Markdown and HTML: the evaluation's report and the demo's.

A section is `(title, paragraphs, tables[, images])`: paragraphs are Markdown text (bold
and code spans only), tables `(header, rows)` of strings, images file names beside the
page. One renderer draws every report, so all of them look alike and escape alike.
"""

from __future__ import annotations

import html
import re
from collections.abc import Sequence

STYLE = ("body{font-family:sans-serif;max-width:1300px;margin:auto;padding:1em}"
         "table{border-collapse:collapse;margin:0.5em 0}"
         "td,th{border:1px solid #bbb;padding:2px 6px;font-size:13px}"
         "img{max-width:100%}")


def markdown_table(header: Sequence[str], body: Sequence[Sequence[str]]) -> str:
    """A GitHub-flavoured Markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in body]
    return "\n".join(lines)


def html_table(header: Sequence[str], body: Sequence[Sequence[str]]) -> str:
    """The same table as HTML."""
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    rows = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in row) + "</tr>"
                   for row in body)
    return f"<table><tr>{head}</tr>{rows}</table>"


def _parts(section):
    title, paras, tables = section[:3]
    imgs = section[3] if len(section) > 3 else []
    return title, paras, tables, imgs


def markdown_page(heading: str, sections: Sequence[tuple]) -> str:
    """The sections as one Markdown page under the heading.

    Examples
    --------
    >>> print(markdown_page("Run", [("Setting", ["two **scenes**"], [(["a"], [["1"]])])]))
    # Run
    <BLANKLINE>
    ## Setting
    <BLANKLINE>
    two **scenes**
    <BLANKLINE>
    | a |
    |---|
    | 1 |
    <BLANKLINE>
    """
    out = [f"# {heading}", ""]
    for sec in sections:
        title, paras, tables, imgs = _parts(sec)
        out += [f"## {title}", ""]
        for p in paras:
            out += [p, ""]
        for h, b in tables:
            out += [markdown_table(h, b), ""]
        for name in imgs:
            out += [f"![{name}]({name})", ""]
    return "\n".join(out)


def inline_markdown(text: str) -> str:
    """Markdown bold and code spans to HTML (the reports use only these), escaped.

    Examples
    --------
    >>> inline_markdown("**λ** < `1`")
    '<b>λ</b> &lt; <code>1</code>'
    """
    t = html.escape(text)
    t = re.sub(r"\*\*(.+?)\*\*", r"<b>\1</b>", t)
    return re.sub(r"`(.+?)`", r"<code>\1</code>", t)


def html_page(title: str, heading: str, sections: Sequence[tuple]) -> str:
    """The sections as one HTML page (`title` in the browser's tab, `heading` on top)."""
    body = [f"<h1>{html.escape(heading, quote=False)}</h1>"]
    for sec in sections:
        t, paras, tables, imgs = _parts(sec)
        body.append(f"<h2>{html.escape(t)}</h2>")
        body += [f"<p>{inline_markdown(p)}</p>" for p in paras]
        body += [html_table(h, b) for h, b in tables]
        body += [f'<p><img src="{html.escape(n)}" alt="{html.escape(n)}"></p>' for n in imgs]
    return ("<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\">"
            f"<title>{html.escape(title, quote=False)}</title><style>{STYLE}</style></head><body>\n"
            + "\n".join(body) + "\n</body></html>\n")
