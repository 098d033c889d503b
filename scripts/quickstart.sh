#!/usr/bin/env bash
# The main job on the built-in default: installs what it needs, builds the studio, runs the
# basic scene headless (seed 1) with the scripted push-to-edge expert, writes out/basic.png
# (the book lifted at the end) and prints the metrics. Extra arguments go to `studio sim`.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash scripts/setup.sh
cargo build --release --locked -p studio
./target/release/studio --headless sim --scenario basic --seed 1 --policy expert --render out/basic.png "$@"
