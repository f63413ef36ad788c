"""The one module of test fakes and helpers the tests share (imported by them and by
conftest.py's fixtures; test_pipeline_fakes.py checks that the fakes keep the contract).

`FakeSegmenter` is a stand-in segmenter that keeps the perception contract
(docs/interfaces.md), so the pipeline's composition can be tested exactly and fast. The real
networks are tested in tests/test_pipeline_real.py.

It reads class ids back from `colorize` pictures (nearest palette colour) and, inside an
`unsure` region, lets each MC sample flip to "building" with probability 0.3, so mean
probabilities, labels and uncertainty relate exactly as the contract says.
"""

from __future__ import annotations

import numpy as np
from PIL import Image

from skyroute.classes import NUM_CLASSES, classes_json, colorize, id_of, palette
from skyroute.perception.network import NetConfig
from skyroute.perception.prediction import Prediction  # the real result type


class FakeSegmenter:
    card = {"name": "fake-segmenter", "version": "test", "sha256": "0" * 64}
    reads_nadir = True  # as a network with a lean field: the pipeline passes it the nadir

    def __init__(self, unsure: np.ndarray | None = None):
        self.unsure = unsure
        self.calls: list[int] = []
        self.nadirs: list = []  # what each call was told of the nadir

    def predict(self, image, samples=20, seed=None, keep_samples=False, resolution=None,
                offset=(0, 0), nadir="centre"):
        self.calls.append(samples)
        self.nadirs.append(nadir)
        img = np.asarray(image).astype(np.int64)
        pal = palette().astype(np.int64)
        d = ((img[:, :, None, :] - pal[None, None]) ** 2).sum(-1)
        labels = d.argmin(-1)
        h, w = labels.shape
        rng = np.random.default_rng(seed)
        ids = np.repeat(labels[None], samples, axis=0)
        if self.unsure is not None and self.unsure.shape == (h, w):  # other images: sure
            flip = (rng.random((samples, h, w)) < 0.3) & self.unsure[None]
            ids[flip] = id_of("building")
        sp = np.zeros((samples, NUM_CLASSES, h, w), np.float32)
        np.put_along_axis(sp, ids[:, None], 1.0, axis=1)
        mean = sp.mean(0)
        ent = -(mean * np.log(np.clip(mean, 1e-12, 1))).sum(0)
        return Prediction(
            mean_probs=mean, labels=mean.argmax(0).astype(np.uint8),
            uncertainty=sp.var(0).mean(0).astype(np.float32), entropy=ent.astype(np.float32),
            mutual_information=ent.astype(np.float32),
            sample_probs=sp if keep_samples else None)


