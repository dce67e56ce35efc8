#!/usr/bin/env bash
# The whole transport comparison of docs/performance.md, on loopback only
# (127.0.0.1 and Fast DDS shared memory), one process per role, each run on
# the next DDS domain of 220..232, cycling. Other users of this machine keep
# off those: the ctest suite uses 0..133 and 170..219, the multi-process
# interop tests 134..169. A domain is used again only after every process of
# its previous run has exited (each run waits for, or kills, its processes).
#   1. raw DDS configurations of each vendor, back-to-back, both payloads:
#      the best one per vendor and payload becomes the baseline;
#   2. round trips, hilumi against that baseline, for fastdds, cyclonedds and
#      both mixed pairs, both payloads, 30 Hz and back-to-back (interleaved:
#      raw, then hilumi, for every cell; back-to-back cells REPS times, and the
#      tables show medians over the repeats);
#   3. what-ifs (publish mode at 30 Hz, socket buffers, shared memory, vendor
#      defaults between the vendors);
#   4. throughput, one publisher -> one subscriber of ~40 KB observations,
#      sensor and bulk profiles, hilumi against raw of the same QoS, for each
#      vendor and both mixed pairs.
# Then prints the markdown tables (transport_tables.py).
#
# Usage: tests/bench/run_transport_bench.sh [BUILD_DIR]   (default: build)
# Environment: N30 (round trips at 30 Hz, 300), NMAX (back-to-back, 3000),
#   REPS (repeats of each back-to-back cell, 3),
#   NCFG (back-to-back what-ifs, 3000), TPUT_S (seconds per throughput run,
#   10), TPUT_WHATIF_S (seconds per throughput what-if, 5), OUT (directory
#   for results.csv and logs; a new /tmp one by default), QUICK=1 (a smoke
#   run: a few round trips, 2 s throughput runs).
# Needs: the benchmark programs built (HILUMI_BUILD_BENCHMARKS=ON), python3.
set -u
here=$(cd "$(dirname "$0")" && pwd)
build=${1:-build}
bin=$build/tests/bench
for p in hilumi_transport_bench hilumi_raw_fastdds_bench hilumi_raw_cyclone_bench; do
  [ -x "$bin/$p" ] || { echo "missing $bin/$p: build with HILUMI_BUILD_BENCHMARKS=ON" >&2; exit 2; }
done
N30=${N30:-300}
NMAX=${NMAX:-3000}
REPS=${REPS:-3}
NCFG=${NCFG:-3000}
TPUT_S=${TPUT_S:-10}
TPUT_WHATIF_S=${TPUT_WHATIF_S:-5}
if [ "${QUICK:-0}" = 1 ]; then N30=30; NMAX=100; REPS=2; NCFG=100; TPUT_S=2; TPUT_WHATIF_S=1; fi
OUT=${OUT:-$(mktemp -d /tmp/hilumi-transport-bench.XXXXXX)}
mkdir -p "$OUT"
results=$OUT/results.csv
: > "$results"
: > "$OUT/commands.log"

HIL="$bin/hilumi_transport_bench"
RF="$bin/hilumi_raw_fastdds_bench"
RC="$bin/hilumi_raw_cyclone_bench"
MiB4=4194304

# Raw configurations (flags of both processes of a run).
declare -A FAST=(
  [sync-udp-osbuf]="--publish-mode sync --transport udp --sockbuf 0"
  [sync-udp-4MiB]="--publish-mode sync --transport udp --sockbuf $MiB4"
  [sync-shm-osbuf]="--publish-mode sync --transport shm --sockbuf 0"
  [sync-shm-4MiB]="--publish-mode sync --transport shm --sockbuf $MiB4"
  [sync-shm8MiB-4MiB]="--publish-mode sync --transport shm --shm-segment 8388608 --sockbuf $MiB4"
  [async-udp-4MiB]="--publish-mode async --transport udp --sockbuf $MiB4"
  [async-shm-4MiB]="--publish-mode async --transport shm --sockbuf $MiB4"
)
FAST_ORDER="sync-udp-osbuf sync-udp-4MiB sync-shm-osbuf sync-shm-4MiB sync-shm8MiB-4MiB async-udp-4MiB"
# Between the vendors shared memory plays no part: the Fast DDS side's
# candidates are its UDP configurations, each vendor's defaults included.
MIXED="sync-udp-osbuf/default sync-udp-4MiB/default sync-udp-4MiB/maxmsg64k sync-udp-4MiB/maxmsg64k-buf4MiB"
declare -A CYC=(
  [default]=""
  [maxmsg64k]="--maxmsg 65500"
  [buf4MiB]="--sockbuf $MiB4"
  [maxmsg64k-buf4MiB]="--maxmsg 65500 --sockbuf $MiB4"
)
CYC_ORDER="default maxmsg64k buf4MiB maxmsg64k-buf4MiB"

