#!/usr/bin/env bash
# Every test, in the release profile (one build shared by all test binaries and the CLI tests).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
cargo test --release --all-targets "$@"
