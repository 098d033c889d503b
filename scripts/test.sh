#!/usr/bin/env bash
# The test command: installs what the tests need (scripts/setup.sh), then runs every test.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash scripts/setup.sh
export PATH="$PWD/.deps/venv/bin:$PATH"
# The rerun recording feature is a long build; it is built and tested here once, with everything else.
cargo test --release --workspace --locked --features studio/rerun "$@"
