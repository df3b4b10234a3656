#!/usr/bin/env bash
# Sets up what the tests need (the Python environment, the bindings) and runs the whole suite:
# the Rust workspace, then the Python tests of the training side.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh
cargo test --workspace --locked "$@"
.venv/bin/python -m pytest training/tests -q
