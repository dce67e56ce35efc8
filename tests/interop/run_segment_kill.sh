#!/usr/bin/env bash
# Segment transfer survives kill -9 of either side, in separate processes and
# across vendors. For each direction (Fast DDS -> Cyclone DDS, then Cyclone
# DDS -> Fast DDS): a sender uploads 6 files; the receiver is killed with
# SIGKILL once it has stored some chunks and restarted; then the sender is
# killed the same way and restarted (it sends the same files again). Passes
# when the restarted sender hears ACK_STORED for every file, every file in the
# store is byte-identical to its source, the receiver's stored.index and the
# handler's handled.log name each segment exactly once, and no partial files
# are left. A transfer that finishes before a kill lands fails the test (the
# kill would have proved nothing): so the first sender hands its files over
# 300 ms apart (--gap-ms), which makes its run last at least 1.5 s on any
# machine, while the first segment is stored within tens of milliseconds.
#
# Usage: run_segment_kill.sh PEER_BINARY DOMAIN   (uses DOMAIN and DOMAIN+1)
set -u
peer=$1
base_domain=$2
work=$(mktemp -d /tmp/hilumi-segkill.XXXXXX)
trap 'kill -9 $(jobs -p) 2>/dev/null; rm -rf "$work"' EXIT

fail() {
  echo "FAIL: $*"
  for f in "$work"/*.log; do [ -f "$f" ] && { echo "== $f"; tail -n 20 "$f"; }; done
  exit 1
}

# Waits until the receiver's latest stats line shows at least $3 of field $2
# (chunks_stored or segments_stored) since it started, for at most 30 s.
wait_stat() {
  local log=$1 field=$2 want=$3 n
  for _ in $(seq 1 1500); do
    n=$(grep -o "$field=[0-9]*" "$log" 2>/dev/null | tail -n 1 | cut -d= -f2)
    [ -n "$n" ] && [ "$n" -ge "$want" ] && return 0
    sleep 0.02
  done
  return 1
}

# Waits until the sender's log has at least one ACK_STORED, for at most 30 s.
wait_acked() {
  for _ in $(seq 1 1500); do
    grep -q '^stored' "$1" 2>/dev/null && return 0
    sleep 0.02
  done
  return 1
}

mkdir -p "$work/files"
sizes=(3000000 5000001 7340032 9000000 12582912 16000000)
for i in "${!sizes[@]}"; do
  head -c "${sizes[$i]}" /dev/urandom > "$work/files/seg$i.bin"
done

run_direction() {
  local from=$1 to=$2 domain=$3 tag="$1-to-$2"
  local rdir="$work/$tag/receiver" store="$work/$tag/store" rlog="$work/$tag-receiver.log"
  local slog="$work/$tag-sender.log"
  mkdir -p "$work/$tag"
  echo "== $from -> $to on domain $domain"

  "$peer" receive --dds "$to" --domain "$domain" --dir "$rdir" --store "$store" > "$rlog" 2>&1 &
  local receiver=$!
  "$peer" send --dds "$from" --domain "$domain" --files "$work/files" --prefix "$tag/" \
    --gap-ms 300 > "$slog" 2>&1 &
  local sender=$!

  wait_stat "$rlog" segments_stored 1 || fail "$tag: the receiver stored no segment in 30 s"
  kill -0 $sender 2>/dev/null || fail "$tag: the sender finished before the receiver was killed"
  kill -9 $receiver
  wait $receiver 2>/dev/null
  echo "receiver killed after $(grep -o 'chunks_stored=[0-9]* segments_stored=[0-9]*' "$rlog" | tail -n 1)"

  "$peer" receive --dds "$to" --domain "$domain" --dir "$rdir" --store "$store" > "$rlog.2" 2>&1 &
  receiver=$!
  wait_acked "$slog" || fail "$tag: the sender heard no ACK_STORED in 30 s"
  [ "$(grep -c '^stored' "$slog")" -lt 6 ] || fail "$tag: the sender finished before it was killed"
  kill -9 $sender
  wait $sender 2>/dev/null
  echo "sender killed; it had heard $(grep -c '^stored' "$slog") of 6 acks"
  [ "$(grep -c '^stored' "$slog")" -lt 6 ] || fail "$tag: the sender finished before it was killed"

  "$peer" send --dds "$from" --domain "$domain" --files "$work/files" --prefix "$tag/" \
    --timeout 120 > "$slog.2" 2>&1
  local rc=$?
  kill -TERM $receiver
  wait $receiver 2>/dev/null
  cat "$slog.2"
  [ $rc -eq 0 ] || fail "$tag: the restarted sender exited $rc"
  [ "$(grep -c '^stored' "$slog.2")" -eq 6 ] || fail "$tag: not every file acknowledged"

  for f in "$work"/files/*; do
    local name="${tag}_$(basename "$f")"
    cmp -s "$f" "$store/$name" || fail "$tag: $store/$name differs from $f or is missing"
  done
  local ids dup
  ids=$(awk '{print $3}' "$rdir/stored.index" | sort)
  [ "$(echo "$ids" | wc -l)" -eq 6 ] || fail "$tag: stored.index has $(echo "$ids" | wc -l) lines"
  dup=$(echo "$ids" | uniq -d)
  [ -z "$dup" ] || fail "$tag: stored.index names $dup twice"
  [ "$(grep -c '^linked ' "$store/handled.log")" -eq 6 ] &&
    [ "$(grep '^linked ' "$store/handled.log" | sort -u | wc -l)" -eq 6 ] ||
    fail "$tag: the handler did not link 6 distinct segments once each"
  echo "handler calls: $(grep -c '^linked ' "$store/handled.log") linked, $(grep -c '^again ' "$store/handled.log") again"
  [ -z "$(ls -A "$rdir/partial")" ] || fail "$tag: partial files left: $(ls "$rdir/partial")"
  echo "$tag: 6 segments stored once each, bytes identical"
}

run_direction fastdds cyclonedds "$base_domain"
run_direction cyclonedds fastdds $((base_domain + 1))
echo "PASS"
