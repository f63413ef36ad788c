#!/bin/sh
# Run from the repository root: tools/ablate_segmenter.sh, then
# .venv/bin/python tools/ablate_segmenter_table.py prints the table (docs/perception.md).
# Levers of the pretrained segmenter: each run 100 steps (one epoch, the same schedule), the
# baseline being the shipped run's settings.
common="--data data/train,data/train-dr --val data/val --val-limit 20 --encoder efficientnet-lite0 \
  --encoder-lr-scale 0.3 --real-share 0.5 --real-scale 0.6,1.6 --real-gsd 0.07,1 --photometric 0.7 \
  --scale 0.4,1.33 --crop 192 --batch 8 --lr 1e-3 --epochs 1 --steps-per-epoch 100 --seed 7 \
  --threads 2 --no-calibrate --mapping dubai,hot --real-val-groups tile1,tile5,banepa"
hot="--real ../shared/realdata/dubai,../shared/realdata/hot-buildings \
  --real-groups tile2,tile3,tile4,tile6,tile8,zanzibar,kampala,nairobi,philippines"
for run in base scratch frozen nohot; do
  case $run in
    base) extra="$hot --freeze-blocks 5";;
    scratch) extra="$hot --freeze-blocks 0 --no-pretrained";;
    frozen) extra="$hot --freeze-blocks 16";;
    nohot) extra="--real ../shared/realdata/dubai,../shared/realdata/hot-buildings \
      --real-groups tile2,tile3,tile4,tile6,tile8 --freeze-blocks 5";;
  esac
  nice .venv/bin/skyroute train segment $common $extra --quiet --out runs/ablate-$run.safetensors \
    > runs/ablate-$run.log 2>&1
done
