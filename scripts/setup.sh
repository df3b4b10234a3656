#!/usr/bin/env bash
# Prepares what heatflex needs besides the Rust toolchain: a Python virtual environment in .venv.
#   ./scripts/setup.sh          serving: FMPy and the ONNX Runtime library (requirements.txt)
#   ./scripts/setup.sh train    training: the learning stack too (requirements-train.txt) and the
#                               Python bindings of BuildingEnv built into the environment
#   ./scripts/setup.sh test     the test command: training plus the test tools
#                               (requirements-test.txt)
# Idempotent; quick when everything is in place.
set -euo pipefail
cd "$(dirname "$0")/.."
profile="${1:-serve}"
case "$profile" in
  serve) requirements=requirements.txt ;;
  train) requirements=requirements-train.txt ;;
  test) requirements=requirements-test.txt ;;
  *) echo "usage: $0 [serve|train|test]" >&2; exit 2 ;;
esac
python="${PYTHON:-python3}"
if [ ! -x .venv/bin/python ]; then
  "$python" -m venv .venv
fi
# A stamp per profile holds the requirement files it was installed from.
stamp=".venv/.heatflex-$profile"
wanted=$(cat requirements*.txt)
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$wanted" ]; then
  # No wheel cache: torch's CUDA wheels (about 3 GB) would otherwise sit on disk twice.
  .venv/bin/python -m pip install --quiet --no-cache-dir --disable-pip-version-check -r "$requirements"
  printf '%s' "$wanted" > "$stamp"
fi
if [ "$profile" != serve ]; then
  # The bindings are rebuilt when their sources changed (maturin's build is incremental). The
  # dev profile (optimised dependencies, see Cargo.toml) shares its build with the tests.
  VIRTUAL_ENV="$PWD/.venv" .venv/bin/maturin develop --quiet --locked \
    -m crates/env-py/Cargo.toml >/dev/null
fi
