#!/usr/bin/env bash
# The main job: install what is missing, build ds4d (release) and run it. With no arguments it
# validates the shipped Panda model against Pinocchio's reference values, then runs the scripted
# expert on Lift headless (five episodes); any arguments are passed to `ds4d` instead (e.g.
# `scripts/run.sh bench dynamics`, `scripts/run.sh headless --task stack --episodes 10`).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
cargo build --release
if [ $# -gt 0 ]; then
    exec ./target/release/ds4d "$@"
fi
./target/release/ds4d model check tests/fixtures/panda_pinocchio.json
./target/release/ds4d headless --task lift --policy scripted --episodes 5
