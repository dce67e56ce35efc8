#!/usr/bin/env bash
# `hilumi coordinator` and `hilumi admin` as a user runs them (DDS domain 129):
# a coordinator from a config with two sites (one with a collection window)
# and their stations; admin commands with a wrong token refused, a round
# planned, started, paused with a cause, shown by `round status` (text and
# --json) and `round list`; sites and stations listed; an inference server
# in `server list`; `round status --watch` into a pipe ending by itself when
# the round is aborted; a coordinator
# restarted on the same ledger keeps the round and raises the epoch; /healthz
# and /metrics (checked by promtool); and
# refusals: a config typo with its line, a missing --db, an unknown round.
# Usage: check_coordinator.sh HILUMI WORKDIR
set -u
bin=$1
work=$2
rm -rf "$work" && mkdir -p "$work"
failed=0
fail() {
  echo "FAIL: $*"
  failed=1
  [ "${KEEP_GOING:-0}" = 1 ] || { [ -f "$work/coord.log" ] && cat "$work/coord.log"; exit 1; }
}
trap 'kill -9 $(jobs -p) 2>/dev/null' EXIT
d=(--domain 129)

echo "correct-horse-battery" > "$work/token"
cat > "$work/coordinator.yaml" <<YAML
coordinator:
  tick_ms: 100
  admin_token_file: $work/token
sites:
  - {name: zurich, utc_offset_min: 60}
  - {name: tokyo, utc_offset_min: 540, window: "08:00-18:00"}
stations:
  - {id: zurich/st1, site: zurich}
  - {id: tokyo/st1, site: tokyo}
YAML
start() {
  "$bin" coordinator --config "$work/coordinator.yaml" --db "$work/ledger.db" --data "$work/data" \
    --http-port 0 "${d[@]}" > "$work/coord.log" 2>&1 &
  coord=$!
  for _ in $(seq 1 100); do grep -q '^coordinator ' "$work/coord.log" && break; sleep 0.05; done
  grep -q '^coordinator coordinator epoch=' "$work/coord.log" || fail "the coordinator did not start"
}
start
grep -q 'sites=2 stations=2' "$work/coord.log" || fail "config sites/stations: $(head -1 "$work/coord.log")"
url=$(sed -n 's|^coordinator .* http=\(http://[^ ]*\)$|\1|p' "$work/coord.log" | head -1)
[ -n "$url" ] || fail "the coordinator printed no HTTP address: $(head -1 "$work/coord.log")"
[ "$(curl -s -o /dev/null -w '%{http_code}' "$url/healthz")" = 200 ] || fail "/healthz is not 200"
curl -s "$url/metrics" > "$work/metrics.txt" || fail "/metrics did not answer"
promtool check metrics < "$work/metrics.txt" > "$work/promtool.txt" 2>&1 ||
  fail "promtool check metrics: $(cat "$work/promtool.txt")"
grep -q '^hilumi_coordinator_epoch 1$' "$work/metrics.txt" || fail "no epoch in /metrics"
export HILUMI_ADMIN_TOKEN=correct-horse-battery

HILUMI_ADMIN_TOKEN=wrong "$bin" admin "${d[@]}" round list > /dev/null 2> "$work/err.txt"
[ $? -eq 2 ] && grep -q "wrong or missing admin token" "$work/err.txt" ||
  fail "a wrong token: $(cat "$work/err.txt")"

"$bin" admin "${d[@]}" --as alice round plan --task stack --budget 10 --sites zurich,tokyo \
  --order parallel --rebalance-after-ms 600000 > "$work/plan.txt" || fail "round plan exited $?"
grep -q '^planned round 1$' "$work/plan.txt" || fail "round plan said: $(cat "$work/plan.txt")"
"$bin" admin "${d[@]}" round start 1 | grep -q '^round 1 is collecting$' || fail "round start"
"$bin" admin "${d[@]}" --as bob round pause 1 --cause "camera swap" | grep -q 'is paused$' ||
  fail "round pause"
