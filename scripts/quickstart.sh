#!/usr/bin/env bash
# The main job on the built-in default: installs what it needs, builds the studio, and opens
# it on the basic scene (seed 1) playing the scripted push-to-edge expert. Without a display
# it runs the same rollout headless instead: out/basic.png (the book lifted at the end) and
# the metrics. Extra arguments go to the studio (window) or to `studio --headless sim`.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash scripts/setup.sh
cargo build --release --locked -p studio
if [ -n "${DISPLAY:-}${WAYLAND_DISPLAY:-}" ]; then
  exec ./target/release/studio --scenario basic --seed 1 --controller expert --play "$@"
fi
./target/release/studio --headless sim --scenario basic --seed 1 --policy expert --render out/basic.png "$@"
echo "(no display, so the rollout ran headless; the window: xvfb-run -a -s '-screen 0 1600x1000x24' ./target/release/studio --renderer glow, or ./target/release/studio on a desktop)"
