#!/usr/bin/env bash
# A DSO built on the shapeshifter-uftp package trades flexibility with heatflex over native UFTP,
# all on 127.0.0.1: heatflex is started on a free port with a fresh database and a key pair made by
# `heatflex keys generate`; three houses on one congestion point and the DSO are registered with
# curl; the DSO (the package, tests/uftp/dso_peer.py) sends a FlexRequest for that congestion
# point, receives FlexRequestResponse, D-Prognosis and FlexOffer (the houses' sum), orders the
# first option and receives the FlexOrderResponse. The offer is then read back through the JSON
# API with its trade-offs, and the message log printed. When no option delivers enough, heatflex
# sends no FlexOffer and the script prints the stored reason. Both processes are stopped by PID at
# the end.
#   scripts/uftp-demo.sh     # PERIOD (default tomorrow in Stockholm); HEATFLEX_POLICIES and
#                            # HEATFLEX_CLOCK_START (a PERIOD in the past needs it) as for serve
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/lib/server.sh
./scripts/setup.sh test >/dev/null 2>&1
PERIOD="${PERIOD:-$(TZ=Europe/Stockholm date -d tomorrow +%F)}"
AGR=agr.heatflex.test
DSO=dso.heatflex.test
CP=ean.871685900012636543
workdir=$(mktemp -d)
server_pid=""
peer_pid=""
cleanup() {
  local rc=$?
  if [ "$rc" != 0 ] && [ -f "$workdir/peer.log" ]; then tail -n 20 "$workdir/peer.log" >&2; fi
  for pid in "$peer_pid" "$server_pid"; do
    if [ -n "$pid" ]; then kill "$pid" 2>/dev/null || true; wait "$pid" 2>/dev/null || true; fi
  done
  rm -rf "$workdir"
}
trap cleanup EXIT

bin="${HEATFLEX_BIN:-target/release/heatflex}"
if [ ! -x "$bin" ]; then cargo build --release --locked --bin heatflex >&2; fi
keypair() { "$bin" keys generate; }
value() { sed -n "s/^$1 = \"\\(.*\\)\"$/\\1/p"; }
agr_keys=$(keypair)
dso_keys=$(keypair)
HEATFLEX_UFTP_DOMAIN=$AGR HEATFLEX_UFTP_SIGNING_KEY=$(echo "$agr_keys" | value private_key) start_server

field() { python3 -c "import json, sys; d = json.load(sys.stdin); print(eval(sys.argv[1], {'d': d, 'json': json}))" "$1"; }

SHOW=$(cat <<'PY'
import json, sys
d, what = json.load(sys.stdin), sys.argv[1]
if what == "offer":
    for o in d["options"]:
        isps = [(int(i["Start"]), int(i.get("Duration", 1)), int(i["Power"])) for i in o["isps"]]
        after = [(s, w) for s, n, w in isps for s in range(s, s + n) if s > 84]
        first = ", ".join(f"{s}: {w} W" for s, _, w in isps[:3])
        peak = max((w for _, w in after), default=0)
        print(f"   {o['attrs']['OptionReference']}: {o['attrs']['Price']} SEK; ISPs {first} ...;"
              f" {len(after)} ISPs after the window (peak {peak:+d} W)")
elif what == "tradeoffs":
    for o in d["options"]:
        t = o["tradeoffs"]
        e = t["end_state"]
        print(f"   {o['option_reference']} ({o['policy']}): {t['delivered_isps']}/{t['requested_isps']} ISPs delivered,"
              f" dT indoor {t['delta_mean_indoor_k']:+.3f} K, dCost {t['delta_cost_sek']:+.2f} SEK,"
              f" dCO2 {t['delta_co2_kg']:+.3f} kg, dE {t['delta_energy_horizon_kwh']:+.2f} kWh over {t['horizon_hours']:.1f} h,"
              f" stored heat at the end {e['valued_heat_kwh']:+.2f} kWh against the run without requests (valued {e['restore_cost_sek']:+.2f} SEK),"
              f" bounds kept by {o['shaping']}")
else:
    for m in d:
        print(f"   {m['direction']:>3} {m['message_type']:<20} {m['status']:<9} {m['result'] or ''}")
PY
)
show() { python3 -c "$SHOW" "$1"; }

for tank in 0.5 0.75 1.0; do
  call POST /v1/buildings "{\"name\": \"UFTP demo house ($tank m3 tank)\", \"congestion_point\": \"$CP\", \"parameters\": {\"tank_volume_m3\": $tank}}" >/dev/null
