"""Every figure of skyroute and its HTML reports; nothing here reads or writes files.

- `pictures`: route, panels and grid pictures drawn with PIL (fast to import): arrays in,
  `uint8` RGB arrays out.
- `canvas`: matplotlib figures on their own Agg canvas (never `matplotlib.use` and never
  pyplot, so a notebook's backend stays as it was), saved to PNG bytes.
- `scene`, `occlusion`, `experiments`, `demo`, `route`: the figures of each part, as PNG
  bytes.
- `report`: Markdown and HTML pages of sections (the evaluation's and the demo's report).
"""

__all__ = [
    "canvas",
    "demo",
    "drive",
    "experiments",
    "occlusion",
    "perception",
    "pictures",
    "report",
    "route",
    "scene",
]
