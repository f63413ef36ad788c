"""Two temperatures: one for the trunk's logits, one for the context branch's.

Why. Training fits one softmax temperature on all validation pixels. For the amodal network
that is not enough where it matters: on the hidden ground the trunk, which sees only what is
near, is confidently wrong (a canopy says "tree", the ground under it is road), while the
context branch carries what lies beneath. Dividing the two kinds of logits by their own
temperatures, fitted by the NLL of the MC-mean probabilities on validation pixels (a proper
scoring rule), fixes much of that; docs/perception.md gives the figures.

The pair is folded into the weights (`fold_temperatures`): `temperature` becomes the
trunk's and `ctx_head` is scaled by `t_fine / t_branch`, so both runtimes (ONNX Runtime and
torch) run the result unchanged and older files stay valid.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterable, Mapping

import numpy as np
import torch
from tqdm import tqdm

from skyroute.datasets.realsets import open_real_sets
from skyroute.datasets.seeds import check_validation_seeds
from skyroute.datasets.segmentation import SegmentationFolder, open_folder
from skyroute.errors import SkyrouteError
from skyroute.ground import hidden_ground
from skyroute.io.weights import check_weights_out, load_weights, save_weights
from skyroute.perception.load import build_segmenter, segmenter_file
from skyroute.perception.network import SegNet
from skyroute.training.losses import mc_nll
from skyroute.training.validation import image_logit_parts

#: where the NLL is measured: every pixel, or the hidden ground (`ground.hidden_ground`)
PIXELS = ("all", "hidden")

#: temperatures tried, each (log-spaced, 8 % apart)
GRID = tuple(float(t) for t in np.exp(np.linspace(np.log(0.3), np.log(3.0), 31)))


def members(labels: torch.Tensor, k: int, sets: bool = False) -> torch.Tensor:
    """`(K, P)` bool: which classes each pixel's label allows (one class, or a set's bits),
    so that synthetic labels and real partial labels are scored by one NLL.

    Examples
    --------
    >>> import torch
    >>> members(torch.tensor([0, 2]), 3).int().tolist()
    [[1, 0], [0, 0], [0, 1]]
    >>> members(torch.tensor([5]), 3, sets=True).int().flatten().tolist()
    [1, 0, 1]
    """
    ks = torch.arange(k)[:, None]
    if sets:
        return ((labels.to(torch.int64)[None] >> ks) & 1).bool()
    return labels[None] == ks


def fit_temperatures(fine: torch.Tensor, coarse: torch.Tensor, labels: torch.Tensor,
                     grid: tuple[float, ...] = GRID, start: float | None = None
                     ) -> tuple[float, float, float]:
    """The two temperatures minimising the NLL of `softmax(fine/t_fine + coarse/t_branch)`
    averaged over the MC samples, on the given pixels.

    Parameters
    ----------
    fine : torch tensor `(1, K, P)`, the trunk's logits before any temperature.
    coarse : torch tensor `(n, K, P)`, the branch's (upsampled) logits, one row a sample.
    labels : torch int64 tensor `(P,)`, the true class of each pixel, or bool `(K, P)`
        `members` (the classes a partial label allows).
    grid : the temperatures tried for each of the two (every pair of them).
    start : a temperature the pair `(start, start)` is also tried at (the network's own),
        so that the fit never returns a worse NLL than the weights had.

    Returns
    -------
    (t_fine, t_branch, nll) : the best pair and its mean NLL.

    Examples
    --------
    >>> import torch
    >>> g = torch.Generator().manual_seed(0)
    >>> labels = torch.randint(0, 3, (2000,), generator=g)
    >>> onehot = torch.nn.functional.one_hot(labels, 3).T[None].float()
    >>> fine = 8.0 * onehot + 4.0 * torch.randn(1, 3, 2000, generator=g)  # overconfident
    >>> coarse = 2.0 * onehot + 0.1 * torch.randn(4, 3, 2000, generator=g)
    >>> t_fine, t_branch, _ = fit_temperatures(fine, coarse, labels)
    >>> t_fine > t_branch
    True
    """
    def nll(tf: float, tc: float) -> float:
        return mc_nll(fine / tf + coarse / tc, labels)

    pairs = [(a, b) for a in grid for b in grid] + ([] if start is None else [(start, start)])
    best = min((nll(a, b), a, b) for a, b in pairs)
    return best[1], best[2], best[0]


def fold_temperatures(tensors: Mapping, t_fine: float, t_branch: float) -> dict:
    """The weights with the two temperatures folded in (see the module docstring).

    Parameters
    ----------
    tensors : a segmenter's weights (torch tensors by name), which are not changed.
    t_fine, t_branch : the trunk's and the context branch's temperatures.

    Returns
    -------
    dict : new weights whose runtimes divide the trunk's logits by `t_fine` and the
        branch's by `t_branch`.

    Examples
    --------
    >>> import torch
    >>> t = {"temperature": torch.tensor(0.5), "ctx_head.weight": torch.ones(2, 1, 1, 1),
    ...      "ctx_head.bias": torch.ones(2), "head.bias": torch.ones(2)}
    >>> out = fold_temperatures(t, 2.0, 0.5)
    >>> float(out["temperature"]), out["ctx_head.weight"].flatten().tolist()
    (2.0, [4.0, 4.0])
    """
    if not (t_fine > 0 and t_branch > 0):
        raise SkyrouteError(f"temperatures must be > 0, got {t_fine}, {t_branch}")
    out = dict(tensors)
    out["temperature"] = torch.tensor(float(t_fine))
    for key in ("ctx_head.weight", "ctx_head.bias"):
        out[key] = tensors[key] * (float(t_fine) / float(t_branch))
    return out


def sample_logits(net: SegNet, folder: SegmentationFolder, indices: Iterable[int], *,
                  pixels: str, mc: int, per_image: int, seed: int, progress: bool = False
                  ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Raw trunk logits `(1,K,P)`, branch logits `(mc,K,P)` and labels `(P,)` at up to
    `per_image` random pixels of each image (of its hidden ground with `pixels="hidden"`);
    a synthetic photo's nadir is its centre, as in training.

    Examples
    --------
    >>> import tempfile
    >>> from skyroute.perception.network import NetConfig
    >>> from skyroute.world.dataset import make_dataset
    >>> root = tempfile.mkdtemp()
    >>> _ = make_dataset(root, [1], size=32, progress=False)
    >>> net = SegNet(NetConfig(widths=(4, 4, 8, 8, 8), branch_width=4))
    >>> fine, coarse, labels = sample_logits(net, open_folder(root), [0], pixels="all", mc=2,
    ...                                      per_image=10, seed=0)
    >>> tuple(labels.shape), coarse.shape[0]
    ((10,), 2)
    """
    rng = np.random.default_rng(seed)
    gen = torch.Generator().manual_seed(seed)
    fines, coarses, labels = [], [], []
    net.eval()
    with torch.inference_mode():
        for i in tqdm(indices, desc="calibrating", disable=not progress, file=sys.stderr,
                      mininterval=2.0):
            image, lab = folder.load(i)
            h, w = lab.shape
            where = np.ones((h, w), bool) if pixels == "all" else \
                hidden_ground(folder.load_occluded(i), lab)
            flat = np.flatnonzero(where)
            if flat.size == 0:
                continue
            idx = rng.choice(flat, min(per_image, flat.size), replace=False)
            fine, coarse = image_logit_parts(net, image, mc, gen)
            pick = torch.from_numpy(idx)
            fines.append(fine.reshape(1, fine.shape[1], -1)[:, :, pick])
            coarses.append(coarse.reshape(mc, coarse.shape[1], -1)[:, :, pick])
            labels.append(torch.from_numpy(lab.reshape(-1)[idx].astype(np.int64)))
    if not labels:
        raise SkyrouteError(f"no {pixels} pixels to calibrate on in {folder.root}")
    return torch.cat(fines, -1), torch.cat(coarses, -1), torch.cat(labels)


def sample_real_logits(net: SegNet, samples: list, *, mc: int, per_image: int, seed: int
                       ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """`sample_logits` on real photos with class-set labels (`realsets`): trunk and branch
    logits and `(K, P)` bool members at up to `per_image` labelled pixels of each photo,
    taken as orthographic (as training and evaluation take them).

    Examples
    --------
    >>> from skyroute.perception.network import NetConfig
    >>> net = SegNet(NetConfig(widths=(4, 4, 8, 8, 8), branch_width=4))
    >>> sample = (np.zeros((32, 32, 3), np.uint8), np.ones((32, 32), np.uint16), None)
    >>> fine, coarse, allowed = sample_real_logits(net, [sample], mc=2, per_image=10, seed=0)
    >>> fine.shape[-1], coarse.shape[0], allowed.shape[-1]
    (10, 2, 10)
    """
    rng = np.random.default_rng(seed)
    gen = torch.Generator().manual_seed(seed)
    fines, coarses, labels = [], [], []
    net.eval()
    with torch.inference_mode():
        for image, sets, _ in samples:
            flat = np.flatnonzero(sets)
            if flat.size == 0:
                continue
            idx = rng.choice(flat, min(per_image, flat.size), replace=False)
            fine, coarse = image_logit_parts(net, image, mc, gen, orthographic=True)
            pick = torch.from_numpy(idx)
            fines.append(fine.reshape(1, fine.shape[1], -1)[:, :, pick])
            coarses.append(coarse.reshape(mc, coarse.shape[1], -1)[:, :, pick])
            labels.append(torch.from_numpy(sets.reshape(-1)[idx].astype(np.int64)))
    if not labels:
        raise SkyrouteError("no labelled pixels to calibrate on in the real photos")
    k = fines[0].shape[1]
    return torch.cat(fines, -1), torch.cat(coarses, -1), members(torch.cat(labels), k, True)


def reproduce_lines(card: dict) -> list[str]:
    """The card's `reproduce` commands as a list; older cards hold one string.

    Examples
    --------
    >>> reproduce_lines({"reproduce": "skyroute train segment ..."})
    ['skyroute train segment ...']
    >>> reproduce_lines({})
    []
    """
    lines = card.get("reproduce", [])
    return [lines] if isinstance(lines, str) else list(lines)


def calibrate_file(weights: str | os.PathLike, val: str | os.PathLike,
                   out: str | os.PathLike, *, target: str | None = None, pixels: str = "all",
                   images: int = 20, mc: int = 8, per_image: int = 8192, seed: int = 0,
                   half: bool = False, command: str | None = None,
                   progress: bool = False, real: str | list | None = None,
                   mapping: str | list = "dubai", real_groups: list[str] | None = None
                   ) -> dict:
    """Fit the two temperatures of a weights file on validation images and write the
    calibrated file to `out` with its card.

    Parameters
    ----------
    weights : a shipped name ("default", "amodal") or a `.safetensors` path.
    val : a synthetic validation dataset folder (`skyroute dataset make`); test seeds are
        refused (the validation split chooses, the test split only measures).
    out : the calibrated `.safetensors` (card beside it).
    target : the labels the network predicts ("labels" or "ground_labels"); None takes
        the card's.
    pixels : "all", or "hidden" (the hidden ground; needs target "ground_labels").
    images, mc, per_image, seed : the first `images` of `val`, `mc` MC samples, up to
        `per_image` random pixels of each, drawn with `seed`.
    half : store the floats as float16. command : appended to the card's `reproduce`.
    real, mapping, real_groups : real labelled photos to calibrate on as well (the
        validation groups of `realsets`; never groups the network trained on): each real
        set's pixels weigh as much as the synthetic ones together (U is to mean something
        on real photos, not only in the city).

    Returns
    -------
    dict : the card's `calibration` record (both temperatures, NLL before and after, the
        data, and the input file's checksum).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> calibrate_file("default", pathlib.Path(tempfile.mkdtemp()), "x.bin")
    Traceback (most recent call last):
    ...
    skyroute.errors.SkyrouteError: calibrated weights must be a .safetensors file: x.bin
    """
    check_weights_out(out, "calibrated weights")
    if pixels not in PIXELS:
        raise SkyrouteError(f"pixels must be one of {', '.join(PIXELS)}, got {pixels!r}")
    source = segmenter_file(weights)
    tensors, card = load_weights(source, framework="torch")
    target = target or card.get("target", "labels")
    if target != card.get("target", "labels"):
        raise SkyrouteError(f"{source.name} predicts {card.get('target', 'labels')}, "
                            f"not {target}")
    if pixels == "hidden" and target != "ground_labels":
        raise SkyrouteError("pixels 'hidden' needs target ground_labels (the ground under "
                            "the occluders)")
    folder = open_folder(val, target)
    seeds = folder.seeds()
    if seeds is None:
        raise SkyrouteError(f"{val} has no scenes/ records: calibrate on synthetic "
                            "validation scenes (skyroute dataset make), whose nadir is known")
    seeds = seeds[:images]
    check_validation_seeds(seeds, str(val))
    net = build_segmenter(tensors, card, runtime="torch").net
    if net.config.visible_head:
        raise SkyrouteError(f"{source.name} has a visible head: calibrate the network "
                            "before its visible head is trained (skyroute train "
                            "visible-head fits the head's own temperatures)")
    fine, coarse, labels = sample_logits(net, folder, range(len(seeds)), pixels=pixels,
                                         mc=mc, per_image=per_image, seed=seed,
                                         progress=progress)
    real_record = None
    if real is not None:
        fine, coarse, labels, real_record = _with_real(
            net, card, (fine, coarse, labels), real, mapping, real_groups,
            mc=mc, seed=seed, progress=progress)
    t0 = float(tensors["temperature"])
    t_fine, t_branch, after = fit_temperatures(fine, coarse, labels, start=t0)
    before = fit_temperatures(fine, coarse, labels, grid=(t0,))[2]
    edge = {GRID[0], GRID[-1]} & {t_fine, t_branch}
    record = {"fine_temperature": round(t_fine, 4), "branch_temperature": round(t_branch, 4),
              "pixels": pixels, "target": target, "images": len(seeds), "mc_samples": mc,
              "pixels_used": int(labels.shape[-1]), "data": str(val),
              "seeds": [min(seeds), max(seeds)], "seed": seed,
              "nll_before": round(before, 4), "nll_after": round(after, 4),
              **({"real": real_record} if real_record else {}),
              "at_grid_edge": bool(edge), "input_sha256": card.get("sha256"),
              "folded": "temperature = fine_temperature; ctx_head scaled by "
                        "fine_temperature / branch_temperature"}
    card = {k: v for k, v in card.items() if k not in ("sha256", "file")}
    card["calibration"] = record
    if command:
        card["reproduce"] = [*reproduce_lines(card), command]
    save_weights(fold_temperatures(tensors, t_fine, t_branch), out, card, half=half)
    return record


def _with_real(net: SegNet, card: dict, synthetic: tuple, real, mapping, groups,
               *, mc: int, seed: int, progress: bool) -> tuple:
    """The synthetic pixels and, as many again per real set, its validation photos' pixels
    (members as labels); refuses groups the card says the network trained on."""
    fine, coarse, labels = synthetic
    trained = {g for rs in (card.get("training", {}).get("real") or [])
               if isinstance(rs, dict) for g in rs.get("groups", [])}
    if set(groups or []) & trained:
        raise SkyrouteError(f"real group {sorted(set(groups) & trained)[0]!r} trained the "
                            "network: calibrate on validation groups only")
    sets = open_real_sets(real, mapping, [], list(groups or []), progress=progress)
    parts = [(fine, coarse, members(labels, fine.shape[1]))]
    record = []
    for rs in sets:
        per_image = max(256, labels.numel() // max(1, len(rs.val)))
        parts.append(sample_real_logits(net, rs.val, mc=mc, per_image=per_image, seed=seed))
        record.append({"set": rs.name, "groups": rs.val_groups, "images": len(rs.val),
                       "pixels_used": int(parts[-1][2].shape[1])})
    return (torch.cat([p[0] for p in parts], -1), torch.cat([p[1] for p in parts], -1),
            torch.cat([p[2] for p in parts], -1), record)