done
mkfifo "$workdir/to-peer" "$workdir/from-peer"
.venv/bin/python tests/uftp/dso_peer.py --dso-domain $DSO --agr-domain $AGR \
  --dso-private-key "$(echo "$dso_keys" | value private_key)" \
  --agr-public-key "$(echo "$agr_keys" | value public_key)" \
  --agr-url "$BASE_URL/shapeshifter/api/v3/message" --xsd-dir uftp/xsd \
  <"$workdir/to-peer" >"$workdir/from-peer" 2>"$workdir/peer.log" &
peer_pid=$!
exec 3>"$workdir/to-peer" 4<"$workdir/from-peer"
peer() { # command JSON (one line) -> the peer's answer
  printf '%s\n' "$(printf '%s' "$1" | tr -d '\n')" >&3
  local line
  IFS= read -r line <&4
  if echo "$line" | grep -q '"error"'; then echo "DSO: $line" >&2; exit 1; fi
  echo "$line"
}
IFS= read -r ready <&4
endpoint=$(echo "$ready" | field 'd["endpoint"]')
call PUT "/v1/participants/DSO/$DSO" \
  "{\"public_key\": \"$(echo "$dso_keys" | value public_key)\", \"endpoint\": \"$endpoint\", \"congestion_points\": [\"$CP\"]}" >/dev/null
echo "== heatflex ($AGR) at $BASE_URL, the package's DSO ($DSO) at $endpoint"

sent=$(peer "{\"cmd\": \"flex_request\", \"period\": \"$PERIOD\", \"time_zone\": \"Europe/Stockholm\", \"congestion_point\": \"$CP\", \"isps\": [
  {\"disposition\": \"Available\", \"min_power\": -10000, \"max_power\": 10000, \"start\": 1, \"duration\": 68},
  {\"disposition\": \"Requested\", \"min_power\": -9000, \"max_power\": -500, \"start\": 69, \"duration\": 16},
  {\"disposition\": \"Available\", \"min_power\": -10000, \"max_power\": 1500, \"start\": 85, \"duration\": 12}]}")
request_id=$(echo "$sent" | field 'd["message_id"]')
echo "== DSO -> FlexRequest $request_id ($PERIOD 17:00-21:00, 0.5-9 kW less; at most 1.5 kW more after 21:00)"
wait_for() { peer "{\"cmd\": \"wait\", \"match\": {\"type\": \"$1\", \"attrs\": $2}, \"timeout\": 60}"; }
response=$(wait_for FlexRequestResponse "{\"FlexRequestMessageID\": \"$request_id\"}")
echo "== heatflex -> FlexRequestResponse: $(echo "$response" | field 'd["message"]["attrs"]["Result"] + " " + d["message"]["attrs"].get("RejectionReason", "")')"
if [ "$(echo "$response" | field 'd["message"]["attrs"]["Result"]')" != Accepted ]; then
  echo "(no offer: FlexRequests are answered by the stage-3 policies; see docs/controllers.md)" >&2
  exit 1
fi
wait_for D-Prognosis "{\"Period\": \"$PERIOD\"}" >/dev/null
conversation=$(echo "$sent" | field 'd["conversation_id"]')
answered=$(call GET "/v1/uftp/messages?conversation_id=$conversation" | field '[m["record_id"] for m in d if m["message_type"] == "FlexRequest"][0]')
no_offer=$(call GET "/v1/flex-requests/$answered" | field 'd["answer"]["no_offer_reason"] or ""')
if [ -n "$no_offer" ]; then
  echo "== heatflex -> D-Prognosis, and no FlexOffer: $no_offer"
  peer '{"cmd": "stop"}' >/dev/null || true
  exit 0
fi
offer=$(wait_for FlexOffer "{\"FlexRequestMessageID\": \"$request_id\"}" | field 'json.dumps(d["message"])')
echo "== heatflex -> D-Prognosis and FlexOffer; options:"
echo "$offer" | show offer
order=$(peer "{\"cmd\": \"flex_order\", \"offer\": $offer, \"option\": 0}")
order_id=$(echo "$order" | field 'd["message_id"]')
result=$(wait_for FlexOrderResponse "{\"FlexOrderMessageID\": \"$order_id\"}" | field 'd["message"]["attrs"]["Result"]')
echo "== DSO -> FlexOrder of option 1; heatflex -> FlexOrderResponse: $result"
offer_id=$(call GET "/v1/uftp/messages?conversation_id=$conversation" | field '[m["record_id"] for m in d if m["message_type"] == "FlexOffer"][0]')
echo "== the same offer through the JSON API (GET /v1/flex-offers/$offer_id):"
call GET "/v1/flex-offers/$offer_id" | show tradeoffs
echo "== the message log (GET /v1/uftp/messages):"
call GET /v1/uftp/messages | show log
peer '{"cmd": "stop"}' >/dev/null || true
exec 3>&- 4<&-
