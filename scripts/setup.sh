#!/usr/bin/env bash
# Prepares what heatflex needs besides the Rust toolchain: a Python virtual environment in .venv
# with the packages of requirements.txt (FMPy, the ONNX Runtime library, the training stack) and
# the Python bindings of BuildingEnv built into it. Idempotent; quick when everything is in place.
set -euo pipefail
cd "$(dirname "$0")/.."
python="${PYTHON:-python3}"
if [ ! -x .venv/bin/python ]; then
  "$python" -m venv .venv
fi
stamp=.venv/.heatflex-requirements
if [ ! -f "$stamp" ] || ! cmp -s requirements.txt "$stamp"; then
  # No wheel cache: torch's CUDA wheels (about 3 GB) would otherwise sit on disk twice.
  .venv/bin/python -m pip install --quiet --no-cache-dir --disable-pip-version-check -r requirements.txt
  cp requirements.txt "$stamp"
fi
# The bindings are rebuilt when their sources changed (maturin's build is incremental). The
# dev profile (optimised dependencies, see Cargo.toml) shares its build with the tests.
VIRTUAL_ENV="$PWD/.venv" .venv/bin/maturin develop --quiet --locked \
  -m crates/env-py/Cargo.toml >/dev/null