DOMAIN_FIRST=220
DOMAIN_LAST=232
domain=$((DOMAIN_LAST))
run_id=0
next_domain() {
  domain=$((domain + 1))
  [ $domain -gt $DOMAIN_LAST ] && domain=$DOMAIN_FIRST
  run_id=$((run_id + 1))
}

# reap PID SECONDS: wait up to SECONDS for a background process to exit,
# then SIGTERM it, and SIGKILL it 5 s later: no process outlives its run (and
# so its domain).
waitfor() {
  local pid=$1 secs=$2 i=0
  while kill -0 "$pid" 2> /dev/null && [ $i -lt $((secs * 10)) ]; do
    sleep 0.1
    i=$((i + 1))
  done
  ! kill -0 "$pid" 2> /dev/null
}
reap() {
  local pid=$1 secs=$2
  if ! waitfor "$pid" "$secs"; then
    kill -TERM "$pid" 2> /dev/null
    if ! waitfor "$pid" 5; then
      echo "  pid $pid did not exit on SIGTERM: killed" >&2
      kill -KILL "$pid" 2> /dev/null
    fi
  fi
  wait "$pid" 2> /dev/null
}

# rtt SECTION "REPLIER CMD" "REQUESTER CMD": one round-trip run.
rtt() {
  local section=$1 rep=$2 req=$3
  next_domain
  echo "[$section #$run_id d$domain] $rep --role replier  ||  $req --role requester" >> "$OUT/commands.log"
  $rep --role replier --domain $domain --lifetime 300 >> "$OUT/replier.log" 2>&1 &
  local rp=$!
  echo "== run $run_id: $req" >> "$OUT/requester.log"
  local line
  line=$(timeout -k 5 200 $req --role requester --domain $domain 2>> "$OUT/requester.log" | grep '^rtt,')
  kill -TERM $rp 2> /dev/null
  reap $rp 5
  if [ -n "$line" ]; then
    echo "$section,$run_id,$line" >> "$results"
    echo "  $line" >&2
  else
    echo "  run $run_id FAILED (see $OUT/requester.log)" >&2
  fi
}

# tput SECTION "SUBSCRIBER CMD" "PUBLISHER CMD" [SECONDS]: one throughput run.
tput() {
  local section=$1 sub=$2 pub=$3 secs=${4:-$TPUT_S}
  next_domain
  echo "[$section #$run_id d$domain] $sub --role sub  ||  $pub --role pub" >> "$OUT/commands.log"
  $sub --role sub --domain $domain --lifetime $((secs + 60)) > "$OUT/sub.out" 2>> "$OUT/sub.log" &
  local sp=$!
  sleep 0.5
  local pline
  pline=$(timeout -k 5 $((secs + 60)) $pub --role pub --domain $domain --duration "$secs" \
            2>> "$OUT/pub.log" | grep '^pub,')
  reap $sp 15  # it ends by itself 2 s after the last sample
  local sline
  sline=$(grep '^tput,' "$OUT/sub.out")
  [ -n "$pline" ] && echo "$section,$run_id,$pline" >> "$results"
  [ -n "$sline" ] && echo "$section,$run_id,$sline" >> "$results"
  echo "  $pline" >&2
  echo "  $sline" >&2
}

cmd_for() {  # cmd_for VENDOR-OF-RAW CONFIG: the raw program with its flags
  if [ "$1" = fastdds ]; then echo "$RF ${FAST[$2]}"; else echo "$RC ${CYC[$2]}"; fi
}

echo "hilumi transport benchmark: $(git -C "$here" rev-parse --short HEAD 2> /dev/null)" \
     "$(date -u +%FT%TZ) nproc=$(nproc)" \
     "cpu='$(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //')'" \
     "rmem_max=$(cat /proc/sys/net/core/rmem_max) wmem_max=$(cat /proc/sys/net/core/wmem_max)" \
     "N30=$N30 NMAX=$NMAX REPS=$REPS NCFG=$NCFG TPUT_S=$TPUT_S load=$(cut -d' ' -f1-3 /proc/loadavg) out=$OUT" \
     | tee "$OUT/header.txt" >&2
start=$(date +%s)

