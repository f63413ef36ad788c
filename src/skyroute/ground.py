"""Hidden ground: the one definition of what the camera cannot see of the ground.

DESIGN.md: `occluded` is true where the ray through a pixel meets something above the
ground before the ground point; a building's own footprint is occluded too, but its ground
is the building. The ground that masks and inpainters are scored on is the rest.
"""

from __future__ import annotations

import numpy as np

from skyroute.classes import id_of


def hidden_ground(occluded: np.ndarray, ground_labels: np.ndarray) -> np.ndarray:
    """`occluded & (ground_labels != building)` as a bool `(H, W)` array.

    Examples
    --------
    >>> from skyroute.classes import id_of
    >>> occluded = np.array([[True, True, False]])
    >>> labels = np.array([[id_of("road"), id_of("building"), id_of("road")]])
    >>> hidden_ground(occluded, labels)
    array([[ True, False, False]])
    """
    return np.asarray(occluded, bool) & (np.asarray(ground_labels) != id_of("building"))