def loop_city(size: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """Labels of a small test city and its picture.

    A road loop (top rows 10-14 with a lane marking on row 12, right cols 50-54, bottom
    rows 50-54, left cols 10-14) on vegetation; a building block just below the top road;
    an island of road (rows 30-33, cols 30-33) inside the loop. From (12, 30) to (52, 52)
    the short way is right-then-down (62 px), the long way left-down-right (98 px).
    """
    lab = np.full((size, size), id_of("vegetation"), np.uint8)
    road = id_of("road")
    lab[10:15, :] = road
    lab[12, :] = id_of("lane_marking")
    lab[:, 50:55] = road
    lab[50:55, :] = road
    lab[:, 10:15] = road
    lab[17:23, 20:29] = id_of("building")
    lab[30:34, 30:34] = road
    return lab, colorize(lab)


def unsure_on_short_way(size: int = 64) -> np.ndarray:
    u = np.zeros((size, size), bool)
    u[10:15, 38:45] = True
    return u


class ColourSegmenter:
    """A segmenter of rendered scenes: nearest class-mean colour, fitted on one training
    scene; each MC sample adds seeded
    noise to the logits, so U is the variance over samples as the contract says."""

    card = {"name": "colour-test", "sha256": "0" * 64}

    def __init__(self, scene):
        img = scene.image.reshape(-1, 3).astype(np.float64)
        lab = scene.labels.ravel()
        self.means = np.stack([img[lab == k].mean(0) if (lab == k).any() else np.full(3, 1e3)
                               for k in range(NUM_CLASSES)])

    def predict(self, image, samples=20, seed=None, keep_samples=False, resolution=None,
                offset=(0, 0), nadir="centre"):
        x = np.asarray(image, dtype=np.float64)
        logits = -((x[:, :, None, :] - self.means[None, None]) ** 2).sum(-1) / 300.0
        rng = np.random.default_rng(seed)
        sp = []
        for _ in range(samples):
            z = logits + rng.normal(0.0, 1.5, size=logits.shape)
            z -= z.max(-1, keepdims=True)
            p = np.exp(z)
            sp.append((p / p.sum(-1, keepdims=True)).transpose(2, 0, 1))
        sp = np.stack(sp).astype(np.float32)
        mean = sp.mean(0)
        ent = -(mean * np.log(np.clip(mean, 1e-12, 1))).sum(0).astype(np.float32)
        return Prediction(mean, mean.argmax(0).astype(np.uint8),
                           sp.var(0).mean(0).astype(np.float32), ent, ent,
                           sp if keep_samples else None)


#: The files of every `skyroute plan` run.
FILES = {"route.png", "panels.png", "route.geojson", "route.csv", "costmap.pgm",
         "costmap.yaml", "summary.json"}


def plan(capsys, *args):
    """`skyroute plan ARGS` in process: (exit code, stdout, stderr)."""
    from skyroute.cli import main

    rc = main(["plan", *map(str, args)])
    out, err = capsys.readouterr()
    return rc, out, err


# -- tiny networks and dataset folders for training tests -------------------------------
TINY = NetConfig(widths=(4, 4, 8, 8, 8), branch_width=4, dropout=0.2)




def make_folder(root, n=6, size=(40, 48), seed=0, gray=False):
    """A dataset in the documented layout: bright squares (class 5) on a road (class 0)."""
    rng = np.random.default_rng(seed)
    (root / "images").mkdir(parents=True)
    (root / "labels").mkdir()
    (root / "classes.json").write_text(classes_json())
    for i in range(n):
        lab = np.zeros(size, np.uint8)
        r, c = rng.integers(0, size[0] - 16), rng.integers(0, size[1] - 16)
        lab[r : r + 16, c : c + 16] = 5
        img = np.where(lab[..., None] == 5, 200, 60).astype(np.uint8)
        img = np.clip(img + rng.integers(-10, 10, (*size, 1)), 0, 255).astype(np.uint8)
        img = np.repeat(img, 3, axis=2)
        Image.fromarray(img[:, :, 0] if gray else img).save(root / "images" / f"s{i:03d}.png")
        Image.fromarray(lab).save(root / "labels" / f"s{i:03d}.png")
    return root





#: a segmenter small enough to train, fit and export in a test
TINY_NET = NetConfig(widths=(4, 4, 8, 8, 8), branch_width=4, dropout=0.3)


def tiny_segmenter_file(path, seed: int = 0, temperature: float | None = None, **card):
    """Write a randomly initialised `TINY_NET` segmenter (batch-norm statistics settled by
    two passes) with a card to `path`; returns `path`."""
    import torch

    from skyroute.classes import NAMES
    from skyroute.io.weights import save_weights
    from skyroute.perception.network import SegNet

    with torch.random.fork_rng():
        torch.manual_seed(seed)
        net = SegNet(TINY_NET)
        with torch.no_grad():
            for _ in range(2):
                net(torch.rand(2, 3, 32, 32) * 2 - 1, generator=torch.Generator())
            if temperature is not None:
                net.temperature.fill_(temperature)
    save_weights(net.state_dict(), path, {"config": TINY_NET.to_dict(),
                                          "classes": list(NAMES), **card})
    return path


def loop_perception():
    """The loop city perceived by the pipeline with a fake segmenter unsure on the short way
    (the viewer tests' photo): inpaint with telea, 8 samples, seed 3, samples kept."""
    import skyroute.pipeline as pipeline

    _, img = loop_city()
    models = pipeline.Models(segmenter=FakeSegmenter(unsure_on_short_way()))
    return pipeline.perceive(img, inpainter="telea", samples=8, seed=3, keep_samples=True,
                             models=models)