# --- 1. raw configurations, back-to-back --------------------------------------
echo "# 1. raw configurations" >&2
for payload in jpeg20k raw224; do
  for c in $FAST_ORDER; do
    rtt rawcfg "$RF ${FAST[$c]}" \
        "$RF ${FAST[$c]} --config $c --peer-dds fastdds --payload $payload --rate max --count $NCFG --max-seconds 10"
  done
  for c in $CYC_ORDER; do
    rtt rawcfg "$RC ${CYC[$c]}" \
        "$RC ${CYC[$c]} --config $c --peer-dds cyclonedds --payload $payload --rate max --count $NCFG --max-seconds 10"
  done
  for m in $MIXED; do
    f=${m%/*}
    c=${m#*/}
    rtt rawcfg "$RC ${CYC[$c]}" \
        "$RF ${FAST[$f]} --config $f|$c --peer-dds cyclonedds --payload $payload --rate max --count $NCFG --max-seconds 10"
    rtt rawcfg "$RF ${FAST[$f]}" \
        "$RC ${CYC[$c]} --config $c|$f --peer-dds fastdds --payload $payload --rate max --count $NCFG --max-seconds 10"
  done
done
# BEST[requester.replier.payload] = "requester config|replier config"
declare -A BEST
for payload in jpeg20k raw224; do
  for p in "fastdds fastdds" "cyclonedds cyclonedds" "fastdds cyclonedds" "cyclonedds fastdds"; do
    set -- $p
    b=$(python3 "$here/transport_tables.py" best "$results" $1 $2 $payload)
    if [ -z "$b" ]; then
      q=$([ $1 = fastdds ] && echo sync-udp-4MiB || echo maxmsg64k-buf4MiB)
      r=$([ $2 = fastdds ] && echo sync-udp-4MiB || echo maxmsg64k-buf4MiB)
      b="$q|$r"
      echo "no clean raw run for $1 -> $2, $payload; using $b" >&2
    fi
    [ "${b#*|}" = "$b" ] && b="$b|$b"
    BEST[$1.$2.$payload]=$b
    echo "best raw $1 -> $2 for $payload: $b" | tee -a "$OUT/header.txt" >&2
  done
done

