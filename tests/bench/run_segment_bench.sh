#!/usr/bin/env bash
# Segment transfer throughput over loopback, per vendor pair, beside what the
# disk can do in the same run. Each cell sends one file of SIZE_MB random
# bytes from a sender process to a receiver process (hilumi_segment_peer) and
# times it from the first Send() to ACK_STORED, so it includes discovery,
# the SHA-256 on both sides, every fdatasync and the final check. The
# baseline is `dd conv=fdatasync` of the same file into the receiver's
# directory: one copy that ends durable, which the receiver has to do too.
# Each cell runs RUNS times; the table shows the median and every run.
#
# Usage: tests/bench/run_segment_bench.sh [BUILD_DIR] [SIZE_MB] [RUNS]
#        (defaults: build 256 3). Domains 220..223, loopback only.
set -eu
build=${1:-build}
size_mb=${2:-256}
runs=${3:-3}
peer="$build/tests/interop/hilumi_segment_peer"
[ -x "$peer" ] || { echo "no $peer: build first (cmake --build $build)"; exit 2; }
work=$(mktemp -d "${TMPDIR:-/tmp}/hilumi-segbench.XXXXXX")
trap 'pkill -f "hilumi_segment_peer receive --dds [a-z]* --domain 22[0-3] --dir $work" 2>/dev/null; rm -rf "$work"' EXIT
mkdir -p "$work/files"
head -c $((size_mb * 1024 * 1024)) /dev/urandom > "$work/files/segment.bin"
bytes=$((size_mb * 1024 * 1024))

median() { sort -n | awk '{a[NR]=$1} END {print a[int((NR+1)/2)]}'; }

echo "machine: $(nproc) cores, $(lscpu | sed -n 's/^Model name: *//p'), load $(cut -d' ' -f1-3 /proc/loadavg)"
echo "file: $size_mb MiB random, $runs runs per cell, chunk 64 KiB, window 32 (defaults)"

disk=()
for _ in $(seq 1 "$runs"); do
  rm -f "$work/copy"
  t0=$(date +%s.%N)
  dd if="$work/files/segment.bin" of="$work/copy" bs=1M conv=fdatasync status=none
  t1=$(date +%s.%N)
  disk+=("$(awk -v b="$bytes" -v a="$t0" -v c="$t1" 'BEGIN {printf "%.1f", b / (c - a) / 1e6}')")
done
rm -f "$work/copy"
disk_med=$(printf '%s\n' "${disk[@]}" | median)

printf '\n| sender -> receiver | MB/s (median) | runs | x disk copy | chunks resent, failed writes (all runs) |\n|---|---|---|---|---|\n'
printf '| disk copy (dd conv=fdatasync) | %s | %s | 1.00 | |\n' "$disk_med" "${disk[*]}"
domain=220
for pair in "fastdds fastdds" "cyclonedds cyclonedds" "fastdds cyclonedds" "cyclonedds fastdds"; do
  set -- $pair
  rates=()
  resent=0
  failed=0
  for r in $(seq 1 "$runs"); do
    rm -rf "$work/r" "$work/s"
    "$peer" receive --dds "$2" --domain $domain --dir "$work/r" --store "$work/s" > "$work/rlog" 2>&1 &
    rpid=$!
    line=$("$peer" send --dds "$1" --domain $domain --files "$work/files" --bench \
      --prefix "b$r/" --timeout 300 | grep '^bench,' || true)
    kill -TERM $rpid; wait $rpid 2>/dev/null || true
    [ -n "$line" ] || { echo "| $1 -> $2 | FAILED (see $work/rlog) | | | |"; continue 2; }
    rates+=("$(echo "$line" | cut -d, -f4)")
    resent=$((resent + $(echo "$line" | cut -d, -f6)))
    failed=$((failed + $(echo "$line" | cut -d, -f7)))
  done
  med=$(printf '%s\n' "${rates[@]}" | median)
  printf '| %s -> %s | %s | %s | %.2f | %s, %s |\n' "$1" "$2" "$med" "${rates[*]}" \
    "$(awk -v m="$med" -v d="$disk_med" 'BEGIN {print m / d}')" "$resent" "$failed"
  domain=$((domain + 1))
done
