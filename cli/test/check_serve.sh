#!/usr/bin/env bash
# `hilumi serve` and `hilumi query` as a user runs them (DDS domain 128):
# a synthetic server from a config file without a backend section, its
# /healthz and /metrics (checked by promtool, Prometheus's own linter),
# `query policy` and `query advantage` against it with --json, SIGTERM
# draining; a second server under the same id (on either vendor) refused
# while the first serves, and accepted once the first drains; and refusals: unknown config
# key, unknown backend, missing model file, o_{t-K} before the episode start.
# Usage: check_serve.sh HILUMI WORKDIR
set -u
bin=$1
work=$2
rm -rf "$work" && mkdir -p "$work"
failed=0
fail() {
  echo "FAIL: $*"
  failed=1
  [ "${KEEP_GOING:-0}" = 1 ] || { [ -f "$work/serve.log" ] && cat "$work/serve.log"; exit 1; }
}
trap 'kill -9 $(jobs -p) 2>/dev/null' EXIT

printf 'server:\n  heartbeat_ms: 100\n' > "$work/server.yaml"
"$bin" serve --backend synthetic --server-id check-1 --domain 128 --config "$work/server.yaml" \
  --policy-version v1 --advantage-version a1 --http-port 0 > "$work/serve.log" 2>&1 &
server=$!
for _ in $(seq 1 100); do grep -q '^serving' "$work/serve.log" && break; sleep 0.05; done
grep -q '^serving check-1 backend=synthetic' "$work/serve.log" || fail "serve did not start"
url=$(grep -o 'http://[^ ]*/metrics' "$work/serve.log" | sed 's|/metrics$||')
[ -n "$url" ] || fail "serve printed no metrics URL"

[ "$(curl -s -o /dev/null -w '%{http_code}' "$url/healthz")" = 200 ] || fail "/healthz is not 200"
curl -s "$url/metrics" > "$work/metrics.txt" || fail "/metrics did not answer"
promtool check metrics < "$work/metrics.txt" > "$work/promtool.txt" 2>&1 ||
  fail "promtool check metrics: $(cat "$work/promtool.txt")"

"$bin" sim demos --count 1 --out "$work/D0" --seed 3 > /dev/null 2>&1 || fail "sim demos failed"
episode=$(ls "$work"/D0/episode_*.hdf5 | head -n 1)
"$bin" query policy --episode "$episode" --frame 60 --domain 128 --json > "$work/policy.json" ||
  fail "query policy exited $?"
/usr/bin/python3 - "$work/policy.json" <<'PY' || fail "query policy output: $(cat "$work/policy.json")"
import json, sys
d = json.load(open(sys.argv[1]))
assert d["model_version"] == "v1" and d["server"] == "check-1", d
assert len(d["samples"]) == 10 and all(len(c) == 20 and len(c[0]) == 8 for c in d["samples"])
assert d["frame"] == 60 and d["attempts"] == 1 and d["timings_ms"]["total"] > 0
PY
"$bin" query advantage --episode "$episode" --frame 60 --domain 128 --json > "$work/adv.json" ||
  fail "query advantage exited $?"
grep -q '"advantage":0.5' "$work/adv.json" || fail "query advantage: $(cat "$work/adv.json")"
"$bin" query advantage --episode "$episode" --frame 10 --domain 128 > /dev/null 2> "$work/err.txt"
[ $? -eq 2 ] && grep -q 'o_{t-K} does not exist' "$work/err.txt" ||
  fail "query advantage before frame K: $(cat "$work/err.txt")"

# A second server under the same id is refused, and leaves the first alone.
"$bin" serve --backend synthetic --server-id check-1 --domain 128 --policy-version v1 \
  > /dev/null 2> "$work/err.txt"
[ $? -eq 2 ] && grep -q "server id 'check-1' is in use by a server that is serving" "$work/err.txt" ||
  fail "a duplicate server id: $(cat "$work/err.txt")"
# The same across vendors (a Cyclone DDS newcomer discovers a Fast DDS server slowest).
"$bin" serve --backend synthetic --server-id check-1 --domain 128 --dds cyclonedds \
  --policy-version v1 > /dev/null 2> "$work/err.txt"
[ $? -eq 2 ] && grep -q "server id 'check-1' is in use by a server that is serving" "$work/err.txt" ||
  fail "a duplicate server id on the other vendor: $(cat "$work/err.txt")"
"$bin" query policy --episode "$episode" --frame 61 --domain 128 --server check-1 > /dev/null ||
  fail "the first server stopped answering after a duplicate was refused"

kill -TERM $server
# A server started under the id of one that is draining waits for it.
"$bin" serve --backend synthetic --server-id check-1 --domain 128 --policy-version v1 \
  --http-port -1 > "$work/serve2.log" 2>&1 &
second=$!
wait $server
rc=$?
[ $rc -eq 0 ] || fail "serve exited $rc on SIGTERM"
grep -q '^stopped check-1 answered=3' "$work/serve.log" || fail "serve did not report its drain"
for _ in $(seq 1 300); do grep -q '^serving' "$work/serve2.log" && break; sleep 0.05; done
grep -q '^serving check-1' "$work/serve2.log" ||
  fail "a server under a draining server's id did not start: $(cat "$work/serve2.log")"
"$bin" query policy --episode "$episode" --frame 62 --domain 128 --server check-1 > /dev/null ||
  fail "the restarted server did not answer"
kill -TERM $second
wait $second

printf 'server:\n  capacty: 4\n' > "$work/typo.yaml"
"$bin" serve --backend synthetic --server-id x --domain 128 --config "$work/typo.yaml" \
  > /dev/null 2> "$work/err.txt"
[ $? -eq 2 ] && grep -q "unknown key 'capacty' at line 2" "$work/err.txt" ||
  fail "a config typo: $(cat "$work/err.txt")"
"$bin" serve --backend bogus --server-id x --domain 128 > /dev/null 2> "$work/err.txt"
[ $? -eq 2 ] || fail "an unknown backend was accepted"
"$bin" serve --backend reference --server-id x --domain 128 --policy-model "$work/none.hlm" \
  > /dev/null 2> "$work/err.txt"
[ $? -eq 2 ] && grep -q "none.hlm" "$work/err.txt" ||
  fail "a missing model file: $(cat "$work/err.txt")"
[ $failed -eq 0 ] && echo "PASS"
exit $failed
