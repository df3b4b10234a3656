#!/usr/bin/env bash
# Sets up what the tests need (the Python environment) and runs the whole test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh
cargo test --workspace --locked "$@"