"$bin" admin "${d[@]}" round status 1 > "$work/status.txt" || fail "round status exited $?"
grep -q 'collecting -> paused  by admin:bob: camera swap' "$work/status.txt" ||
  fail "round status text: $(cat "$work/status.txt")"
"$bin" admin "${d[@]}" --json round status 1 > "$work/status.json" || fail "round status --json"
/usr/bin/python3 - "$work/status.json" <<'PY' || fail "round status --json: $(cat "$work/status.json")"
import json, sys
d = json.load(open(sys.argv[1]))
assert d["round"] == 1 and d["phase"] == "paused" and d["budget_frames"] == 10, d
assert d["rebalance_after_ms"] == 600000 and d["rebalances"] == [], d
shares = {s["site"]: s["advantage"]["share"] for s in d["progress"]}
assert shares == {"tokyo": 5, "zurich": 5}, shares
assert [t["to"] for t in d["transitions"]] == ["planned", "collecting", "paused"], d["transitions"]
assert d["transitions"][1]["actor"] == "admin:admin" and d["transitions"][2]["actor"] == "admin:bob"
PY
"$bin" admin "${d[@]}" round list | grep -q '^1 *paused *stack *10' || fail "round list"
"$bin" admin "${d[@]}" site list > "$work/sites.txt"
grep -q '^tokyo  *540  *08:00-18:00$' "$work/sites.txt" || fail "site list: $(cat "$work/sites.txt")"
"$bin" admin "${d[@]}" station list > "$work/stations.txt"
grep -q '^zurich/st1  *zurich  *yes  *no  *never heard' "$work/stations.txt" ||
  fail "station list: $(cat "$work/stations.txt")"
# An inference server on the same domain is listed once its status is heard.
"$bin" serve --backend synthetic --server-id check-gpu --policy-version v1 "${d[@]}" \
  > "$work/serve.log" 2>&1 &
serve=$!
for _ in $(seq 1 100); do
  "$bin" admin "${d[@]}" server list > "$work/servers.txt" 2>&1
  grep -q '^check-gpu  *yes  *serving  *0/64 .* v1 /$' "$work/servers.txt" && break
  sleep 0.1
done
grep -q '^check-gpu  *yes  *serving' "$work/servers.txt" ||
  fail "server list: $(cat "$work/servers.txt")"
kill -TERM $serve
wait $serve
"$bin" admin "${d[@]}" trigger list | grep -q '^no trigger heard$' || fail "trigger list"
# round status --watch on a terminal (tmux, as an admin sees it): redrawn in place, so after
# several refreshes the screen holds one table, not a scroll of them.
sock="$work/tmux.sock"
tmux -S "$sock" new-session -d -x 110 -y 24 \
  "HILUMI_ADMIN_TOKEN=$HILUMI_ADMIN_TOKEN '$bin' admin --domain 129 round status 1 --watch --interval-ms 200 2> '$work/tty_err.txt'; sleep 30" ||
  fail "tmux would not start"
sleep 2
tmux -S "$sock" capture-pane -p > "$work/screen.txt"
sleep 1.2
tmux -S "$sock" capture-pane -p > "$work/screen2.txt"
tmux -S "$sock" kill-server
# Still refreshing: the time on the round line moved on.
[ "$(head -1 "$work/screen.txt")" != "$(head -1 "$work/screen2.txt")" ] ||
  fail "round status --watch on a terminal did not refresh: $(cat "$work/screen2.txt")"
[ "$(grep -c '^site  *stream  *share' "$work/screen.txt")" -eq 1 ] &&
  grep -q '^round 1  stack  paused  B=10  D^A 0/10  D^P 0/10  [0-9:]* UTC$' "$work/screen.txt" &&
  [ "$(grep -c '^[a-z]*  *\(advantage\|policy\)  ' "$work/screen.txt")" -eq 4 ] ||
  fail "round status --watch on a terminal: $(cat "$work/screen.txt" "$work/tty_err.txt")"
