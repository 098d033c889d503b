#!/usr/bin/env bash
# The main job on the built-in default: installs what it needs, builds the studio, runs the
# basic scene headless (seed 1, the arm holding its start pose), writes out/basic.png and
# prints the metrics.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash scripts/setup.sh
cargo build --release --locked -p studio
./target/release/studio --headless sim --scenario basic --seed 1 --render out/basic.png "$@"
