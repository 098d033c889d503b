#!/usr/bin/env bash
# Retrains the vision-language planner that ships in assets/models/planner (the default of
# `plan --planner vlm`, `eval --planner vlm`, `dispatch --planner vlm` and the Plans panel),
# and its LoRA adaptation to unseen structures in assets/models/planner-shelf:
#   1. renders 5,000 randomized lab layouts (edges and walls on any side, five object kinds,
#      distractors, camera jitter) with careful oracle plans into corpus/layouts{,-b};
#      and 3,000 images of the four built-in scenes into corpus/bench;
#   2. trains the planner (cpu preset) on their train splits, scores the validation splits;
#   3. renders 500 shelf layouts (grey storage-box tops as tables, wooden shelf sides as
#      walls) into corpus/shelf and fine-tunes LoRA adapters on them, the base frozen.
# Usage: bash scripts/train-default-planner.sh [SEED]
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
seed=${1:-0}
bash scripts/setup.sh
cargo build --release --locked -p studio
studio=./target/release/studio
[ -f corpus/layouts/corpus.sqlite ] || "$studio" --headless corpus render --n 2000 --out corpus/layouts --layouts lab --seed 1
[ -f corpus/layouts-b/corpus.sqlite ] || "$studio" --headless corpus render --n 3000 --out corpus/layouts-b --layouts lab --seed 3
[ -f corpus/bench/corpus.sqlite ] || "$studio" --headless corpus render --n 3000 --out corpus/bench
"$studio" --headless train-planner --corpus corpus/layouts --corpus corpus/layouts-b --corpus corpus/bench --out runs/planner --preset cpu --seed "$seed"
rm -rf assets/models/planner && mkdir -p assets/models/planner
cp runs/planner/checkpoint/{config.json,meta.json,tokenizer.json,model.safetensors} assets/models/planner/
[ -f corpus/shelf/corpus.sqlite ] || "$studio" --headless corpus render --n 500 --out corpus/shelf --layouts shelf --seed 2
"$studio" --headless finetune-planner --corpus corpus/shelf --base assets/models/planner --out runs/planner-shelf --seed "$seed"
rm -rf assets/models/planner-shelf && mkdir -p assets/models/planner-shelf
cp runs/planner-shelf/checkpoint/{config.json,meta.json,tokenizer.json,model.safetensors,adapter.safetensors} assets/models/planner-shelf/
echo "shipped assets/models/planner and assets/models/planner-shelf"
