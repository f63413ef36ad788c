"""Risk cost maps: the paper's Eq. 1, Ĉ(x) = C(l_x) + λ·U(x), and the expected class cost
Σ_k p_k(x)·C_k + λ·U(x), which weighs every class by its probability instead of trusting
the arg-max alone."""

from __future__ import annotations

import math

import numpy as np

from skyroute.classes import NAMES, default_costs
from skyroute.errors import SkyrouteError
from skyroute.limits import MAX_LAMBDA, check_cost

__all__ = ["check_class_costs", "cost_map", "expected_cost", "label_costs"]


def check_class_costs(class_costs: np.ndarray | None,
                      num_classes: int | None = None) -> np.ndarray:
    """`(K,)` float64 class costs, defaulting to `skyroute.classes.default_costs`: the one
    check of class costs (the planner's cost maps, the pipeline, the viewer).

    Each cost must be a number in 0..`limits.MAX_COST` or `inf` (a lethal class); NaN,
    negatives, strings and booleans are refused, naming the class. `num_classes`, when
    given, is the number of costs required (one per class of the table).

    Examples
    --------
    >>> check_class_costs([1, 10, float("inf")]).tolist()
    [1.0, 10.0, inf]
    >>> check_class_costs([1, 2], num_classes=3)
    Traceback (most recent call last):
    ...
    skyroute.errors.SkyrouteError: class_costs must be 3 costs >= 0 (or inf), one per class, \
got [1, 2]
    """
    if class_costs is None:
        return default_costs()
    costs = np.asarray(class_costs)
    wrong = (costs.ndim != 1 or costs.size == 0 or costs.dtype.kind not in "iuf"
             or (num_classes is not None and costs.size != num_classes))
    if wrong:
        count = "a (K,) array of" if num_classes is None else str(num_classes)
        raise SkyrouteError(f"class_costs must be {count} costs >= 0 (or inf), one per "
                            f"class, got {class_costs!r}")
    costs = costs.astype(np.float64)
    names = NAMES if costs.size == len(NAMES) else [f"class {k}" for k in range(costs.size)]
    for name, value in zip(names, costs.tolist(), strict=True):
        check_cost(value, f"the cost of {name!r}")  # the bounds of a --costs file
    return costs


def check_labels(labels: np.ndarray, num_classes: int, what: str = "labels",
                 of: str = "classes") -> np.ndarray:
    """The one check of a label map (any shape): integer class ids in `0..num_classes-1`
    (`of` names what the ids index, for the message).

    Examples
    --------
    >>> check_labels(np.array([[0, 7]]), 7)
    Traceback (most recent call last):
    ...
    skyroute.errors.SkyrouteError: labels hold ids 0..7 but there are only 7 classes (ids 0..6)
    """
    lab = np.asarray(labels)
    if not np.issubdtype(lab.dtype, np.integer):
        raise SkyrouteError(f"{what} must be integer class ids, got dtype {lab.dtype}")
    if lab.size and (lab.min() < 0 or lab.max() >= num_classes):
        raise SkyrouteError(
            f"{what} hold ids {int(lab.min())}..{int(lab.max())} but there are only "
            f"{num_classes} {of} (ids 0..{num_classes - 1})")
    return lab


def label_costs(labels: np.ndarray, class_costs: np.ndarray | None = None) -> np.ndarray:
    """`C(l_x)`: the class cost of every pixel of an integer label map (any shape)."""
    costs = check_class_costs(class_costs)
    return costs[check_labels(labels, costs.size, of="class costs")]


def check_lambda(lam: float) -> float:
    """λ as a float; negative, NaN, infinite or absurdly large λ is a user error (Eq. 1
    needs λ ≥ 0; past `limits.MAX_LAMBDA` route costs lose every other difference).

    Examples
    --------
    >>> check_lambda("1000")
    1000.0
    >>> check_lambda(-1)
    Traceback (most recent call last):
    ...
    skyroute.errors.SkyrouteError: lambda must be a finite number in 0..1e+09, got -1
    """
    try:
        value = float(lam)
    except (TypeError, ValueError):
        raise SkyrouteError(f"lambda must be a number, got {lam!r}") from None
    if not math.isfinite(value) or not 0 <= value <= MAX_LAMBDA:
        raise SkyrouteError(f"lambda must be a finite number in 0..{MAX_LAMBDA:g}, got {lam!r}")
    return value


