"""Rows of results as CSV text: the one CSV writer of the reports (the demo's and the
evaluation's)."""

from __future__ import annotations

import csv
import io
from collections.abc import Mapping, Sequence

import numpy as np


def csv_text(rows: Sequence[Mapping], columns: Sequence[str] | None = None,
             formats: Mapping[str, str] | None = None) -> str:
    """Rows as CSV text, one column per name in `columns` (default: the first row's keys).

    A float is written with full precision (`repr`) unless `formats` gives its column a
    format spec (`{"cost": ".4f"}`); a tuple or list as its integers joined by spaces
    (`r c`); a missing value or None as an empty field.

    Examples
    --------
    >>> print(csv_text([{"a": 1, "b": 0.5, "c": (3, 4)}], formats={"b": ".2f"}), end="")
    a,b,c
    1,0.50,3 4
    """
    cols = list(columns or (rows[0].keys() if rows else []))
    fmts = formats or {}
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in rows:
        vals = []
        for c in cols:
            v = r.get(c)
            if isinstance(v, tuple | list):
                v = " ".join(str(int(x)) for x in v)
            elif c in fmts and v is not None:
                v = format(v, fmts[c])
            elif isinstance(v, float | np.floating):
                v = repr(float(v))
            vals.append("" if v is None else v)
        w.writerow(vals)
    return buf.getvalue()
