"""What limits the shipped amodal network on the hidden ground: diagnostics on validation
seeds, printed (and written) as markdown. Nothing here is chosen or shipped; it says where
the misses of issue 12's hidden-ground goals come from.

    .venv/bin/python tools/hidden_diagnosis.py [--scenes 40] [--samples 20] \
        [--fit-scenes 20] [--size 512] [--out docs/results/hidden-diagnosis-val.md]

Validation seeds 100000 on (`--scenes`, 512², the classic city, as `skyroute evaluate
perception`); the first half is set A (where anything is fitted), the second set B (where
it is checked). Set A is not clean for the shipped network: its temperatures were fitted
and its checkpoint chosen on seeds 100000-100019, so A's figures are in-sample; read B's.
Training seeds 0, 20, ... (`--fit-scenes` of them) for the fit check. Each scene is
perceived by the shipped amodal network alone (as `perception="amodal"` runs it, less the
segmenter's fill of the two classes it never learnt; seed: the scene's), and the
diagnostics read the hidden ground (`Scene.hidden_ground`) only:

1. fit: navigable IoU on training scenes against validation scenes;
2. by what covers the ground (the perspective label: tree, building, vehicle);
3. by depth into the occluded region (pixels to the nearest seen ground, the true mask);
4. AUROC of candidate uncertainty scores for the errors (U is the one the goal names);
5. a temperature per depth (log-linear between knots, fitted freely by NLL on A; an upper
   bound: it reads the true occlusion mask, which the pipeline does not have);
6. test-time flipping: the same network on the mirrored photo, averaged in.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

KNOTS = (0.0, 2.0, 4.0, 8.0, 16.0, 32.0)
GOAL_MARK = " (the goal's)"
DEPTH_BINS = ((0, 2), (2, 4), (4, 8), (8, 16), (16, None))


def _hidden_samples(amodal, image: np.ndarray, hidden: np.ndarray, samples: int, seed: int,
                    flip: bool = False) -> np.ndarray:
    """`(n, K, P)` float32 sample probabilities of the ground head on the hidden pixels."""
    x = image[:, ::-1] if flip else image  # a synthetic photo's nadir is its centre
    pred = amodal.predict(np.ascontiguousarray(x), samples=samples, seed=seed,
                          keep_samples=True)
    sp = pred.sample_probs[..., ::-1] if flip else pred.sample_probs
    return np.ascontiguousarray(sp[:, :, hidden])


def _scores(sp: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    """Per-scene scores of sample probabilities `(n, K, P)` on the hidden pixels: the
    evaluation's (`experiments.perceptions.hidden_scores`), accuracy, confidence and the
    AUROCs of the other uncertainty scores."""
    from skyroute.experiments.perceptions import hidden_scores
    from skyroute.perception.metrics import auroc

    p = sp.mean(axis=0)
    pred = p.argmax(axis=0)
    u = sp.var(axis=0).mean(axis=0)  # U: the samples' variance, averaged over classes
    scores = hidden_scores(pred, p, u, truth)
    wrong = pred != truth
    entropy = -(p * np.log(np.clip(p, 1e-12, None))).sum(axis=0)
    sample_entropy = -(sp * np.log(np.clip(sp, 1e-12, None))).sum(axis=1).mean(axis=0)
    others = {"1 - max p": 1 - p.max(axis=0), "entropy": entropy,
              "mutual information": entropy - sample_entropy}
    ok = 0 < wrong.sum() < wrong.size
    return {"iou": scores["hidden_nav_iou"], "ece": scores["hidden_ece"],
            "acc": float((~wrong).mean()), "conf": float(p.max(axis=0).mean()),
            "auroc U": scores["hidden_auroc_u"],
            **{f"auroc {k}": auroc(v, wrong) if ok else float("nan") for k, v in others.items()}}


def _depth_scale(theta, depth, torch):
    """exp of a piecewise-linear function of depth (clamped at the last knot)."""
    knots = torch.tensor(KNOTS)
    d = depth.clamp(max=KNOTS[-1])
    i = torch.searchsorted(knots, d, right=True).clamp(1, len(KNOTS) - 1)
    w = (d - knots[i - 1]) / (knots[i] - knots[i - 1])
    return torch.exp(theta[i - 1] * (1 - w) + theta[i] * w)


def _fit_depth_temperature(scenes: list[dict]) -> np.ndarray:
    """Per-knot log temperatures minimising the NLL of the samples' mean on `scenes`."""
    import torch

    theta = torch.zeros(len(KNOTS), requires_grad=True)
    data = [(torch.from_numpy(np.log(np.clip(s["sp"], 1e-12, None))),
             torch.from_numpy(s["depth"]).float(), torch.from_numpy(s["truth"]).long())
            for s in scenes]
    opt = torch.optim.LBFGS([theta], lr=0.5, max_iter=100)

    def closure():
        opt.zero_grad()
        nll, n = 0.0, 0
        for logp, depth, y in data:
            p = torch.softmax(logp / _depth_scale(theta, depth, torch), 1).mean(0)
            nll = nll - torch.log(p.gather(0, y[None]).clamp_min(1e-12)).sum()
            n += y.numel()
        loss = nll / n
        loss.backward()
        return loss

    for _ in range(3):
        opt.step(closure)
    return theta.detach().numpy()


