"""The one training loop (`training.loop.fit`): the order it calls its hooks in, the best
state it keeps, its time limit, and that the segmenter and the inpainter both run on it."""

import numpy as np
import pytest

import skyroute.training.loop as loop
from fakes import TINY, make_folder
from skyroute.training import inpainter
from skyroute.training.loop import Hooks, fit
from skyroute.training.segmenter import SegmenterHooks, TrainConfig, train_segmenter
from skyroute.training.visible_head import VisibleHeadHooks

pytestmark = pytest.mark.usefixtures("one_torch_thread")


class Recorder(Hooks):
    """Writes down every call; `scores` are returned by successive validations."""

    def __init__(self, scores=()):
        self.calls, self.scores, self.n = [], list(scores), 0

    def start_epoch(self, epoch):
        self.calls.append(("epoch", epoch))

    def train_step(self, step):
        self.calls.append(("step", step))
        self.n += 1

    def validate(self, step, epoch):
        self.calls.append(("validate", step, epoch))
        return self.scores.pop(0) if self.scores else None

    def snapshot(self):
        return self.n

    def on_best(self, best):
        self.calls.append(("best", best.step, best.state))

    def checkpoint(self, step):
        self.calls.append(("checkpoint", step))


def test_hooks_are_called_in_order():
    rec = Recorder(scores=[0.1, 0.5, 0.5, 0.2, 0.9])
    r = fit(rec, epochs=2, steps_per_epoch=3, validate_first=True, validate_every=2,
            checkpoint_every=2)
    assert rec.calls == [
        ("validate", 0, 0), ("best", 0, 0),
        ("epoch", 0), ("step", 0), ("step", 1), ("validate", 2, 0), ("best", 2, 2),
        ("checkpoint", 2), ("step", 2), ("validate", 3, 0),  # the epoch's end: 0.5 ties
        ("epoch", 1), ("step", 3), ("validate", 4, 1), ("checkpoint", 4), ("step", 4),
        ("step", 5), ("validate", 6, 1), ("best", 6, 6),  # no checkpoint after the last step
    ]
    assert (r.steps, r.stopped_early, r.best.step, r.best.epoch, r.best.score) == \
        (6, False, 6, 1, 0.9)


def test_a_trainer_that_never_scores_keeps_no_best():
    rec = Recorder()
    r = fit(rec, epochs=1, steps_per_epoch=4)
    assert r.best is None and r.steps == 4
    assert [c for c in rec.calls if c[0] == "validate"] == [("validate", 4, 0)]


def test_the_first_score_is_kept_even_when_minus_infinity():
    rec = Recorder(scores=[-np.inf, -np.inf])
    r = fit(rec, epochs=2, steps_per_epoch=1)
    assert r.best.step == 1 and [c for c in rec.calls if c[0] == "best"] == [("best", 1, 1)]


def test_the_time_limit_stops_after_the_step_that_passes_it_and_validates_that_epoch():
    ticks = iter(range(100))
    rec = Recorder(scores=[0.3])
    r = fit(rec, epochs=3, steps_per_epoch=5, time_limit_s=2.5, started=0.0,
            clock=lambda: float(next(ticks)))
    assert r.stopped_early and r.steps == 4  # clock reads 0, 1, 2, 3 after the steps
    assert rec.calls[-2:] == [("validate", 4, 0), ("best", 4, 4)]
    assert ("epoch", 1) not in rec.calls


class Bars:
    """Stands in for tqdm in the loop module: records each bar's description."""

    made: list = []

    def __init__(self, *a, desc=None, **k):
        Bars.made.append(desc)

    def update(self, n):
        pass

    def set_postfix(self, *a, **k):
        pass

    def close(self):
        pass


def test_the_segmenter_and_the_inpainter_run_on_the_same_loop(tmp_path, monkeypatch):
    assert all(issubclass(h, Hooks) for h in
               (SegmenterHooks, VisibleHeadHooks, inpainter.InpainterHooks))
    Bars.made = []
    monkeypatch.setattr(loop, "tqdm", Bars)
    data = make_folder(tmp_path / "train", n=4)
    card = train_segmenter(data, tmp_path / "s.safetensors",
                           config=TrainConfig(epochs=2, batch=2, crop=32, steps_per_epoch=1,
                                              calibrate=False),
                           net_config=TINY, progress=False, log=lambda m: None)
    assert [h["steps"] for h in card["history"]] == [1, 2]
    img = np.random.default_rng(0).integers(0, 255, (40, 40, 3)).astype(np.uint8)
    cfg = inpainter.TrainConfig(mode="random", batch=1, crop=32, w_adv=0,
                                net={"channels": [8, 8, 8, 8, 8], "dropout": 0.1,
                                     "kernel_first": 5})
    _, history = inpainter.train([inpainter.Sample(img, img)], cfg, steps=2)
    assert history["steps_done"] == 2
    assert Bars.made == ["epoch 1/2", "epoch 2/2", "inpaint[random]"]
