#!/usr/bin/env bash
# The inference pool benchmark of docs/performance.md, on loopback only, from
# one run, for each vendor (servers and client on the same vendor):
#   1. round trip of one policy request (two 20 KB images, N = 10 chunks of
#      T = 20 back) through hilumi's pool (PoolClient -> `hilumi serve
#      --backend synthetic`, zero model latency) against the raw DDS
#      ping-pong of the same payload (the transport benchmark's raw programs,
#      built from idl/ alone); goal p50 <= 2x raw.
#   2. time to obtain N = 10 samples for one observation: hilumi (one request,
#      the backend makes the N samples in one call of MODEL_MS) against an
#      openpi-style websocket + msgpack server that returns one sample per
#      call and takes MODEL_MS per call (tests/interop/openpi_standin.py
#      --serial, as openpi's server runs one inference at a time), asked the
#      way openpi's client asks: one connection, one call after another
#      (hilumi's openpi backend with connections = 1). Goal <= 0.5x.
# Each hilumi cell and its baseline run back to back in the same script, so
# the ratio is what counts on a shared machine.
#
# Usage: tests/bench/run_pool_bench.sh [BUILD_DIR]   (default: build)
# Environment: COUNT (timed round trips per cell, 1000), NCOUNT (timed
#   N-sample runs per cell, 100), MODEL_MS (model time per call, 20),
#   REPEAT (interleaved runs of the round-trip cells, 3; medians shown),
#   DOMAIN0 (first DDS domain, 220; uses DOMAIN0..DOMAIN0+5).
set -u
build=${1:-build}
COUNT=${COUNT:-1000}
NCOUNT=${NCOUNT:-100}
MODEL_MS=${MODEL_MS:-20}
REPEAT=${REPEAT:-3}
DOMAIN0=${DOMAIN0:-220}
bin=$build/tests/bench
hilumi=$build/hilumi
standin=$(cd "$(dirname "$0")/../interop" && pwd)/openpi_standin.py
for p in $bin/hilumi_pool_bench $bin/hilumi_raw_fastdds_bench $bin/hilumi_raw_cyclone_bench $hilumi; do
  [ -x "$p" ] || { echo "missing $p (build with HILUMI_BUILD_BENCHMARKS=ON)" >&2; exit 2; }
done
work=$(mktemp -d /tmp/hilumi-poolbench.XXXXXX)
trap 'kill $(jobs -p) 2>/dev/null; wait 2>/dev/null; rm -rf "$work"' EXIT
results=$work/results.csv
domain=$DOMAIN0

serve() {  # serve DDS DOMAIN LATENCY_MS -> pid in $server
  printf 'server: {heartbeat_ms: 200, max_batch: 8, batch_wait_ms: 0}\nbackend: {latency_ms: %s}\n' \
    "$3" > "$work/server.yaml"
  "$hilumi" serve --backend synthetic --server-id bench --dds "$1" --domain "$2" \
    --config "$work/server.yaml" --policy-version r3 --http-port -1 > "$work/serve.log" 2>&1 &
  server=$!
}
stop() { kill -TERM "$1" 2>/dev/null; wait "$1" 2>/dev/null; }

for dds in fastdds cyclonedds; do
  raw=$bin/hilumi_raw_fastdds_bench
  [ $dds = cyclonedds ] && raw=$bin/hilumi_raw_cyclone_bench
  # The round-trip cells, raw then hilumi, REPEAT times interleaved: the
  # table shows the median of the runs' p50s and of their p99s.
  for rep in $(seq 1 "$REPEAT"); do
    echo "== $dds ($rep/$REPEAT): raw DDS ping-pong, jpeg20k payload, $COUNT round trips" >&2
    $raw --role replier --domain $domain --payload jpeg20k --lifetime 300 2>> "$work/raw.log" &
    rp=$!
    line=$($raw --role requester --domain $domain --payload jpeg20k --rate max --count "$COUNT" \
      2>> "$work/raw.log" | grep '^rtt,')
    stop $rp
    p50=$(echo "$line" | cut -d, -f12); p99=$(echo "$line" | cut -d, -f14)
    echo "raw,$dds,10,$p50,$p99" >> "$results"

    echo "== $dds ($rep/$REPEAT): hilumi pool, synthetic backend with 0 ms model time" >&2
    serve $dds $((domain + 1)) 0
    out=$($bin/hilumi_pool_bench pool --dds $dds --domain $((domain + 1)) --n 10 --count "$COUNT")
    stop $server
    line=$(echo "$out" | grep '^pool_rtt,pool,')
    echo "pool0,$dds,10,$(echo "$line" | cut -d, -f6),$(echo "$line" | cut -d, -f8)" >> "$results"
    for part in server_queue server_model; do
      line=$(echo "$out" | grep "^pool_rtt,$part,")
      echo "$part,$dds,10,$(echo "$line" | cut -d, -f6),$(echo "$line" | cut -d, -f8)" >> "$results"
    done
  done
  domain=$((domain + 2))

  echo "== $dds: hilumi pool, N = 10 in one model call of $MODEL_MS ms" >&2
  serve $dds $domain "$MODEL_MS"
  line=$($bin/hilumi_pool_bench pool --dds $dds --domain $domain --n 10 --count "$NCOUNT" |
    grep '^pool_rtt,pool,')
  stop $server
  echo "poolN,$dds,10,$(echo "$line" | cut -d, -f6),$(echo "$line" | cut -d, -f8)" >> "$results"
  domain=$((domain + 1))