def _rescaled(sp: np.ndarray, depth: np.ndarray, theta: np.ndarray) -> np.ndarray:
    import torch

    logp = torch.from_numpy(np.log(np.clip(sp, 1e-12, None)))
    s = _depth_scale(torch.from_numpy(theta), torch.from_numpy(depth).float(), torch)
    return torch.softmax(logp / s, 1).numpy()


def _mean(rows: list[dict], key: str) -> float:
    """The mean over scenes, NaN (a scene without navigable hidden ground, or without
    errors) left out; NaN when every scene's is."""
    values = np.array([r[key] for r in rows], float)
    return float(values[np.isfinite(values)].mean()) if np.isfinite(values).any() else float("nan")


def diagnose(scenes: int = 40, samples: int = 20, fit_scenes: int = 20, size: int = 512
             ) -> str:
    """The report (markdown) over `scenes` validation scenes and `fit_scenes` training
    scenes of side `size`, the amodal network drawing `samples` MC samples."""
    from scipy import ndimage
    from tqdm import tqdm

    from skyroute.classes import NAMES, navigable
    from skyroute.perception.load import load_segmenter
    from skyroute.perception.metrics import confusion, iou_from_confusion
    from skyroute.world import make_scene

    amodal = load_segmenter("amodal")
    nav = navigable()
    k_own = len(amodal.card["classes"]) - len(amodal.card.get("unseen_classes") or ())
    val, fit_train = [], []
    seeds = [100000 + i for i in range(scenes)]
    train_seeds = list(range(0, 20 * fit_scenes, 20))
    for seed in tqdm(seeds + train_seeds, desc="scenes", unit="scene"):
        scene = make_scene(seed, size)
        hidden = np.asarray(scene.hidden_ground)
        truth = np.asarray(scene.ground_labels)[hidden].astype(np.int64)
        sp = _hidden_samples(amodal, np.asarray(scene.image), hidden, samples, seed)
        rec = {"seed": seed, "sp": sp, "truth": truth, **_scores(sp, truth)}
        if seed < 100000:
            fit_train.append({k: v for k, v in rec.items() if k != "sp"})
            continue
        occluded = np.asarray(scene.occluded)
        rec["depth"] = ndimage.distance_transform_edt(occluded)[hidden].astype(np.float32)
        rec["cover"] = np.asarray(scene.labels)[hidden]
        rec["flip"] = _hidden_samples(amodal, np.asarray(scene.image), hidden, samples,
                                      seed, flip=True)
        val.append(rec)
    half = len(val) // 2
    set_a, set_b = val[:half], val[half:]
    lines = [f"# What limits the amodal network on the hidden ground (validation seeds "
             f"{seeds[0]}-{seeds[-1]}, {size}², {samples} MC samples)", "",
             f"`.venv/bin/python tools/hidden_diagnosis.py --scenes {scenes} --samples "
             f"{samples} --fit-scenes {fit_scenes} --size {size}`; the shipped "
             f"`segmenter-amodal` ({amodal.card['sha256'][:8]}…), "
             f"which learnt {k_own} classes; set A seeds {seeds[0]}-{seeds[half - 1]}, "
             f"set B {seeds[half]}-{seeds[-1]}. The shipped network's temperatures were "
             f"fitted and its checkpoint chosen on seeds 100000-100019, so where A overlaps "
             f"them its figures are in-sample: read B's.", ""]

    lines += ["## 1. Fit: training scenes against validation scenes", "",
              "| scenes | navigable IoU, hidden | accuracy | ECE (mean of scenes) |",
              "|---|---|---|---|",
              f"| training seeds {train_seeds[0]}-{train_seeds[-1]} (step 20) | "
              f"{_mean(fit_train, 'iou'):.3f} {_interval(fit_train, 'iou')} | "
              f"{_mean(fit_train, 'acc'):.3f} | {_mean(fit_train, 'ece'):.4f} |",
              f"| validation (all {len(val)}) | {_mean(val, 'iou'):.3f} {_interval(val, 'iou')} | "
              f"{_mean(val, 'acc'):.3f} "
              f"| {_mean(val, 'ece'):.4f} |", ""]

    means = [r["sp"].mean(0) for r in val]  # the samples' mean, each scene once
    truth = np.concatenate([r["truth"] for r in val])
    pred = np.concatenate([m.argmax(0) for m in means])
    confidence = np.concatenate([m.max(0) for m in means])
    cover = np.concatenate([r["cover"] for r in val])
    lines += ["## 2. By what covers the ground (pooled over validation)", "",
              "| seen there | share of hidden | navigable IoU | accuracy |", "|---|---|---|---|"]
    for k in np.unique(cover):
        m = cover == k
        iou = iou_from_confusion(confusion(nav[truth[m]], nav[pred[m]], 2))[1]
        lines.append(f"| {NAMES[k]} | {m.mean():.3f} | {iou:.3f}"
                     f" | {(truth[m] == pred[m]).mean():.3f} |")
    conf = confusion(truth, pred, len(NAMES)) / truth.size
    pairs = sorted(((conf[a, b], a, b) for a in range(len(NAMES)) for b in range(len(NAMES))
                    if a != b), reverse=True)[:6]
    lines += ["", "Largest confusions (share of all hidden pixels): " + "; ".join(
        f"{NAMES[a]} taken for {NAMES[b]} {v:.3f}" for v, a, b in pairs) + ".", ""]

    depth = np.concatenate([r["depth"] for r in val])
    hit = truth == pred
    lines += ["## 3. By depth into the occluded region (pooled over validation)", "",
              "| depth, px | share | mean confidence | accuracy |", "|---|---|---|---|"]
    for lo, hi in DEPTH_BINS:
        m = (depth >= lo) & (depth < (hi if hi is not None else np.inf))
        lines.append(f"| {lo}-{hi if hi is not None else ''} | {m.mean():.3f} | "
                     f"{confidence[m].mean():.3f} | {hit[m].mean():.3f} |")
    per_depth = np.array([r["depth"].mean() for r in val])
    gap = np.array([r["conf"] - r["acc"] for r in val])
    lines += ["", f"Across scenes, mean depth and overconfidence (confidence − accuracy) "
              f"correlate {np.corrcoef(per_depth, gap)[0, 1]:.2f}.", ""]

    names = [k for k in val[0] if k.startswith("auroc ")]
    lines += ["## 4. AUROC of uncertainty scores for the errors (mean of scenes)", "",
              "| score | set A | set B |", "|---|---|---|"]
    lines += [f"| {n[6:]}{GOAL_MARK if n == 'auroc U' else ''} | "
              f"{_mean(set_a, n):.3f} | {_mean(set_b, n):.3f} |" for n in names]
    lines.append("")

    theta = _fit_depth_temperature(set_a)
    scaled = [_scores(_rescaled(r["sp"], r["depth"], theta), r["truth"]) for r in val]
    lines += ["## 5. A temperature per occlusion depth (true mask; fitted on A)", "",
              "Temperatures at depths " + ", ".join(f"{d:g}" for d in KNOTS) + " px: "
              + ", ".join(f"{t:.2f}" for t in np.exp(theta)) + ".", "",
              "| | ECE A | ECE B | AUROC U, B | IoU B |", "|---|---|---|---|---|",
              f"| as shipped | {_mean(set_a, 'ece'):.4f} | {_mean(set_b, 'ece'):.4f} | "
              f"{_mean(set_b, 'auroc U'):.3f} | {_mean(set_b, 'iou'):.3f} |",
              f"| depth temperature | {_mean(scaled[:half], 'ece'):.4f} | "
              f"{_mean(scaled[half:], 'ece'):.4f} | "
              f"{_mean(scaled[half:], 'auroc U'):.3f} | "
              f"{_mean(scaled[half:], 'iou'):.3f} |",
              f"| change on B (95 % bootstrap interval over its scenes) | | "
              f"{_change(scaled[half:], set_b, 'ece', 4)} | "
              f"{_change(scaled[half:], set_b, 'auroc U')} | "
              f"{_change(scaled[half:], set_b, 'iou')} |", ""]

    n = samples
    flipped = [_scores(np.concatenate([r["sp"][: n // 2], r["flip"][: n - n // 2]]),
                       r["truth"]) for r in val]
    lines += ["## 6. Test-time flipping (half the samples on the mirrored photo)", "",
              "Costs one more trunk pass of the amodal network (0.235 s at 512² in "
              "docs/pipeline.md's `bench_runtime.py` table).", "",
              "| | navigable IoU | ECE | AUROC U |", "|---|---|---|---|",
              f"| as shipped | {_mean(val, 'iou'):.3f} | {_mean(val, 'ece'):.4f} | "
              f"{_mean(val, 'auroc U'):.3f} |",
              f"| flipped half | {_mean(flipped, 'iou'):.3f} | {_mean(flipped, 'ece'):.4f} | "
              f"{_mean(flipped, 'auroc U'):.3f} |",
              f"| change (95 % bootstrap interval over the scenes) | "
              f"{_change(flipped, val, 'iou')} | {_change(flipped, val, 'ece', 4)} | "
              f"{_change(flipped, val, 'auroc U')} |", ""]
    return "\n".join(lines)


def _interval(rows: list[dict], key: str) -> str:
    """The 95 % bootstrap interval over scenes of the mean of `key`."""
    from skyroute.experiments.perceptions import bootstrap_ci

    lo, hi = bootstrap_ci(np.array([r[key] for r in rows], float))
    return f"[{lo:.3f}, {hi:.3f}]"


def _change(after: list[dict], before: list[dict], key: str, digits: int = 3) -> str:
    """The mean per-scene change of `key`, with its bootstrap interval over the scenes."""
    from skyroute.experiments.perceptions import bootstrap_ci

    d = np.array([a[key] - b[key] for a, b in zip(after, before, strict=True)], float)
    lo, hi = bootstrap_ci(d)
    return f"{np.nanmean(d):+.{digits}f} [{lo:+.{digits}f}, {hi:+.{digits}f}]"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=40, help="validation scenes (40)")
    ap.add_argument("--samples", type=int, default=20, help="MC samples (20, the default)")
    ap.add_argument("--fit-scenes", type=int, default=20,
                    help="training scenes, seeds 0, 20, ... (20, at most 20)")
    ap.add_argument("--size", type=int, default=512, help="image side (512)")
    ap.add_argument("--out", help="also write the report here (markdown)")
    args = ap.parse_args(argv)
    if args.scenes < 4 or args.samples < 2 or not 1 <= args.fit_scenes <= 20 or args.size < 64:
        ap.error("need --scenes >= 4, --samples >= 2, --fit-scenes 1 to 20 (training seeds "
                 "0-399, every 20th), --size >= 64")
    text = diagnose(args.scenes, args.samples, args.fit_scenes, args.size)
    print(text)
    if args.out:
        from skyroute.io.atomic import write_text

        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        write_text(args.out, text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
