#!/usr/bin/env bash
# The aggregator's walk-through with curl against a running heatflex (default
# http://127.0.0.1:8080): register three houses on one congestion point, get each one's
# D-prognosis, answer a DSO FlexRequest for the congestion point (17:00-21:00, 0.5 to 9 kW less,
# up to the three houses' worth; the houses answer together; after 21:00 the three may draw only
# 1.5 kW above their D-prognosis, as on a congested feeder), print the offer's options with their
# trade-offs, the ISPs each changes besides the requested ones and the heat it leaves borrowed,
# and order the cheapest one. The day is tomorrow in Stockholm unless PERIOD (YYYY-MM-DD) says
# otherwise.
# The API token is HEATFLEX_TOKEN, else the one the server's first start wrote next to its
# database (heatflex.admin-token in the project folder for ./scripts/run.sh; HEATFLEX_DB moves it).
#   BASE_URL=http://127.0.0.1:8080 [PERIOD=2027-01-15] scripts/flex-demo.sh
set -euo pipefail
BASE_URL="${1:-${BASE_URL:-http://127.0.0.1:8080}}"
db="${HEATFLEX_DB:-$(dirname "$0")/../heatflex.db}"
TOKEN="${HEATFLEX_TOKEN:-$(cat "${db%.*}.admin-token")}"
PERIOD="${PERIOD:-$(TZ=Europe/Stockholm date -d tomorrow +%F)}"
json() { python3 -c "import json,sys; d=json.load(sys.stdin); print(eval(sys.argv[1], {'d': d}))" "$1"; }
call() { # method path [body]: prints the body, fails on a non-2xx answer
  local out status
  out=$(mktemp)
  status=$(curl -sS -o "$out" -w '%{http_code}' -X "$1" "$BASE_URL$2" -H "authorization: Bearer $TOKEN" -H 'content-type: application/json' ${3:+--data "$3"})
  if [ "${status:0:1}" != 2 ]; then
    echo "$1 $2 -> HTTP $status: $(cat "$out")" >&2
    rm -f "$out"
    exit 1
  fi
  cat "$out"
  rm -f "$out"
}
uuid() { python3 -c 'import uuid; print(uuid.uuid4())'; }

echo "== heatflex at $BASE_URL: $(call GET /health)"
for tank in 0.5 0.75 1.0; do
  building=$(call POST /v1/buildings "{\"name\": \"Demo house ($tank m3 tank)\", \"congestion_point\": \"ean.871685900012636543\", \"parameters\": {\"tank_volume_m3\": $tank}}")
  bid=$(echo "$building" | json 'd["id"]')
  prognosis=$(call POST "/v1/buildings/$bid/d-prognoses" "{\"period\": \"$PERIOD\", \"isp_duration\": \"PT15M\"}")
  echo "== building $bid ($tank m3 tank): D-prognosis by $(echo "$prognosis" | json 'd["policy"]'), $(echo "$prognosis" | json 'round(sum(i["power"] for i in d["isps"]) / 4000, 1)') kWh over $PERIOD"
done
expires=$(python3 -c 'import datetime as t, sys; p = t.date.fromisoformat(sys.argv[1]); print(max(t.datetime.now(t.timezone.utc) + t.timedelta(hours=2), t.datetime(p.year, p.month, p.day, tzinfo=t.timezone.utc)).isoformat())' "$PERIOD")
request=$(cat <<JSON
{"message_id": "$(uuid)", "conversation_id": "$(uuid)", "period": "$PERIOD", "isp_duration": "PT15M",
 "time_zone": "Europe/Stockholm", "congestion_point": "ean.871685900012636543", "revision": 1,
 "expiration_date_time": "$expires",
 "isps": [{"disposition": "Available", "min_power": -10000, "max_power": 10000, "start": 1, "duration": 68},
          {"disposition": "Requested", "min_power": -9000, "max_power": -500, "start": 69, "duration": 16},
          {"disposition": "Available", "min_power": -10000, "max_power": 1500, "start": 85, "duration": 12}]}
JSON
)
answer=$(call POST /v1/flex-requests "$request")
echo "== FlexRequest for the congestion point, 17:00-21:00, 0.5-9 kW less, at most 1.5 kW more after 21:00: $(echo "$answer" | json 'd["response"]["result"]')"
if [ "$(echo "$answer" | json 'd["offer"] is None')" = True ]; then
  echo "== no offer: $(echo "$answer" | json 'd["no_offer_reason"]')"
  exit 0
