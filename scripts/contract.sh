#!/usr/bin/env bash
# The long form of the contract test (tests/contract.rs): schemathesis with every check, phase and
# the document's links against a real heatflex on loopback with a token. CI runs the short form
# (10 examples per operation, at most 120 s: every operation through all four phases, about
# 8,000 cases); this one runs 100 examples for up to 20 minutes.
#   scripts/contract.sh    # HEATFLEX_CONTRACT_EXAMPLES, _SECONDS and _SEED override
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh test
HEATFLEX_CONTRACT_EXAMPLES="${HEATFLEX_CONTRACT_EXAMPLES:-100}" \
HEATFLEX_CONTRACT_SECONDS="${HEATFLEX_CONTRACT_SECONDS:-1200}" \
  cargo test --locked --test contract -- --nocapture
