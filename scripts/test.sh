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
# The black-box suite once more on PostgreSQL (each test process starts a throw-away cluster on
# 127.0.0.1; the schema and two-replica tests above run on it already). `--workspace` builds with
# the features of the run above; without it cargo builds a second variant of heatflex.
HEATFLEX_TEST_DB=postgres cargo test --workspace --locked \
  --test api --test api_evaluations --test auth --test crash --test history --test metrics \
  --test weather --test gateway --test settlement \
  --test service --test store --test uftp --test contract --test docs_page --test offer_page \
  --test load "$@"
# The calibration job on PostgreSQL too (the synthetic houses' fit, the same on both, runs once above).
HEATFLEX_TEST_DB=postgres cargo test --workspace --locked --test calibration a_calibration_job "$@"
.venv/bin/python -m pytest training/tests -q
