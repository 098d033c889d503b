#!/usr/bin/env bash
# Retrains the GCAD models that ship in assets/models/<scene>-gcad (the Rollout panel's and
# `eval`'s default policy): collects each scene's 400-episode dataset if missing, trains GCAD
# with the cpu preset on all of it (both strategies, good and bad), and copies the EMA
# weights, config and normalizer. About 23 minutes per scene on one core; scenes run two at
# a time. Usage: bash scripts/train-default-models.sh [SCENE ...]   (default: all four)
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash scripts/setup.sh
cargo build --release --locked -p studio
studio=./target/release/studio
scenes=("$@")
[ ${#scenes[@]} -eq 0 ] && scenes=(basic empty broad surround)
train() {
  local s=$1
  [ -f "data/$s/meta/info.json" ] || "$studio" --headless collect --scenario "$s" --episodes 400 --out "data/$s" --threads 1
  "$studio" --headless train --method gcad --data "data/$s" --out "runs/$s-gcad-all" --checkpoint-every 5000
  mkdir -p "assets/models/$s-gcad"
  cp "runs/$s-gcad-all/checkpoint/"{config.json,meta.json,normalizer.json,model.safetensors} "assets/models/$s-gcad/"
  echo "shipped assets/models/$s-gcad"
}
i=0
for s in "${scenes[@]}"; do
  train "$s" &
  i=$((i + 1))
  if [ $((i % 2)) -eq 0 ]; then wait; fi
done
wait
