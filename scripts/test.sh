#!/usr/bin/env bash
# Sets up what the tests need (the Python environment with the training and test sets, the
# bindings) and runs the whole suite:
# the Rust workspace, then the Python tests of the training side.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh test
# Library, binary and integration tests. The workspace has no doc examples, and rustdoc was seen
# reading a stale .rmeta of pyo3 after clippy's and maturin's builds in the same target folder.
cargo test --workspace --locked --lib --bins --tests "$@"
.venv/bin/python -m pytest training/tests -q
