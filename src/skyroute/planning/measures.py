"""Risk measures as objects: each turns a prediction of the ground into the planner's cost
map, as OMPL keeps its optimization objectives.

A measure has a `name` and `cost_map(prediction, lam, class_costs)`; `prediction` is any
object with the arrays of `skyroute.protocols.Prediction` (labels, mean probabilities, U).
The registry (`register_risk`, `RISKS`, `risk_measure`) is how the pipeline, the CLI and
the viewer find them: a new measure is one class and one registration.
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass
from typing import ClassVar, Protocol

import numpy as np

from skyroute.errors import SkyrouteError
from skyroute.planning.costmap import cost_map, expected_cost
from skyroute.planning.risk import CVAR_ALPHA, cvar_cost
from skyroute.protocols import Prediction

__all__ = ["CVaR", "Expected", "MeanVar", "RISKS", "RiskMeasure", "check_risk",
           "register_risk", "risk_measure"]


class RiskMeasure(Protocol):
    """What the planner needs of a risk measure: its cost map (float64 `(H, W)`, `inf`
    where a cell may not be entered) from a prediction, the checked λ ≥ 0 and the checked
    `(K,)` class costs."""

    name: str

    def cost_map(self, prediction: Prediction, lam: float, class_costs: np.ndarray
                 ) -> np.ndarray: ...


#: risk name -> the measure's class (called with its options: `risk_measure`)
_RISKS: dict[str, type] = {}
RISKS: tuple[str, ...] = ()


def register_risk(cls: type) -> type:
    """Add a risk measure class (a class decorator): `cls.name` is its name, `cls()` (or
    `cls(alpha=…)` when it takes a tail fraction) a `RiskMeasure`.

    Examples
    --------
    >>> "mean-var" in RISKS and register_risk is not None
    True
    """
    global RISKS
    _RISKS[cls.name] = cls
    RISKS = tuple(_RISKS)
    return cls


def check_risk(risk: str) -> str:
    """`risk` when it names a registered risk measure, else one clear error.

    Examples
    --------
    >>> check_risk("cvar")
    'cvar'
    >>> check_risk("worst")
    Traceback (most recent call last):
    ...
    skyroute.errors.SkyrouteError: unknown risk measure 'worst'; known: mean-var, expected, cvar
    """
    if not isinstance(risk, str) or risk not in _RISKS:
        raise SkyrouteError(f"unknown risk measure {risk!r}; known: {', '.join(RISKS)}")
    return risk


def risk_measure(risk: str, alpha: float | None = None) -> RiskMeasure:
    """The registered measure `risk`, with the tail fraction `alpha` for a measure that
    takes one (CVaR; None: its default). A measure without one does not use `alpha`, as
    CVaR does not use λ.

    Examples
    --------
    >>> risk_measure("cvar", 0.5), risk_measure("mean-var", 0.5)
    (CVaR(alpha=0.5), MeanVar())
    """
    cls = _RISKS[check_risk(risk)]
    if alpha is not None and "alpha" in inspect.signature(cls).parameters:
        return cls(alpha=alpha)
    return cls()


@register_risk
@dataclass(frozen=True)
class MeanVar:
    """The paper's Eq. 1, `C(label) + λ·U` (`costmap.cost_map`).

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> from skyroute.classes import default_costs, id_of
    >>> p = SimpleNamespace(labels=np.array([[id_of("road")]]), uncertainty=np.array([[1e-3]]))
    >>> MeanVar().cost_map(p, 1000.0, default_costs()).tolist()
    [[2.0]]
    """

    name: ClassVar[str] = "mean-var"

    def cost_map(self, prediction: Prediction, lam: float, class_costs: np.ndarray
                 ) -> np.ndarray:
        """`C(l_x) + λ·U(x)` of the prediction's arg-max labels."""
        return cost_map(prediction.labels, prediction.uncertainty, lam=lam,
                        class_costs=class_costs)


@register_risk
@dataclass(frozen=True)
class Expected:
    """The expected class cost `Σ p_k C_k + λ·U` (`costmap.expected_cost`).

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> from skyroute.classes import NUM_CLASSES, default_costs, id_of
    >>> probs = np.zeros((NUM_CLASSES, 1, 1), np.float32)
    >>> probs[id_of("road")] = probs[id_of("building")] = 0.5
    >>> p = SimpleNamespace(mean_probs=probs, uncertainty=np.zeros((1, 1)))
    >>> Expected().cost_map(p, 0.0, default_costs()).tolist()
    [[5.5]]
    """

    name: ClassVar[str] = "expected"

    def cost_map(self, prediction: Prediction, lam: float, class_costs: np.ndarray
                 ) -> np.ndarray:
        """`Σ_k p_k(x) C_k + λ·U(x)` of the prediction's mean probabilities."""
        return expected_cost(prediction.mean_probs, prediction.uncertainty, lam=lam,
                             class_costs=class_costs)


@register_risk
@dataclass(frozen=True)
class CVaR:
    """CVaR of the class cost when a sample and then a class are drawn, at level `alpha`
    (λ is not used; `risk.cvar_cost`). Its class weights are the mean over the samples of
    P(k|x) (`risk.class_weights`), so the mean probabilities give the same map as the n
    samples, without keeping them.

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> from skyroute.classes import NUM_CLASSES, default_costs, id_of
    >>> probs = np.zeros((NUM_CLASSES, 1, 1), np.float32)
    >>> probs[id_of("road")], probs[id_of("building")] = 0.75, 0.25
    >>> p = SimpleNamespace(mean_probs=probs)
    >>> CVaR(alpha=0.25).cost_map(p, 0.0, default_costs()).tolist()
    [[10.0]]
    """

    name: ClassVar[str] = "cvar"
    alpha: float = CVAR_ALPHA

    def cost_map(self, prediction: Prediction, lam: float, class_costs: np.ndarray
                 ) -> np.ndarray:
        """CVaR_α of the class cost under the prediction's mean probabilities."""
        return cvar_cost(np.asarray(prediction.mean_probs)[None], alpha=self.alpha,
                         class_costs=class_costs)
