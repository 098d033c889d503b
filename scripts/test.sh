#!/usr/bin/env bash
# The test command: installs what the tests need (scripts/setup.sh), then runs every test.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash scripts/setup.sh
export PATH="$PWD/.deps/venv/bin:$PATH"
cargo test --release --workspace --locked "$@"