# round status --watch into a pipe: a block per refresh, until the round ends by itself.
timeout 20 "$bin" admin "${d[@]}" round status 1 --watch --interval-ms 200 > "$work/watch.txt" &
watch=$!
sleep 1.5
"$bin" admin "${d[@]}" round resume 1 > /dev/null || fail "round resume"
"$bin" admin "${d[@]}" round abort 1 --cause "watch check" > /dev/null || fail "round abort"
wait $watch
rc=$?
[ $rc -eq 0 ] || fail "round status --watch did not end by itself when the round was aborted (exit $rc)"
[ "$(grep -c '^site  *stream  *share  *leased  *recorded  *uploaded  *ms/frame  *trig/min  *online$' "$work/watch.txt")" -ge 3 ] ||
  fail "round status --watch printed fewer than 3 refreshes: $(cat "$work/watch.txt")"
grep -q '^round 1  stack  paused  B=10' "$work/watch.txt" && grep -q '^round 1  stack  aborted  B=10' "$work/watch.txt" &&
  grep -q '^zurich  *policy  *5  *0  *0  *0  *-  *0  *0$' "$work/watch.txt" ||
  fail "round status --watch: $(cat "$work/watch.txt")"
"$bin" admin "${d[@]}" --coordinator nobody --timeout-ms 300 round status 1 --watch \
  --give-up-ms 1000 > /dev/null 2> "$work/err.txt"
[ $? -eq 1 ] && grep -q "has not answered for [0-9]* ms; giving up" "$work/err.txt" ||
  fail "round status --watch with no coordinator: $(cat "$work/err.txt")"
"$bin" admin "${d[@]}" round list --json | grep -q '"rounds":\[' ||
  fail "--json after the subcommand"
"$bin" admin "${d[@]}" round status 9 --watch > /dev/null 2> "$work/err.txt"
[ $? -eq 2 ] && grep -q "there is no round 9" "$work/err.txt" ||
  fail "round status --watch of an unknown round: $(cat "$work/err.txt")"
"$bin" admin "${d[@]}" round start 9 > /dev/null 2> "$work/err.txt"
[ $? -eq 2 ] && grep -q "there is no round 9" "$work/err.txt" ||
  fail "an unknown round: $(cat "$work/err.txt")"

kill -TERM $coord
wait $coord
[ $? -eq 0 ] || fail "the coordinator did not exit 0 on SIGTERM"
grep -q '^coordinator coordinator epoch=1 ' "$work/coord.log" || fail "first epoch is not 1"
start
grep -q '^coordinator coordinator epoch=2 ' "$work/coord.log" ||
  fail "the restarted coordinator did not raise the epoch: $(head -1 "$work/coord.log")"
"$bin" admin "${d[@]}" --json round status 1 | grep -q '"phase":"aborted"' ||
  fail "the restarted coordinator lost the round"
timeout 20 "$bin" coordinator --config "$work/coordinator.yaml" --db "$work/ledger.db" \
  --data "$work/data" "${d[@]}" > /dev/null 2> "$work/err.txt"
rc=$?
[ $rc -ne 0 ] && [ $rc -ne 124 ] && grep -q "ledger.db is in use: .* is locked by process $coord" "$work/err.txt" ||
  fail "a second coordinator on the same ledger (exit $rc): $(cat "$work/err.txt")"
kill -TERM $coord
wait $coord

printf 'coordinator:\n  tick_ms: 100\n  tik: 3\n' > "$work/typo.yaml"
"$bin" coordinator --config "$work/typo.yaml" --db "$work/x.db" --data "$work/x" "${d[@]}" \
  > /dev/null 2> "$work/err.txt"
[ $? -eq 2 ] && grep -q "unknown key 'tik' at line 3" "$work/err.txt" ||
  fail "a config typo: $(cat "$work/err.txt")"
"$bin" coordinator --data "$work/x" "${d[@]}" > /dev/null 2> "$work/err.txt"
[ $? -eq 2 ] && grep -q -- "--db is required" "$work/err.txt" ||
  fail "a missing --db: $(cat "$work/err.txt")"
[ $failed -eq 0 ] && echo "PASS"
exit $failed
