#!/usr/bin/env bash
# Season speed: the January–March season with an ONNX policy as whole processes, heatflex
# (`heatflex simulate --controller POLICY`, native plant and through the FMU) against the lean
# Python loop over FMPy and onnxruntime on the same FMU and policy
# (benches/baseline/season_fmpy_loop.py, the yardstick; never changed). The commands run in turn,
# RUNS times each after one warm-up; prints every command's median wall time and the ratios
# taken pair by pair (so a machine whose speed drifts keeps them meaningful).
# BEFORE=FILE adds a heatflex binary built from an earlier commit (native plant), so a change is
# measured against the code before it in the same run.
#   RUNS=5 POLICY=comfort [BEFORE=OLDER/heatflex] scripts/bench-season.sh
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh serve
cargo build --release --locked --bin heatflex
[ -f target/fmu/heatflex_house.fmu ] || cargo xtask fmu
RUNS="${RUNS:-5}" POLICY="${POLICY:-comfort}" BEFORE="${BEFORE:-}" .venv/bin/python - <<'PY'
import os
import statistics
import subprocess
import time

runs, policy = int(os.environ["RUNS"]), os.environ["POLICY"]
fmu, onnx = "target/fmu/heatflex_house.fmu", f"policies/{policy}.onnx"
commands = {
    "heatflex, native plant": ["target/release/heatflex", "simulate", "--controller", policy],
    "heatflex, FMU via FMPy": [
        "target/release/heatflex", "simulate", "--controller", policy, "--plant", f"fmu:{fmu}",
    ],
    "Python loop, FMPy + onnxruntime": [
        ".venv/bin/python", "benches/baseline/season_fmpy_loop.py", fmu, onnx,
    ],
}
if os.environ["BEFORE"]:
    commands["heatflex before, native plant"] = [
        os.environ["BEFORE"], "simulate", "--controller", policy,
    ]


def wall(command):
    start = time.perf_counter()
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - start


for command in commands.values():
    wall(command)
times = {name: [] for name in commands}
for _ in range(runs):
    for name, command in commands.items():
        times[name].append(wall(command))
baseline = "Python loop, FMPy + onnxruntime"
print(f"Jan-Mar season, policy {policy}, {runs} runs each, whole process (median wall s)")
for name, seconds in times.items():
    ratios = [b / a for a, b in zip(seconds, times[baseline])]
    print(
        f"  {name:34s} {statistics.median(seconds):7.3f} s"
        f"   baseline/this {statistics.median(ratios):6.2f}x"
        f"   (min {min(seconds):.3f}, max {max(seconds):.3f})"
    )
PY