fi
echo "$answer" | python3 <(cat <<'PY'
import json, sys
o = json.load(sys.stdin)["offer"]
print(f"offer {o['id']} from {len(o['buildings'])} houses, valid until {o['expiration_date_time']}")
cols = ["option", "policy", "band share", "price SEK", "delivered", "window W", "window kWh",
        "D-progn. kWh", "guard acts", "dT indoor K", "discomfort K.h", "dE horizon kWh",
        "dCost SEK", "dCO2 kg"]
print(" | ".join(f"{c:>14}" for c in cols))
for opt in o["options"]:
    t = opt["tradeoffs"]
    window = [i["power"] for i in opt["isps"] if 69 <= i["start"] <= 84]
    mean = sum(window) / len(window)
    level = "no guard" if opt["band_share"] is None else f"{opt['band_share']:.2f}"
    if opt["preheat_hours"]:
        level += f", {opt['preheat_hours']:g} h pre"
    row = [opt["option_reference"], opt["policy"], level, f"{opt['price']:.4f}",
           f"{t['delivered_isps']}/{t['requested_isps']}", f"{mean:.0f}",
           f"{t['window_energy_kwh']:.2f}", f"{t['prognosis_window_energy_kwh']:.2f}",
           f"{t['guard_interventions']}", f"{t['delta_mean_indoor_k']:+.3f}",
           f"{t['delta_discomfort_kh']:+.2f}", f"{t['delta_energy_horizon_kwh']:+.2f}",
           f"{t['delta_cost_sek']:+.2f}", f"{t['delta_co2_kg']:+.3f}"]
    print(" | ".join(f"{c:>14}" for c in row))
print("what each option changes besides the requested ISPs (deviation from the D-prognosis, W):")
for opt in o["options"]:
    t, e = opt["tradeoffs"], opt["tradeoffs"]["end_state"]
    requested = set(range(69, 85))
    others = [i for i in opt["isps"] if i["start"] not in requested]
    before = [i for i in others if i["start"] < 69]
    after = [i for i in others if i["start"] > 84]
    peak = max((i["power"] for i in after), default=0)
    line = (f"  {opt['option_reference']}: {len(before)} ISPs before the window, {len(after)} after it"
            f" (peak {peak:+d} W, bounds kept by {opt['shaping']}")
    line += f" in {len(opt['shaped_isps'])} ISPs)" if opt["shaping"] == "capped" else ")"
    if opt["after_period"]:
        a = opt["after_period"]
        line += f"; after midnight {a['energy_kwh']:+.2f} kWh, peak {a['peak_w']:+d} W, until {a['ends_at'][11:16]}"
    # The stored heat against the run without requests: negative is heat the house still owes.
    d = e["delta_stored_heat_kwh"]
    state = "back" if e["settled"] else ("still owed" if d < 0 else "left over")
    line += (f"; horizon {t['horizon_hours']:.1f} h, heat {state} ({d:+.2f} kWh averaged,"
             f" {e['valued_heat_kwh']:+.2f} kWh at the end), valued {e['restore_cost_sek']:+.2f} SEK")
    print(line)
PY
)
oid=$(echo "$answer" | json 'd["offer"]["id"]')
page=$(call POST /v1/links "{\"path\": \"/v1/flex-offers/$oid\", \"expires_in_seconds\": 3600}")
echo "== the offer's page (options side by side, its picture), for an hour: $BASE_URL$(echo "$page" | json 'd["url"]')"
cheapest=$(echo "$answer" | json 'min(d["offer"]["options"], key=lambda o: o["price"])["option_reference"]')
order=$(call POST /v1/flex-orders "{\"flex_offer_id\": \"$oid\", \"option_reference\": \"$cheapest\", \"order_reference\": \"demo-$(uuid)\"}")
echo "== ordered $cheapest: order $(echo "$order" | json 'd["id"]') at $(echo "$order" | json 'd["price"]') SEK"