def _check_uncertainty(uncertainty, shape: tuple[int, ...]) -> np.ndarray:
    u = np.asarray(uncertainty)
    if u.shape != shape:
        raise SkyrouteError(f"uncertainty shape {u.shape} does not match labels {shape}")
    if not np.issubdtype(u.dtype, np.floating) and not np.issubdtype(u.dtype, np.integer):
        raise SkyrouteError(f"uncertainty must be real-valued, got dtype {u.dtype}")
    u = u.astype(np.float64, copy=False)
    if not np.isfinite(u).all() or (u < 0).any():
        raise SkyrouteError("uncertainty must be finite and >= 0")
    return u


def cost_map(
    labels: np.ndarray,
    uncertainty: np.ndarray | None = None,
    lam: float = 0.0,
    class_costs: np.ndarray | None = None,
) -> np.ndarray:
    """Risk cost map `Ĉ = C(label) + λ·U` as float64 `(H, W)`, ready for `plan_path`.

    Parameters
    ----------
    labels : (H, W) integer class ids (the arg-max of the mean MC prediction).
    uncertainty : (H, W) U(x) ≥ 0, the variance over MC samples averaged over classes; may be
        None when `lam` is 0.
    lam : λ ≥ 0; larger is more cautious (uncertain pixels cost more).
    class_costs : (K,) cost per class id; `inf` makes a class lethal. Defaults to the
        paper's 1 for navigable classes and 10 for the rest.

    Returns
    -------
    (H, W) float64 cost per cell (`inf`: may not be entered).

    Examples
    --------
    >>> from skyroute.classes import id_of
    >>> labels = np.array([[id_of("road"), id_of("building")]])
    >>> cost_map(labels).tolist()
    [[1.0, 10.0]]
    >>> cost_map(labels, np.array([[0.001, 0.0]]), lam=1000).tolist()
    [[2.0, 10.0]]
    """
    lab = np.asarray(labels)
    if lab.ndim != 2:
        raise SkyrouteError(f"labels must be a 2-D (H, W) array, got shape {lab.shape}")
    lam = check_lambda(lam)
    base = label_costs(lab, class_costs).astype(np.float64, copy=False)
    return _add_risk(base, uncertainty, lam)


def _add_risk(base: np.ndarray, uncertainty, lam: float) -> np.ndarray:
    if uncertainty is None:
        if lam != 0.0:
            raise SkyrouteError("lam > 0 needs an uncertainty map")
        return base
    u = _check_uncertainty(uncertainty, base.shape)
    if lam == 0.0:
        return base
    return base + lam * u


def expected_cost(
    mean_probs: np.ndarray,
    uncertainty: np.ndarray | None = None,
    lam: float = 0.0,
    class_costs: np.ndarray | None = None,
) -> np.ndarray:
    """Expected class cost `Σ_k p_k C_k + λ·U` as float64 `(H, W)`.

    A pixel whose most probable class is lethal (cost `inf`) stays lethal; elsewhere the
    lethal classes drop out and the other probabilities are renormalised, so that a faint
    chance of water does not wall off a road (the arg-max rule decides what is forbidden,
    as in Eq. 1).

    Parameters
    ----------
    mean_probs : (K, H, W) mean class probabilities over the MC samples.
    uncertainty, lam, class_costs : as for `cost_map`.

    Examples
    --------
    >>> import numpy as np
    >>> from skyroute.classes import NUM_CLASSES, id_of
    >>> p = np.zeros((NUM_CLASSES, 1, 2), np.float32)
    >>> p[id_of("road")] = [[1.0, 0.5]]; p[id_of("vegetation")] = [[0.0, 0.5]]
    >>> expected_cost(p).round(2).tolist()
    [[1.0, 5.5]]
    """
    p = np.asarray(mean_probs)
    if p.ndim != 3 or not np.issubdtype(p.dtype, np.floating):
        raise SkyrouteError(f"mean_probs must be float (K, H, W), got {p.dtype} {p.shape}")
    costs = check_class_costs(class_costs)
    if p.shape[0] != costs.size:
        raise SkyrouteError(f"mean_probs have {p.shape[0]} classes but {costs.size} class "
                            "costs are given")
    if not np.isfinite(p).all() or (p < 0).any():
        raise SkyrouteError("mean_probs must be finite probabilities >= 0")
    lam = check_lambda(lam)
    finite = np.isfinite(costs)
    num = np.tensordot(costs[finite], p[finite].astype(np.float64), axes=1)
    den = p[finite].astype(np.float64).sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        base = np.where(den > 0, num / np.where(den > 0, den, 1.0), np.inf)
    if not finite.all():
        base[~finite[p.argmax(axis=0)]] = np.inf
    return _add_risk(base, uncertainty, lam)
