#!/usr/bin/env bash
# The server pool across processes and vendors: two `hilumi serve` processes
# (synthetic backend) and 8 simulated stations in one driver process
# (pool_driver.cc), for each vendor combination below.
#   failover: one server is killed with SIGKILL 2.5 s after both serve, in a
#     6 s run. Passes
#     when the driver says every request was answered OK within its budget
#     in at most 2 attempts, by the version it asked for, with its own
#     samples; some request did fail over (the kill hit traffic); the
#     driver's directory declared exactly one server lost; and no request
#     took 1500 ms or more. The budget is 3000 ms, so a first attempt times
#     out only after 1800 ms (60%): a request caught by the kill that is
#     answered in under 1500 ms was moved because the dead server was
#     noticed (issue: within 1 s), not because its attempt timed out.
#   hotswap: policy version v2 is announced 2 s into the run; the servers
#     load it (200 ms) next to v1 and the stations switch. Passes when no
#     request failed, every reply names the version it asked for, and both
#     versions answered.
# Usage: run_pool.sh HILUMI DRIVER MODE BASE_DOMAIN   (uses BASE_DOMAIN..+3)
set -u
hilumi=$1
driver=$2
mode=$3
base=$4
work=$(mktemp -d /tmp/hilumi-pool.XXXXXX)
trap 'kill -9 $(jobs -p) 2>/dev/null; rm -rf "$work"' EXIT

# failover: a 150 ms model call keeps several requests in flight on each
# server at any moment, so the kill always hits some.
latency=5
[ "$mode" = failover ] && latency=150
cat > "$work/server.yaml" <<YAML
server: {heartbeat_ms: 100, max_batch: 8, batch_wait_ms: 2}
backend: {latency_ms: $latency, per_request_ms: 1, load_ms: 200}
YAML

fail() {
  echo "FAIL: $*"
  for f in "$work"/*.log; do [ -f "$f" ] && { echo "== $f"; tail -n 15 "$f"; }; done
  exit 1
}

run_combo() {
  local s1=$1 s2=$2 stations=$3 domain=$4 tag="$1+$2<-$3"
  echo "== $mode: servers $s1, $s2; stations on $stations; domain $domain"
  "$hilumi" serve --backend synthetic --server-id a --dds "$s1" --domain "$domain" \
    --config "$work/server.yaml" --policy-version v1 --http-port -1 > "$work/a.log" 2>&1 &
  local a=$!
  "$hilumi" serve --backend synthetic --server-id b --dds "$s2" --domain "$domain" \
    --config "$work/server.yaml" --policy-version v1 --http-port -1 > "$work/b.log" 2>&1 &
  local b=$!
  local extra=(--budget-ms 3000)
  [ "$mode" = hotswap ] && extra=(--budget-ms 1500 --announce v2 --announce-at 2)
  "$driver" --dds "$stations" --domain "$domain" --stations 8 --seconds 6 --rate-hz 10 \
    "${extra[@]}" > "$work/driver.log" 2>&1 &
  local d=$!
  if [ "$mode" = failover ]; then
    # 2 s of traffic once both servers are up (the driver waits for them).
    for _ in $(seq 1 200); do grep -q "serving a" "$work/a.log" && grep -q "serving b" "$work/b.log" && break; sleep 0.05; done
    sleep 2.5
    kill -9 $a
    wait $a 2>/dev/null
    echo "killed server a (SIGKILL)"
  fi
  wait $d
  local rc=$?
  cat "$work/driver.log"
  kill -TERM $a $b 2>/dev/null
  wait $a $b 2>/dev/null
  [ $rc -eq 0 ] || fail "$tag: the driver reported failures (exit $rc)"
  if [ "$mode" = failover ]; then
    grep -q "^server b " "$work/driver.log" || fail "$tag: server b answered nothing"
    local moved
    moved=$(grep -o 'failed_over=[0-9]*' "$work/driver.log" | cut -d= -f2)
    [ "${moved:-0}" -ge 1 ] || fail "$tag: no request failed over; the kill proved nothing"
    grep -q "lost_servers=1$" "$work/driver.log" || fail "$tag: the killed server was not declared lost"
    local worst
    worst=$(sed -n 's/^latency_ms .* max=\([0-9]*\)\..*/\1/p' "$work/driver.log")
    [ -n "$worst" ] && [ "$worst" -lt 1500 ] ||
      fail "$tag: worst round trip ${worst:-?} ms: a request waited for a timeout, not for the loss"
  else
    grep -q "^version v1 " "$work/driver.log" || fail "$tag: no reply from v1"
    grep -q "^version v2 " "$work/driver.log" || fail "$tag: no reply from v2"
  fi
  echo "$tag: ok"
}

run_combo fastdds fastdds fastdds "$base"
run_combo cyclonedds cyclonedds cyclonedds $((base + 1))
run_combo fastdds cyclonedds cyclonedds $((base + 2))
run_combo cyclonedds fastdds fastdds $((base + 3))
echo "PASS"
