"""The lever table of docs/perception.md from the runs of tools/ablate_segmenter.sh."""
import json

rows = [("base", "the shipped settings (pretrained, blocks 0-4 frozen, Dubai + HOT)"),
        ("scratch", "Lite0 from random weights, nothing frozen"),
        ("frozen", "pretrained, the whole encoder frozen"),
        ("nohot", "pretrained, without the HOT tiles (Dubai only)")]
print("| run | synthetic val mIoU | Dubai coarse mIoU | Dubai road | Dubai building "
      "| Banepa building |")
print("|---|---|---|---|---|---|")
for name, what in rows:
    try:
        h = json.load(open(f"runs/ablate-{name}.json"))["history"][-1]
    except FileNotFoundError:
        continue
    r = h["val_real_iou"]
    dub = [v for k, v in r.items() if k.startswith("dubai.")]
    print(f"| {what} | {h['val_miou']:.3f} | {sum(dub)/len(dub):.3f} | {r['dubai.road']:.3f} | "
          f"{r['dubai.building']:.3f} | {r['hot.building']:.3f} |")
