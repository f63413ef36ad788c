"""The one training loop: epochs of steps, a progress bar, validation, the best state kept.

A trainer is a `Hooks` subclass that supplies what differs between networks: its batches,
loss and optimiser step (`train_step`), its validation score (`validate`, higher is
better), a copy of what it would keep (`snapshot`) and what to do with a new best
(`on_best`: write a checkpoint, record its metrics) or every `checkpoint_every` steps
(`checkpoint`: a partial file a stopped run still leaves). `fit` owns the rest, the same for
every trainer: the order of epochs and steps, the progress bar, when to validate (before
the first step if asked, every `validate_every` steps, and at the end of every epoch,
including one cut short), the best state (the first validation always; later only a
strictly higher score) and the stop at a time limit.

Nothing random happens here: every draw is the trainer's, from its own seeded generators,
in the order its hooks make them, so a trainer gives the same weights whatever drives it.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from tqdm import tqdm


@dataclass(frozen=True)
class Best:
    """The best validation so far: its score, steps done and epoch (0-based) when it was
    measured, and the trainer's `snapshot` then."""

    score: float
    step: int
    epoch: int
    state: Any


@dataclass(frozen=True)
class FitResult:
    """What `fit` did: steps done, whether the time limit stopped it, the best validation
    (None when the trainer never scores) and the seconds the loop ran."""

    steps: int
    stopped_early: bool
    best: Best | None
    seconds: float


class Hooks:
    """What a trainer supplies to `fit`; every hook but `train_step` may be left as is."""

    def start_epoch(self, epoch: int) -> None:
        """Called before the first step of each epoch (0-based), e.g. to shuffle."""

    def train_step(self, step: int) -> dict[str, str] | None:
        """Take optimiser step `step` (0-based); return what the progress bar shows, or None
        to leave it as it is."""
        raise NotImplementedError

    def validate(self, step: int, epoch: int) -> float | None:
        """Score the network after `step` steps (higher is better); None: nothing scored."""
        return None

    def snapshot(self) -> Any:
        """A copy of what is kept when a validation is the best so far."""
        return None

    def on_best(self, best: Best) -> None:
        """Called with each new best, right after its validation."""

    def checkpoint(self, step: int) -> None:
        """Called every `checkpoint_every` steps (not after the last one)."""


def fit(
    hooks: Hooks,
    *,
    epochs: int,
    steps_per_epoch: int,
    validate_first: bool = False,
    validate_every: int | None = None,
    checkpoint_every: int | None = None,
    time_limit_s: float | None = None,
    started: float | None = None,
    progress: bool = False,
    desc: str = "training",
    clock: Callable[[], float] = time.monotonic,
) -> FitResult:
    """Run `epochs` x `steps_per_epoch` steps of `hooks` (see the module docstring).

    Parameters
    ----------
    hooks : the trainer.
    epochs, steps_per_epoch : the schedule; `hooks.start_epoch` opens each epoch.
    validate_first : also validate before the first step (a baseline that counts as the
        first best).
    validate_every : validate every N steps as well as at the end of each epoch.
    checkpoint_every : call `hooks.checkpoint` every N steps (never after the last step).
    time_limit_s : stop after the step that passes this many seconds since `started`
        (default: when `fit` begins); the epoch it cuts short is still validated.
    progress, desc : a tqdm bar on stderr per epoch (desc `"desc e/epochs"` when there
        are several).
    clock : seconds, monotonic (`time.monotonic`).

    Returns
    -------
    FitResult

    Examples
    --------
    >>> class Count(Hooks):
    ...     def __init__(self):
    ...         self.n = 0
    ...     def train_step(self, step):
    ...         self.n += 1
    ...     def validate(self, step, epoch):
    ...         return -abs(step - 4)  # best after 4 steps
    ...     def snapshot(self):
    ...         return self.n
    >>> r = fit(Count(), epochs=2, steps_per_epoch=3, validate_every=2)
    >>> r.steps, r.best.step, r.best.state, r.stopped_early
    (6, 4, 4, False)
    """
    t0 = clock() if started is None else started
    total = epochs * steps_per_epoch
    best: Best | None = None

    def judge(step: int, epoch: int) -> None:
        nonlocal best
        score = hooks.validate(step, epoch)
        if score is not None and (best is None or score > best.score):
            best = Best(float(score), step, epoch, hooks.snapshot())
            hooks.on_best(best)

    if validate_first:
        judge(0, 0)
    done, stopped = 0, False
    for epoch in range(epochs):
        hooks.start_epoch(epoch)
        bar = tqdm(total=steps_per_epoch, disable=not progress, file=sys.stderr,
                   desc=f"{desc} {epoch + 1}/{epochs}" if epochs > 1 else desc,
                   unit="step", dynamic_ncols=True,
                   mininterval=1.0 if sys.stderr.isatty() else 30.0)
        judged = False
        for step in range(done, done + steps_per_epoch):
            shown = hooks.train_step(step)
            done = step + 1
            bar.update(1)
            if shown is not None:
                bar.set_postfix(shown, refresh=False)
            judged = bool(validate_every) and done % validate_every == 0
            if judged:
                judge(done, epoch)
            if checkpoint_every and done % checkpoint_every == 0 and done < total:
                hooks.checkpoint(done)
            if time_limit_s is not None and clock() - t0 > time_limit_s:
                stopped = True
                break
        bar.close()
        if not judged:
            judge(done, epoch)
        if stopped:
            break
    return FitResult(done, stopped, best, round(clock() - t0, 1))
