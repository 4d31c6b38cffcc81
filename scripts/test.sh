#!/usr/bin/env bash
# Every test, in the release profile (one build shared by all test binaries and the CLI tests).
# With no arguments, passing tests' output is shown too (the real-peer tests print their
# latency and rate measurements); arguments go to `cargo test` as they are.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
if [ $# -eq 0 ]; then
    cargo test --release --all-targets -- --show-output
else
    cargo test --release --all-targets "$@"
fi
