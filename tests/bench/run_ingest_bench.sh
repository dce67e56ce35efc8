#!/usr/bin/env bash
# The coordinator's segment ingest rate over loopback (Cyclone DDS), beside the
# bare segment transfer of the same files in the same run. Each cell uploads
# SEGMENTS episode files of FRAMES frames (two 224x224 JPEG views each) from a
# station process (hilumi_ingest_bench send) and times from the first Send()
# to the last ACK_STORED:
#   transfer only  hilumi_segment_peer receive: chunks, SHA-256, fdatasync, index
#   coordinator    build/hilumi coordinator: the same, plus for each segment the
#                  episode checks (check_episodes: true, every JPEG decoded),
#                  the meta-vs-manifest checks, the hard link into rounds/ and
#                  the ledger record
#   coordinator, check_episodes: false   the same with the header read only
#   check_threads 0: the checks run on the segment receiver's one thread (nothing
#   is received meanwhile); 2 (the default): on two threads of their own
# Leases are granted before the clock starts. Each cell runs RUNS times on a
# fresh ledger; the table shows the median, every run and the ratio to the
# transfer-only median.
#
# Usage: tests/bench/run_ingest_bench.sh [BUILD_DIR] [SEGMENTS] [FRAMES] [RUNS] [DOMAIN]
#        (defaults: build 16 300 3 224). Loopback only.
set -eu
build=${1:-build}
segments=${2:-16}
frames=${3:-300}
runs=${4:-3}
domain=${5:-224}
bench="$build/tests/bench/hilumi_ingest_bench"
peer="$build/tests/interop/hilumi_segment_peer"
hilumi="$build/hilumi"
for p in "$bench" "$peer" "$hilumi"; do
  [ -x "$p" ] || { echo "no $p: build first (cmake --build $build)"; exit 2; }
done
work=$(mktemp -d "${TMPDIR:-/tmp}/hilumi-ingest.XXXXXX")
cleanup() {
  [ -n "${cpid:-}" ] && kill -9 "$cpid" 2>/dev/null
  [ -n "${rpid:-}" ] && kill -9 "$rpid" 2>/dev/null
  rm -rf "$work"
}
trap cleanup EXIT
"$bench" make --dir "$work/files" --segments "$segments" --frames "$frames"
bytes=$(du -cb "$work"/files/* | tail -1 | cut -f1)
median() { sort -n | awk '{a[NR]=$1} END {print a[int((NR+1)/2)]}'; }

echo "machine: $(nproc) cores, $(lscpu | sed -n 's/^Model name: *//p'), load $(cut -d' ' -f1-3 /proc/loadavg)"
echo "files: $segments episodes x $frames frames, $((bytes / 1000000)) MB in all; $runs runs per cell; cyclonedds -> cyclonedds"

transfer=()
for r in $(seq 1 "$runs"); do
  rm -rf "$work/r" "$work/s"
  "$peer" receive --dds cyclonedds --domain $domain --dir "$work/r" --store "$work/s" \
    > "$work/rlog" 2>&1 &
  rpid=$!
  line=$("$peer" send --dds cyclonedds --domain $domain --files "$work/files" --bench \
    --prefix "t$r/" --timeout 600 | grep '^bench,' || true)
  kill -TERM $rpid; wait $rpid 2>/dev/null || true
  rpid=
  [ -n "$line" ] || { echo "transfer-only run $r failed (see $work/rlog)"; exit 1; }
  transfer+=("$(echo "$line" | cut -d, -f4)")
done
transfer_med=$(printf '%s\n' "${transfer[@]}" | median)

coordinator_cell() {  # $1 = check_episodes, $2 = check_threads; prints the MB/s of each run
  local check=$1 threads=$2 r line
  for r in $(seq 1 "$runs"); do
    rm -rf "$work/c"
    mkdir -p "$work/c"
    echo "ingest-bench-token" > "$work/c/token"
    cat > "$work/c/coordinator.yaml" <<YAML
coordinator: {tick_ms: 100, admin_token_file: $work/c/token, check_episodes: $check, check_threads: $threads}
sites: [{name: a, utc_offset_min: 0}]
stations: [{id: a/st1, site: a}]
YAML
    "$hilumi" coordinator --config "$work/c/coordinator.yaml" --db "$work/c/ledger.db" \
      --data "$work/c/data" --dds cyclonedds --domain $domain --http-port -1 \
      > "$work/c/log" 2>&1 &
    cpid=$!
    export HILUMI_ADMIN_TOKEN=ingest-bench-token
    local ok=0
    for _ in $(seq 1 50); do
      if "$hilumi" admin --dds cyclonedds --domain $domain round plan --task stack \
        --budget $((segments * frames)) --sites a --order parallel --lease-frames "$frames" \
        --lease-ttl-ms 600000 > /dev/null 2>&1; then ok=1; break; fi
      sleep 0.2
    done
    # This runs in $(...): the EXIT trap of the script does not see $cpid, so stop it here.
    [ $ok = 1 ] && "$hilumi" admin --dds cyclonedds --domain $domain round start 1 > /dev/null ||
      { echo "the coordinator did not take the round (see $work/c/log)" >&2; kill -9 $cpid; exit 1; }
    line=$(timeout 900 "$bench" send --dir "$work/files" --dds cyclonedds --domain $domain |
      grep '^ingest,' || true)
    kill -TERM $cpid; wait $cpid 2>/dev/null || true
    cpid=
    [ -n "$line" ] && [ "$(echo "$line" | cut -d, -f5)" = "$segments" ] ||
      { echo "coordinator run $r failed: $line (see $work/c/log)" >&2; exit 1; }
    echo "$line" | cut -d, -f4
  done
}

printf '\n| receiver | MB/s (median) | runs | x transfer only |\n|---|---|---|---|\n'
printf '| transfer only (hilumi_segment_peer) | %s | %s | 1.00 |\n' "$transfer_med" "${transfer[*]}"
for cell in true:0 true:2 false:2; do
  check=${cell%:*}
  threads=${cell#*:}
  rates=($(coordinator_cell "$check" "$threads"))
  med=$(printf '%s\n' "${rates[@]}" | median)
  printf '| coordinator, check_episodes: %s, check_threads: %s | %s | %s | %.2f |\n' "$check" \
    "$threads" "$med" "${rates[*]}" \
    "$(awk -v m="$med" -v d="$transfer_med" 'BEGIN {print m / d}')"
done
