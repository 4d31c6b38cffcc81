#!/usr/bin/env bash
# Every test, in the release profile: one build in target/ serves the Python extension module
# (maturin builds python/ against the same library build), every Rust test binary, the CLI tests
# and the Python tests (python/tests, against the real robomimic, gymnasium, ray and h5py).
# With no arguments, passing tests' output is shown too (the real-peer tests print their
# latency and rate measurements); arguments go to `cargo test` as they are (Rust tests only).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
echo "== the Python package (pip install ./python, release build)" >&2
# maturin from .venv (pinned in tests/python/requirements.txt), not a fresh download
PATH="$PWD/.venv/bin:$PATH" .venv/bin/python -m pip install -q --disable-pip-version-check \
    --no-build-isolation --force-reinstall --no-deps ./python
if [ $# -eq 0 ]; then
    cargo test --release --all-targets -- --show-output
    echo "== Python tests (python/tests)" >&2
    .venv/bin/python -m pytest -q -p no:cacheprovider python/tests
else
    cargo test --release --all-targets "$@"
fi