done

echo "== openpi-style server, one sample per call of $MODEL_MS ms, serial" >&2
/usr/bin/python3 "$standin" --port 0 --delay-ms "$MODEL_MS" --serial --action-horizon 50 \
  > "$work/standin.out" 2> "$work/standin.log" &
sp=$!
for _ in $(seq 1 100); do grep -q '^listening' "$work/standin.out" && break; sleep 0.05; done
port=$(sed -n 's/^listening \([0-9]*\).*/\1/p' "$work/standin.out")
[ -n "$port" ] || { echo "the stand-in did not start" >&2; cat "$work/standin.log" >&2; exit 1; }
line=$($bin/hilumi_pool_bench openpi --url "ws://127.0.0.1:$port" --connections 1 --n 10 \
  --count "$NCOUNT" --warmup 5 | grep '^pool_rtt,')
echo "openpi1,websocket,10,$(echo "$line" | cut -d, -f6),$(echo "$line" | cut -d, -f8)" >> "$results"
stop $sp

/usr/bin/python3 - "$results" "$MODEL_MS" <<'PY'
import csv, statistics, sys
runs = {}
for r in csv.reader(open(sys.argv[1])):
    runs.setdefault((r[0], r[1]), []).append((float(r[3]), float(r[4])))
# One row per cell: the median p50 and the median p99 over its runs.
rows = {k: (statistics.median(p for p, _ in v), statistics.median(q for _, q in v))
        for k, v in runs.items()}
ms = sys.argv[2]
print("| vendor | raw DDS ping-pong p50 / p99 (ms) | hilumi pool, 0 ms model p50 / p99 (ms) "
      "| ratio p50 / p99 | of it in the server's queue + model, p50 (ms) | goal p50 <= 2x |")
print("|---|---|---|---|---|---|")
for dds in ("fastdds", "cyclonedds"):
    raw, pool = rows[("raw", dds)], rows[("pool0", dds)]
    server = rows[("server_queue", dds)][0] + rows[("server_model", dds)][0]
    met = "met" if pool[0] <= 2 * raw[0] else "**not met**"
    print(f"| {dds} | {raw[0]/1e3:.2f} / {raw[1]/1e3:.2f} | {pool[0]/1e3:.2f} / {pool[1]/1e3:.2f} | "
          f"{pool[0]/raw[0]:.2f}x / {pool[1]/raw[1]:.2f}x | {server/1e3:.3f} | {met} |")
print()
base = rows[("openpi1", "websocket")]
print(f"| N = 10 samples, {ms} ms model time per call | p50 / p99 (ms) | ratio p50 to openpi-style | goal |")
print("|---|---|---|---|")
print(f"| openpi-style websocket + msgpack, 1 sample per call, 1 connection | {base[0]/1e3:.1f} / {base[1]/1e3:.1f} | 1 | |")
for dds in ("fastdds", "cyclonedds"):
    p = rows[("poolN", dds)]
    met = "met" if p[0] <= 0.5 * base[0] else "**not met**"
    print(f"| hilumi pool on {dds}, N in one model call | {p[0]/1e3:.1f} / {p[1]/1e3:.1f} | {p[0]/base[0]:.2f}x | <= 0.5x: {met} |")
PY
