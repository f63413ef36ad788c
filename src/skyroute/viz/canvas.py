"""matplotlib figures on their own Agg canvas, and their PNG bytes.

A figure made here never touches pyplot or `matplotlib.use`, so drawing one inside a
notebook or a server leaves the user's backend and global figure list alone.
"""

from __future__ import annotations

import io
from typing import Any


def new_figure(width: float, height: float, dpi: float | None = None) -> Any:
    """A `matplotlib.figure.Figure` of `width` × `height` inches on an Agg canvas.

    Examples
    --------
    >>> fig = new_figure(2, 1, dpi=50)
    >>> png_bytes(fig)[:8]
    b'\\x89PNG\\r\\n\\x1a\\n'
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=dpi)
    FigureCanvasAgg(fig)
    return fig


def png_bytes(fig: Any, dpi: float | None = None) -> bytes:
    """The figure as PNG bytes (at `dpi`, else the figure's own)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi if dpi is not None else "figure")
    return buf.getvalue()
