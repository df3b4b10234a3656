#!/usr/bin/env bash
# Portfolio speed: BUILDINGS houses (the study's house with the transmission loss coefficient,
# tank volume and heat-pump capacity spread around it; the same list every run) over the
# January–March season under POLICY, as whole processes:
#   - `heatflex evaluate --buildings FILE --controllers POLICY` (all houses in step, one ONNX call
#     per control step per thread, THREADS threads);
#   - the same portfolio as one job of the API (`POST /v1/evaluations` with `building_ids`, on a
#     `heatflex serve` of its own on a free loopback port with a fresh database; the buildings are
#     registered before, untimed; timed from the POST to the job's `done`);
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
import socket
import statistics
import subprocess
import tempfile
import time
import urllib.request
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

with socket.socket() as s:
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
base = f"http://127.0.0.1:{port}"
server = subprocess.Popen(
    [binary, "serve", "--bind", f"127.0.0.1:{port}", "--db", str(work / "heatflex.db")],
    stdout=subprocess.DEVNULL,
    stderr=subprocess.DEVNULL,
)


def api(method, path, body=None):
    request = urllib.request.Request(
        base + path,
        method=method,
        data=None if body is None else json.dumps(body).encode(),
        headers={"authorization": f"Bearer {token}", "content-type": "application/json"},
    )
    with urllib.request.urlopen(request) as answer:
        return json.loads(answer.read())


try:
    for _ in range(100):
        try:
            urllib.request.urlopen(base + "/health")
            break
        except OSError:
            time.sleep(0.1)
    token = (work / "heatflex.admin-token").read_text().strip()
    ids = [
        api(
            "POST",
            "/v1/buildings",
            {
                "name": h["name"],
                "congestion_point": "ean.871685900012636543",
                "parameters": {k: v for k, v in h.items() if k != "name"},
            },
        )["id"]
        for h in houses
    ]

    def api_job():
        start = time.perf_counter()
        job = api("POST", "/v1/evaluations", {"building_ids": ids, "policies": [policy]})
        while job["status"] in ("queued", "running"):
            time.sleep(0.05)
            job = api("GET", f"/v1/evaluations/{job['id']}")
        assert job["status"] == "done", job
        return time.perf_counter() - start

    wall([portfolio]), wall(one_by_one[:1]), api_job()
    rates = {"portfolio": [], "api": [], "one by one": []}
    for _ in range(runs):
        rates["portfolio"].append(count / wall([portfolio]) * 60.0)
        rates["api"].append(count / api_job() * 60.0)
        rates["one by one"].append(sample / wall(one_by_one) * 60.0)
finally:
    server.terminate()
    server.wait()
ratios = [a / b for a, b in zip(rates["portfolio"], rates["one by one"])]
api_ratios = [a / b for a, b in zip(rates["api"], rates["one by one"])]
print(f"Jan-Mar season, policy {policy}, {runs} rounds (median building-seasons per minute)")
print(
    f"  heatflex evaluate --buildings ({count} houses, {threads} threads)"
    f"  {statistics.median(rates['portfolio']):7.0f} /min"
)
print(
    f"  POST /v1/evaluations with building_ids ({count} houses, one job)"
    f"  {statistics.median(rates['api']):7.0f} /min"
)
print(
    f"  heatflex simulate, one house per process ({sample} houses)"
    f"   {statistics.median(rates['one by one']):7.0f} /min"
)
print(f"  ratio portfolio / one by one: {statistics.median(ratios):.2f}x")
print(f"  ratio API job / one by one: {statistics.median(api_ratios):.2f}x")
PY
