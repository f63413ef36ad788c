"""The paper's risk cost map (Eq. 1): Ĉ(x) = C(l_x) + λ·U(x)."""

from __future__ import annotations

import numpy as np

from skyroute.errors import SkyrouteError

__all__ = ["check_class_costs", "cost_map", "label_costs"]


def check_class_costs(class_costs: np.ndarray | None) -> np.ndarray:
    """``(K,)`` float64 class costs, defaulting to :func:`skyroute.classes.default_costs`.

    Costs must be ≥ 0 or ``inf`` (a lethal class); NaN and negatives are refused.
    """
    if class_costs is None:
        from skyroute.classes import default_costs

        return default_costs()
    costs = np.asarray(class_costs)
    if costs.ndim != 1 or costs.size == 0 or not np.issubdtype(costs.dtype, np.number) \
            or np.iscomplexobj(costs):
        raise SkyrouteError(f"class_costs must be a (K,) real array, got shape {costs.shape}")
    costs = costs.astype(np.float64)
    if np.isnan(costs).any() or (costs < 0).any():
        raise SkyrouteError("class_costs must be >= 0 or inf (no NaN, no negatives)")
    return costs


def label_costs(labels: np.ndarray, class_costs: np.ndarray | None = None) -> np.ndarray:
    """``C(l_x)``: the class cost of every pixel of an integer label map (any shape)."""
    costs = check_class_costs(class_costs)
    lab = np.asarray(labels)
    if not np.issubdtype(lab.dtype, np.integer):
        raise SkyrouteError(f"labels must be integer class ids, got dtype {lab.dtype}")
    if lab.size and (lab.min() < 0 or lab.max() >= costs.size):
        raise SkyrouteError(
            f"labels hold ids {int(lab.min())}..{int(lab.max())} but only {costs.size} "
            "class costs are given")
    return costs[lab]


def cost_map(
    labels: np.ndarray,
    uncertainty: np.ndarray | None = None,
    lam: float = 0.0,
    class_costs: np.ndarray | None = None,
) -> np.ndarray:
    """Risk cost map ``Ĉ = C(label) + λ·U`` as float64 ``(H, W)``, ready for ``plan_path``.

    Parameters
    ----------
    labels : (H, W) integer class ids (the arg-max of the mean MC prediction).
    uncertainty : (H, W) U(x) ≥ 0, the variance over MC samples averaged over classes; may be
        None when ``lam`` is 0.
    lam : λ ≥ 0; larger is more cautious (uncertain pixels cost more).
    class_costs : (K,) cost per class id; ``inf`` makes a class lethal. Defaults to the
        paper's 1 for navigable classes and 10 for the rest.
    """
    lab = np.asarray(labels)
    if lab.ndim != 2:
        raise SkyrouteError(f"labels must be a 2-D (H, W) array, got shape {lab.shape}")
    try:
        lam = float(lam)
    except (TypeError, ValueError):
        raise SkyrouteError(f"lam must be a number, got {lam!r}") from None
    if not np.isfinite(lam) or lam < 0:
        raise SkyrouteError(f"lam must be a finite number >= 0, got {lam}")
    base = label_costs(lab, class_costs).astype(np.float64, copy=False)
    if uncertainty is None:
        if lam != 0.0:
            raise SkyrouteError("lam > 0 needs an uncertainty map")
        return base
    u = np.asarray(uncertainty)
    if u.shape != lab.shape:
        raise SkyrouteError(f"uncertainty shape {u.shape} does not match labels {lab.shape}")
    if not np.issubdtype(u.dtype, np.floating) and not np.issubdtype(u.dtype, np.integer):
        raise SkyrouteError(f"uncertainty must be real-valued, got dtype {u.dtype}")
    u = u.astype(np.float64, copy=False)
    if not np.isfinite(u).all() or (u < 0).any():
        raise SkyrouteError("uncertainty must be finite and >= 0")
    if lam == 0.0:
        return base
    return base + lam * u
