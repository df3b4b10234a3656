#!/usr/bin/env bash
# Sets up what the tests need and runs the whole test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo test --workspace --locked "$@"
