#!/usr/bin/env bash
# Retrains the GCAD models that ship in assets/models/<scene>-gcad (the Rollout panel's and
# `eval`'s default policy): collects each scene's 400-episode dataset if missing, trains GCAD
# with the cpu preset on all of it (both strategies, good and bad), and copies the EMA
# weights, config and normalizer. GCAD: the preset's 60 000 steps, one scene at a time on both
# cores (data-parallel, about 26 minutes per scene here).
# Usage: bash scripts/train-default-models.sh [SCENE ...]   (default: all four)
# METHOD=dt retrains the shipped Decision Transformers instead (assets/models/<scene>-dt,
# 2 200 steps as in results/reproduce, about 14 minutes per scene on one core, two at a time).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash scripts/setup.sh
cargo build --release --locked -p studio
studio=./target/release/studio
method=${METHOD:-gcad}
case "$method" in gcad|dt) ;; *) echo "METHOD must be gcad or dt (got '$method')" >&2; exit 2 ;; esac
scenes=("$@")
[ ${#scenes[@]} -eq 0 ] && scenes=(basic empty broad surround)
train() {
  local s=$1
  [ -f "data/$s/meta/info.json" ] || "$studio" --headless collect --scenario "$s" --episodes 400 --out "data/$s" --threads 1
  if [ "$method" = dt ]; then
    "$studio" --headless train --method dt --data "data/$s" --out "runs/reproduce/$s-dt" --steps 2200 --seed 0 --threads 1
    local run="runs/reproduce/$s-dt"
  else
    "$studio" --headless train --method gcad --data "data/$s" --out "runs/$s-gcad-all" --checkpoint-every 5000 --threads "$threads"
    local run="runs/$s-gcad-all"
  fi
  mkdir -p "assets/models/$s-$method"
  cp "$run/checkpoint/"{config.json,meta.json,normalizer.json,model.safetensors} "assets/models/$s-$method/"
  echo "shipped assets/models/$s-$method"
}
# The machine's cores go to one GCAD training at a time (data-parallel: 1.4x on 2 cores, so
# each model is there in 26 minutes; two side by side would take about as long in all), or
# to DT trainings side by side, a thread each.
cores=$(nproc)
if [ "$method" = gcad ]; then
  threads=$cores
  for s in "${scenes[@]}"; do train "$s"; done
else
  i=0
  for s in "${scenes[@]}"; do
    train "$s" &
    i=$((i + 1))
    if [ $((i % cores)) -eq 0 ]; then wait; fi
  done
  wait
fi
