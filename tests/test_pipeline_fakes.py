"""The fakes of fakes.py keep the perception contract (docs/interfaces.md)."""

from __future__ import annotations

import numpy as np

from fakes import FakeSegmenter, loop_city, unsure_on_short_way


def test_fake_keeps_the_contract():
    lab, img = loop_city()
    seg = FakeSegmenter(unsure_on_short_way())
    p = seg.predict(img, samples=8, seed=1, keep_samples=True)
    assert np.array_equal(p.labels[~unsure_on_short_way()], lab[~unsure_on_short_way()])
    assert np.allclose(p.mean_probs, p.sample_probs.mean(0))
    assert np.allclose(p.uncertainty, p.sample_probs.var(0).mean(0), atol=1e-6)
    assert p.uncertainty[unsure_on_short_way()].mean() > 0.01
    assert (p.uncertainty[~unsure_on_short_way()] == 0).all()
    q = seg.predict(img, samples=8, seed=1)
    assert np.array_equal(q.uncertainty, p.uncertainty) and q.sample_probs is None
