#!/usr/bin/env bash
# Sets up and runs the main job: builds heatflex and simulates the study's Jan–Mar season of the
# reference house under the rule-based benchmark, printing its KPIs.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh
cargo run --release --locked -- simulate --controller rbc --start 2024-01-01 --end 2024-04-01 "$@"