# --- 2. round trips: hilumi against the best raw ---------------------------------
echo "# 2. round trips" >&2
for payload in jpeg20k raw224; do
  for rate in 30 max; do
    if [ $rate = 30 ]; then n=$N30; limit=$((N30 / 30 + 20)); reps=1; else n=$NMAX; limit=30; reps=$REPS; fi
    for p in "fastdds fastdds" "cyclonedds cyclonedds" "fastdds cyclonedds" "cyclonedds fastdds"; do
      set -- $p
      b=${BEST[$1.$2.$payload]}
      qc=${b%|*}
      pc=${b#*|}
      common="--payload $payload --rate $rate --count $n --max-seconds $limit"
      for rep in $(seq $reps); do
        rtt main "$(cmd_for $2 $pc)" "$(cmd_for $1 $qc) --config $qc|$pc --peer-dds $2 $common"
        rtt main "$HIL --dds $2" "$HIL --dds $1 --peer-dds $2 --config defaults $common"
      done
    done
  done
done

# --- 3. what-ifs ------------------------------------------------------------------
echo "# 3. what-ifs" >&2
# Publish mode where the issue saw it matter: 30 Hz, 40 KB requests.
for c in sync-udp-4MiB async-udp-4MiB sync-shm-4MiB; do
  rtt whatif "$RF ${FAST[$c]}" \
      "$RF ${FAST[$c]} --config $c --peer-dds fastdds --payload jpeg20k --rate 30 --count $N30 --max-seconds $((N30 / 30 + 20))"
done
# The stall between the vendors (Cyclone writer -> Fast DDS reader with the
# OS's socket buffers) against the Cyclone writer's heartbeat interval.
for hb in 100 20; do
  rtt whatif "$RF ${FAST[sync-udp-osbuf]}" \
      "$RC --heartbeat-ms $hb --config default-hb${hb}ms|sync-udp-osbuf --peer-dds fastdds --payload raw224 --rate max --count $NCFG --max-seconds 10"
done
# hilumi with other ParticipantOptions.
cyc_default_xml=$OUT/cyclone-default.xml
$RC --print-config > "$cyc_default_xml"
cyc_maxmsg_xml=$OUT/cyclone-maxmsg64k-osbuf.xml
$RC --print-config --maxmsg 65500 > "$cyc_maxmsg_xml"
for payload in jpeg20k raw224; do
  common="--payload $payload --rate max --count $NCFG --max-seconds 10"
  rtt whatif "$HIL --dds fastdds --shm" "$HIL --dds fastdds --shm --peer-dds fastdds --config shm $common"
  rtt whatif "$HIL --dds fastdds --sockbuf 0" "$HIL --dds fastdds --sockbuf 0 --peer-dds fastdds --config osbuf $common"
  rtt whatif "$HIL --dds cyclonedds --vendor-config $cyc_default_xml" \
      "$HIL --dds cyclonedds --vendor-config $cyc_default_xml --peer-dds cyclonedds --config cyclone-defaults $common"
  rtt whatif "$HIL --dds cyclonedds --vendor-config $cyc_maxmsg_xml" \
      "$HIL --dds cyclonedds --vendor-config $cyc_maxmsg_xml --peer-dds cyclonedds --config maxmsg64k-osbuf $common"
  rtt whatif "$HIL --dds fastdds --sockbuf 0" "$HIL --dds cyclonedds --peer-dds fastdds --config fastdds-replier-osbuf $common"
done

# --- 4. throughput ----------------------------------------------------------------
echo "# 4. throughput" >&2
for profile in sensor bulk; do
  for v in fastdds cyclonedds; do
    if [ $v = fastdds ]; then cfgs="sync-udp-4MiB sync-shm-4MiB"; else cfgs="default maxmsg64k-buf4MiB"; fi
    for c in $cfgs; do
      raw=$(cmd_for $v $c)
      tput tputcfg "$raw --profile $profile --peer-dds $v --config $c" "$raw --profile $profile --config $c"
    done
    tput tput "$HIL --dds $v --profile $profile --peer-dds $v --config defaults" \
        "$HIL --dds $v --profile $profile --config defaults"
  done
done
# Between the vendors: raw Fast DDS <-> raw Cyclone with each Cyclone
# configuration's socket buffers and message size, then hilumi <-> hilumi.
for profile in sensor bulk; do
  for p in "fastdds cyclonedds" "cyclonedds fastdds"; do
    set -- $p
    for c in default maxmsg64k-buf4MiB; do
      if [ $1 = fastdds ]; then
        pub_raw="$RF ${FAST[sync-udp-4MiB]}"
        sub_raw="$RC ${CYC[$c]}"
      else
        pub_raw="$RC ${CYC[$c]}"
        sub_raw="$RF ${FAST[sync-udp-4MiB]}"
      fi
      tput tputcfg "$sub_raw --profile $profile --peer-dds $1 --config sync-udp-4MiB|$c" \
          "$pub_raw --profile $profile --config sync-udp-4MiB|$c"
    done
    tput tput "$HIL --dds $2 --profile $profile --peer-dds $1 --config defaults" \
        "$HIL --dds $1 --profile $profile --config defaults"
  done
done
# What-ifs at TPUT_WHATIF_S seconds each.
F4="${FAST[sync-udp-4MiB]}"
C4="${CYC[maxmsg64k-buf4MiB]}"
w=$TPUT_WHATIF_S
# A raw Fast DDS reader taking on a thread of its own (hilumi's shape: the
# listener only wakes a thread) with hilumi's reader depth 1, and with 8.
for d in 1 8; do
  tput whatif "$RF $F4 --take-thread --reader-depth $d --profile sensor --peer-dds fastdds --config take-thread-depth$d" \
      "$RF $F4 --profile sensor --config take-thread-depth$d" $w
done
# The sensor stream at a rate a subscriber can keep up with (2000 samples/s).
for v in fastdds cyclonedds; do
  if [ $v = fastdds ]; then raw="$RF $F4"; else raw="$RC $C4"; fi
  tput whatif "$raw --profile sensor --peer-dds $v --config 2000Hz" "$raw --profile sensor --pub-rate 2000 --config 2000Hz" $w
  tput whatif "$HIL --dds $v --profile sensor --peer-dds $v --config 2000Hz" \
      "$HIL --dds $v --profile sensor --pub-rate 2000 --config 2000Hz" $w
done
tput whatif "$RF $F4 --take-thread --profile sensor --peer-dds fastdds --config 2000Hz-take-thread-depth1" \
    "$RF $F4 --profile sensor --pub-rate 2000 --config 2000Hz-take-thread-depth1" $w
tput whatif "$RF $F4 --take-thread --reader-depth 8 --profile sensor --peer-dds fastdds --config 2000Hz-take-thread-depth8" \
    "$RF $F4 --profile sensor --pub-rate 2000 --config 2000Hz-take-thread-depth8" $w
# Fast DDS bulk with a history that never fills (what the failed writes depend on).
tput whatif "$RF $F4 --profile bulk --bulk-max-samples 5000 --peer-dds fastdds --config max_samples5000" \
    "$RF $F4 --profile bulk --bulk-max-samples 5000 --config max_samples5000" $w

echo "finished in $(( $(date +%s) - start )) s; load average at the end: $(cut -d' ' -f1-3 /proc/loadavg); results in $results" | tee -a "$OUT/header.txt" >&2
cat "$OUT/header.txt"
python3 "$here/transport_tables.py" tables "$results"
