#!/usr/bin/env bash
# The long fuzz run (tests/fuzz.rs): 100,000 cases per target (PROPTEST_CASES overrides) in the
# test profile the suite already built, and the rate. Zero panics is the pass mark; proptest
# keeps a failing input in tests/fuzz.proptest-regressions, committed so that it is replayed first
# on every later run.
set -euo pipefail
cd "$(dirname "$0")/.."
cases="${PROPTEST_CASES:-100000}"
cargo test --locked --test fuzz --no-run
start=$(date +%s.%N)
PROPTEST_CASES="$cases" cargo test --locked --test fuzz -- --test-threads 2
end=$(date +%s.%N)
targets=$(grep -c '^    fn ' tests/fuzz.rs)
python3 -c "import sys; c, t, s = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[4]) - float(sys.argv[3]); print(f'fuzz: {t} targets x {c} cases = {t * c} cases in {s:.0f} s ({t * c / s:.0f} cases/s on 2 threads), no panic')" "$cases" "$targets" "$start" "$end"
