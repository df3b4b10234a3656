#!/usr/bin/env bash
# An order delivered by emulated houses, in about two minutes: a heatflex server on a fresh
# SQLite file with its clock at 15:30 Stockholm time on 15 January 2024 running 240 times as
# fast; three houses on one congestion point on the heating curve (`rbc`), each played by
# `heatflex emulate-house` with parameters 10-20 % off its twin's and noisy sensors; a DSO's
# FlexRequest for 17:00-21:00 (0.5 to 9 kW less), the guarded option with pre-heating that
# delivers most ordered (then the cheapest); the evening run; then the order's delivery per ISP
# and per house (`GET /v1/flex-orders/{id}/delivery`) and the at-risk alerts raised.
#   [REFUSE=1] [SPEED=240] [OPTION=option-N] scripts/operate-demo.sh
# REFUSE=1 makes the third house refuse every instruction; OPTION orders another option of the
# offer. The server and the houses are stopped by their PIDs when the script ends.
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/lib/server.sh
SPEED="${SPEED:-240}"
START="2024-01-15T14:30:00Z"
UNTIL="2024-01-15T21:30:00Z"
bin="${HEATFLEX_BIN:-target/release/heatflex}"
[ -x "$bin" ] || cargo build --release --locked --bin heatflex >&2
workdir=$(mktemp -d)
server_pid=""
houses=()
cleanup() {
  for pid in $server_pid "${houses[@]}"; do kill "$pid" 2>/dev/null || true; done
  wait 2>/dev/null || true
  if [ -n "${KEEP:-}" ]; then echo "kept $workdir"; else rm -rf "$workdir"; fi
}
trap cleanup EXIT
HEATFLEX_CLOCK_START="$START" HEATFLEX_CLOCK_SPEED="$SPEED" start_server
json() { python3 -c "import json,sys; d=json.load(sys.stdin); print(eval(sys.argv[1], {'d': d}))" "$1"; }
uuid() { python3 -c 'import uuid; print(uuid.uuid4())'; }
echo "== heatflex at $BASE_URL, clock $(call GET /health | json 'd["clock"]') at ${SPEED}x"

# The houses: twins of the archetype; the real houses 10-20 % off in envelope, mass, tank or pump.
offsets=(
  "transmission_w_per_k = 130.0\nheat_capacity_j_per_k = 14620000.0"
  "transmission_w_per_k = 99.4\nheat_capacity_j_per_k = 20300000.0\ntank_volume_m3 = 0.65"
  "transmission_w_per_k = 126.6\nheat_capacity_j_per_k = 19000000.0\nhp_heating_capacity_w = 10200.0"
)
for i in 0 1 2; do
  building=$(call POST /v1/buildings "{\"name\": \"House $((i + 1))\", \"congestion_point\": \"ean.871685900012636543\", \"policy\": \"rbc\"}")
  bid=$(echo "$building" | json 'd["id"]')
  "$bin" tokens create --db "$workdir/heatflex.db" --account local --scope gateway --building "$bid" \
    --label "emulated house $((i + 1))" > "$workdir/gateway-$i.token" 2> /dev/null
  chmod 600 "$workdir/gateway-$i.token"
  printf "${offsets[$i]}\n" > "$workdir/house-$i.toml"
  refuse=()
  if [ "${REFUSE:-0}" = 1 ] && [ "$i" = 2 ]; then refuse=(--refuse); fi
  "$bin" emulate-house --building "$workdir/house-$i.toml" --building-id "$bid" \
    --token-file "$workdir/gateway-$i.token" --server "$BASE_URL" --seed $((i + 1)) \
    --until "$UNTIL" --log "$workdir/house-$i.csv" "${refuse[@]}" 2> "$workdir/house-$i.log" &
  houses+=($!)
  echo "== house $((i + 1)): building $bid, emulated with $(printf "${offsets[$i]}" | tr '\n' ' ')${refuse[*]:+ (refuses every instruction)}"
done

now=$(call GET /health | json 'd["clock"]')
expires=$(python3 -c 'import datetime as t, sys; print((t.datetime.fromisoformat(sys.argv[1].replace("Z", "+00:00")) + t.timedelta(hours=2)).isoformat())' "$now")
request=$(cat <<JSON
{"message_id": "$(uuid)", "conversation_id": "$(uuid)", "period": "2024-01-15", "isp_duration": "PT15M",
 "time_zone": "Europe/Stockholm", "congestion_point": "ean.871685900012636543", "revision": 1,
 "expiration_date_time": "$expires",
 "isps": [{"disposition": "Requested", "min_power": -9000, "max_power": -500, "start": 69, "duration": 16}]}
JSON
)
answer=$(call POST /v1/flex-requests "$request")
if [ "$(echo "$answer" | json 'd["offer"] is None')" = True ]; then
  echo "== no offer: $(echo "$answer" | json 'd["no_offer_reason"]')"
  exit 1
fi
offer=$(echo "$answer" | json 'd["offer"]["id"]')
# Pre-heating first: an option without it starts the evening from the twin's state, which a
# house leakier than its twin does not reach on its own curve (docs/api.md, "Dispatch").
option="${OPTION:-$(echo "$answer" | json 'sorted([o for o in d["offer"]["options"] if o["band_share"] is not None], key=lambda o: (o["preheat_hours"] == 0, -o["tradeoffs"]["delivered_isps"], o["price"]))[0]["option_reference"]')}"
order=$(call POST /v1/flex-orders "{\"flex_offer_id\": \"$offer\", \"option_reference\": \"$option\", \"order_reference\": \"evening\"}")
oid=$(echo "$order" | json 'd["id"]')
echo "== ordered $option of offer $offer at clock $now: order $oid; the evening runs (about $(( (7 * 3600) / SPEED )) s)"
for pid in "${houses[@]}"; do wait "$pid"; done
call GET "/v1/flex-orders/$oid/delivery" | python3 <(cat <<'PY'
import datetime as t, json, sys
d = json.load(sys.stdin)
day = t.datetime(2024, 1, 14, 23, 0, tzinfo=t.timezone.utc)
print(f"{'ISP':>4} {'local':>5} {'req':>3} {'baseline W':>10} {'ordered W':>9} {'target W':>8} {'planned W':>9} {'measured W':>10} {'delivered W':>11}")
for i in d["isps"]:
    if i["start"] > 90:
        continue
    local = (day + t.timedelta(minutes=15 * (i["start"] - 1)) + t.timedelta(hours=1)).strftime("%H:%M")
    fmt = lambda v: "-" if v is None else f"{v:.0f}"
    print(f"{i['start']:>4} {local:>5} {'yes' if i['requested'] else '':>3} {i['baseline_w']:>10.0f} {i['ordered_w']:>9.0f} "
          f"{i['target_w']:>8.0f} {i['planned_w']:>9.0f} {fmt(i['measured_w']):>10} {fmt(i['delivered_w']):>11}")
for h in d["houses"]:
    print(f"house {h['building_id']}: {'followed' if h['followed'] else 'did not follow: ' + h['reason']} ({h['samples']} samples)")
print(f"isps_delivered_share {d['isps_delivered_share']:.3f}, projected {d['projected_isps_delivered_share']:.3f}, complete {str(d['complete']).lower()}")
PY
)
alerts=$(call GET /metrics | awk '$1 == "heatflex_deliveries_at_risk_total" {print $2}')
echo "deliveries at risk (projected under 80 %, the operator tells the DSO): ${alerts:-0}"
