"""The perception modes by name: a mode is a function of the `Stage` that returns a
`ModeResult`, registered with the models it runs."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from skyroute.errors import SkyrouteError
from skyroute.pipeline.modes.stage import ModeResult, Stage

__all__ = ["PERCEPTIONS", "Mode", "get_mode", "perception_needs", "register_perception"]


@dataclass(frozen=True)
class Mode:
    """A registered perception mode."""

    name: str
    run: Callable[[Stage], ModeResult]
    #: the models it runs: a subset of {"segmenter", "inpainter", "amodal"}
    needs: frozenset[str]
    #: those of them it loads itself (`Stage.load`) only once it decides to run them
    on_demand: frozenset[str]
    #: what its mask is, for the out-of-domain check ("hidden-ground estimate",
    #: "inpainting mask"); None: it has none, or it is not checked
    mask_name: str | None = None
    #: the largest share of the photo that mask may cover before the check warns
    max_mask: float | None = None
    #: one line saying what a perception of this mode is (the viewer's list), or None for
    #: the generic line
    describe: Callable[[Any], str] | None = None


_MODES: dict[str, Mode] = {}
PERCEPTIONS: tuple[str, ...] = ()


def register_perception(name: str, needs: Sequence[str], on_demand: Sequence[str] = (), *,
                        mask_name: str | None = None, max_mask: float | None = None,
                        describe: Callable[[Any], str] | None = None
                        ) -> Callable[[Callable[[Stage], ModeResult]],
                                      Callable[[Stage], ModeResult]]:
    """Add a perception mode (a decorator): a function of the `Stage` returning a
    `ModeResult`, and the models it needs; `on_demand`: those of them it loads itself
    (`Stage.load`) only once it decides to run them ("auto" runs the amodal network on
    some photos only). `mask_name` and `max_mask`: what its mask is and how much of the
    photo it may cover before the out-of-domain check warns (`pipeline.domain_check`);
    `describe`: its line in the viewer's list of perceptions.

    Examples
    --------
    >>> PERCEPTIONS
    ('amodal', 'auto', 'inpaint', 'raw')
    """
    def add(fn: Callable[[Stage], ModeResult]) -> Callable[[Stage], ModeResult]:
        global PERCEPTIONS
        _MODES[name] = Mode(name, fn, frozenset(needs), frozenset(on_demand), mask_name,
                            max_mask, describe)
        PERCEPTIONS = tuple(_MODES)
        return fn
    return add


def get_mode(mode: str) -> Mode:
    """The registered mode `mode`, else one clear error.

    Examples
    --------
    >>> get_mode("raw").needs
    frozenset({'segmenter'})
    """
    if mode not in _MODES:
        raise SkyrouteError(f"unknown perception {mode!r}; known: {', '.join(PERCEPTIONS)}")
    return _MODES[mode]


def perception_needs(mode: str) -> frozenset[str]:
    """The models a registered perception mode runs: a subset of {"segmenter",
    "inpainter", "amodal"}.

    Examples
    --------
    >>> sorted(perception_needs("auto"))
    ['amodal', 'segmenter']
    """
    return get_mode(mode).needs
