#!/usr/bin/env bash
# Portfolio speed: BUILDINGS houses (the study's house with the transmission loss coefficient,
# tank volume and heat-pump capacity spread around it; the same list every run) over the
# January–March season under POLICY, as whole processes:
#   - `heatflex evaluate --buildings FILE --controllers POLICY` (all houses in step, one ONNX call
#     per control step per thread, THREADS threads);
#   - the baseline measured in the same run: `heatflex simulate --controller POLICY --building F`
#     once per house of the first SAMPLE houses, one after the other (one house per process, one
#     policy call per house and step), scaled to building-seasons per minute.
# RUNS rounds of both in turn after a warm-up; prints medians and the ratio taken round by round.
#   RUNS=3 BUILDINGS=100 SAMPLE=4 POLICY=comfort THREADS=2 scripts/bench-portfolio.sh
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh serve
cargo build --release --locked --bin heatflex
RUNS="${RUNS:-3}" BUILDINGS="${BUILDINGS:-100}" SAMPLE="${SAMPLE:-4}" POLICY="${POLICY:-comfort}" \
  THREADS="${THREADS:-2}" .venv/bin/python - <<'PY'
import json
import os
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

runs, count, sample = int(os.environ["RUNS"]), int(os.environ["BUILDINGS"]), int(os.environ["SAMPLE"])
policy, threads = os.environ["POLICY"], os.environ["THREADS"]
binary = "target/release/heatflex"
work = Path(tempfile.mkdtemp())
houses = [
    {
        "name": f"house-{i + 1}",
        "transmission_w_per_k": 90.0 + 50.0 * ((i * 7) % 11) / 10.0,
        "tank_volume_m3": 0.5 + 0.5 * ((i * 3) % 5) / 4.0,
        "hp_heating_capacity_w": 10_000.0 + 4_000.0 * ((i * 5) % 7) / 6.0,
    }
    for i in range(count)
]
(work / "buildings.json").write_text(json.dumps(houses))
singles = []
for house in houses[:sample]:
    path = work / f"{house['name']}.json"
    path.write_text(json.dumps({k: v for k, v in house.items() if k != "name"}))
    singles.append(path)
portfolio = [
    binary, "evaluate", "--buildings", str(work / "buildings.json"), "--controllers", policy,
    "--threads", threads, "--out", str(work / "out"),
]


def wall(commands):
    start = time.perf_counter()
    for command in commands:
        subprocess.run(command, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - start


one_by_one = [[binary, "simulate", "--controller", policy, "--building", str(p)] for p in singles]
wall([portfolio]), wall(one_by_one[:1])
rates = {"portfolio": [], "one by one": []}
for _ in range(runs):
    rates["portfolio"].append(count / wall([portfolio]) * 60.0)
    rates["one by one"].append(sample / wall(one_by_one) * 60.0)
ratios = [a / b for a, b in zip(rates["portfolio"], rates["one by one"])]
print(f"Jan-Mar season, policy {policy}, {runs} rounds (median building-seasons per minute)")
print(
    f"  heatflex evaluate --buildings ({count} houses, {threads} threads)"
    f"  {statistics.median(rates['portfolio']):7.0f} /min"
)
print(
    f"  heatflex simulate, one house per process ({sample} houses)"
    f"   {statistics.median(rates['one by one']):7.0f} /min"
)
print(f"  ratio portfolio / one by one: {statistics.median(ratios):.2f}x")
PY
