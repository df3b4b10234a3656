#!/usr/bin/env bash
# Sets up and runs the main job: the heatflex service on 127.0.0.1:8080 with an embedded SQLite
# file (heatflex.db, created and migrated on start), the shipped policies and data. Stop it with
# Ctrl-C or SIGTERM (graceful shutdown). HEATFLEX_BIND and HEATFLEX_DB override the defaults.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh
cargo build --release --locked --bin heatflex
exec ./target/release/heatflex serve "$@"
