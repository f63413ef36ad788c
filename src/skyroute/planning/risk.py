"""Risk measures over Monte Carlo (MC-dropout) samples: the paper's variance U and CVaR.

Mean + λ·U (the paper's Eq. 1) adds a penalty proportional to how much the samples
disagree, whatever the classes they disagree about. CVaR_α (Sharma et al., IROS 2020) is
the mean of the worst α fraction of the sampled class cost: it looks only at the upper
tail, in cost units, so "10 % of the samples say building" costs the same whether the rest
say road or sidewalk. See docs/planning.md for when each is the better choice.
"""

from __future__ import annotations

import numpy as np

from skyroute.errors import SkyrouteError
from skyroute.planning.costmap import check_class_costs, check_labels

__all__ = ["CVAR_ALPHA", "class_weights", "cvar_cost", "mc_uncertainty"]

#: CVaR's default tail fraction α: the mean of the worst tenth of the sampled class cost.
CVAR_ALPHA = 0.1


def _check_probs(p: np.ndarray, what: str) -> np.ndarray:
    if not np.issubdtype(p.dtype, np.floating):
        raise SkyrouteError(f"{what} must be float probabilities, got dtype {p.dtype}")
    if not np.isfinite(p).all() or (p < 0).any() or (p > 1 + 1e-6).any():
        raise SkyrouteError(f"{what} must be probabilities in [0, 1]")
    return p


def _mean_probs(p: np.ndarray, what: str) -> np.ndarray:
    """Float64 mean over samples, one sample at a time (no float64 copy of all n samples)."""
    acc = np.zeros(p.shape[1:], dtype=np.float64)
    for i in range(p.shape[0]):
        acc += _check_probs(p[i], what)
    return acc / p.shape[0]


def mc_uncertainty(sample_probs: np.ndarray) -> np.ndarray:
    """`U(x) = (1/K) Σ_k Var_n(P(k|x))` from `(n, K, H, W)` MC samples (population
    variance over the n samples), float64 `(H, W)`: the U of the paper's Eq. 1."""
    p = np.asarray(sample_probs)
    if p.ndim != 4 or p.shape[0] == 0:
        raise SkyrouteError(f"sample_probs must be (n, K, H, W), n >= 1, got shape {p.shape}")
    mean = _mean_probs(p, "sample_probs")
    sq = np.zeros_like(mean)
    for i in range(p.shape[0]):
        sq += (p[i] - mean) ** 2
    return (sq / p.shape[0]).mean(axis=0)


def class_weights(samples: np.ndarray, num_classes: int) -> np.ndarray:
    """`(K, H, W)` probability that a sampled class is k: the share of the n samples that
    say k (labels `(n, H, W)`), or the mean over samples of P(k) (probabilities
    `(n, K, H, W)`: draw an MC sample, then a class from it)."""
    s = np.asarray(samples)
    if s.ndim == 3:
        check_labels(s, num_classes, "sample labels", of="class costs")
        if s.shape[0] == 0:
            raise SkyrouteError("need at least one sample")
        w = np.empty((num_classes,) + s.shape[1:], dtype=np.float64)
        for k in range(num_classes):
            w[k] = np.count_nonzero(s == k, axis=0)
        return w / s.shape[0]
    if s.ndim == 4:
        if s.shape[0] == 0:
            raise SkyrouteError("need at least one sample")
        if s.shape[1] != num_classes:
            raise SkyrouteError(
                f"sample probabilities have {s.shape[1]} classes but {num_classes} class "
                "costs are given")
        w = _mean_probs(s, "sample probabilities")
        tot = w.sum(axis=0)
        if np.abs(tot - 1).max() > 1e-3:
            raise SkyrouteError("sample probabilities must sum to 1 over classes")
        return w / tot
    raise SkyrouteError(
        f"samples must be labels (n, H, W) or probabilities (n, K, H, W), got shape {s.shape}")


def cvar_cost(
    samples: np.ndarray,
    alpha: float = CVAR_ALPHA,
    class_costs: np.ndarray | None = None,
) -> np.ndarray:
    """Per-pixel CVaR_α of the sampled class cost, float64 `(H, W)`, usable as a cost map.

    CVaR_α is the mean of the worst (most expensive) α fraction of the distribution: α = 1
    is the mean cost, α → 0 the worst sampled cost. With n samples and α·n not a whole
    number, the boundary sample counts with its fractional weight (the exact CVaR of the
    empirical distribution). With sampled labels, a lethal (`inf`) class anywhere in
    the tail makes the pixel `inf`; with probabilities, a pixel is lethal where a lethal
    class is the most likely one, and elsewhere the lethal classes drop out (as in
    `costmap.expected_cost`: a softmax gives every class some probability).

    Parameters
    ----------
    samples : per-sample labels `(n, H, W)` int or probabilities `(n, K, H, W)` float.
    alpha : tail fraction in (0, 1].
    class_costs : `(K,)`; defaults to `skyroute.classes.default_costs`.

    Examples
    --------
    Four samples of one pixel, three say road (cost 1), one building (cost 10): the mean is
    3.25, the worst quarter 10.

    >>> from skyroute.classes import id_of
    >>> s = np.array([id_of("road")] * 3 + [id_of("building")]).reshape(4, 1, 1)
    >>> float(cvar_cost(s, alpha=1.0)[0, 0]), float(cvar_cost(s, alpha=0.25)[0, 0])
    (3.25, 10.0)
    """
    try:
        alpha = float(alpha)
    except (TypeError, ValueError):
        raise SkyrouteError(f"alpha must be a number, got {alpha!r}") from None
    if not (0.0 < alpha <= 1.0):
        raise SkyrouteError(f"alpha must be in (0, 1], got {alpha}")
    costs = check_class_costs(class_costs)
    w = class_weights(samples, costs.size)
    lethal_argmax = None
    if np.asarray(samples).ndim == 4 and not np.isfinite(costs).all():
        w, lethal_argmax = _drop_lethal(w, costs)
    order = np.argsort(-costs, kind="stable")  # most expensive class first
    out = np.zeros(w.shape[1:], dtype=np.float64)
    taken = np.zeros(w.shape[1:], dtype=np.float64)
    for k in order:
        share = np.clip(np.minimum(taken + w[k], alpha) - taken, 0.0, None)
        if np.isinf(costs[k]):
            out = np.where(share > 0, np.inf, out)
        elif costs[k] != 0:
            out = out + share * costs[k]
        taken = taken + share
    out = out / alpha
    if lethal_argmax is not None:
        out[lethal_argmax] = np.inf
    return out


def _drop_lethal(w: np.ndarray, costs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Class weights without the lethal classes (renormalised) and where a lethal class is
    the most likely: the arg-max rule of `costmap.expected_cost`, so that a softmax's faint
    chance of water does not make every pixel lethal."""
    finite = np.isfinite(costs)
    lethal = ~finite[w.argmax(axis=0)]
    kept = np.where(finite[:, None, None], w, 0.0)
    tot = kept.sum(axis=0)
    kept = np.divide(kept, tot, out=np.zeros_like(kept), where=tot > 0)
    return kept, lethal | (tot <= 0)
