# Shared by the scripts that start their own heatflex. Needs $bin and $workdir; sets BASE_URL,
# server_pid and TOKEN (the admin token the first start writes next to the fresh database).
# Environment assignments before `start_server` reach the server.
start_server() {
  local port
  port=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1]); s.close()')
  BASE_URL="http://127.0.0.1:$port"
  "$bin" serve --bind "127.0.0.1:$port" --db "$workdir/heatflex.db" >"$workdir/server.log" 2>&1 &
  server_pid=$!
  for _ in $(seq 1 100); do
    if curl -fsS "$BASE_URL/health" >/dev/null 2>&1; then
      TOKEN=$(cat "$workdir/heatflex.admin-token")
      return 0
    fi
    if ! kill -0 "$server_pid" 2>/dev/null; then cat "$workdir/server.log" >&2; exit 1; fi
    sleep 0.1
  done
}

call() { # method path [body] -> body on stdout; fails on a non-2xx answer
  local status
  status=$(curl -sS -o "$workdir/body" -w '%{http_code}' -X "$1" "$BASE_URL$2" \
    -H "authorization: Bearer $TOKEN" -H 'content-type: application/json' ${3:+--data "$3"})
  if [ "${status:0:1}" != 2 ]; then
    echo "$1 $2 -> HTTP $status: $(cat "$workdir/body")" >&2
    exit 1
  fi
  cat "$workdir/body"
}
