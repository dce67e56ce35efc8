#!/usr/bin/env bash
# A smoke test of the transport benchmark programs, NOT a performance test:
# a few round trips per vendor pair (hilumi, and the raw Fast DDS and raw
# Cyclone programs between themselves and each other) and one short bulk
# stream, asserting that replies and samples arrive and that each program's
# CSV line has every field. It times nothing against any goal; the numbers
# are docs/performance.md's business (run_transport_bench.sh).
#
# Usage: transport_smoke.sh BENCH_DIR FIRST_DOMAIN
# Uses domains FIRST_DOMAIN .. FIRST_DOMAIN+6, one per run, on 127.0.0.1.
set -u
bin=$1
domain=$(($2 - 1))
HIL=$bin/hilumi_transport_bench
RF=$bin/hilumi_raw_fastdds_bench
RC=$bin/hilumi_raw_cyclone_bench
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

# Every program's line goes to $work/lines as "NAME<TAB>FIELDS<TAB>LINE<TAB>LOG",
# and one python3 checks them all at the end (each line has FIELDS fields,
# numeric ones parse, every request was answered, samples arrived).
lines=$work/lines
: > "$lines"
record() {  # record NAME FIELDS LINE LOGFILE
  printf '%s\t%s\t%s\t%s\n' "$1" "$2" "$3" "$(tail -n 3 "$4" 2> /dev/null | tr '\n\t' '  ')" >> "$lines"
}

pids=""
# rtt NAME "REPLIER CMD" "REQUESTER CMD"
rtt() {
  domain=$((domain + 1))
  $2 --role replier --domain $domain --lifetime 30 > /dev/null 2> "$work/replier$domain.log" &
  local rp=$!
  local line
  line=$(timeout -k 2 25 $3 --role requester --domain $domain --rate max --count 5 --warmup 2 \
           --max-seconds 10 2> "$work/requester$domain.log" | grep '^rtt,')
  # The replier exits in the background; the next run is on another domain.
  kill -TERM $rp 2> /dev/null
  pids="$pids $rp"
  record "$1" 20 "$line" "$work/requester$domain.log"
}

rtt "hilumi fastdds -> fastdds" "$HIL --dds fastdds" "$HIL --dds fastdds --peer-dds fastdds"
rtt "hilumi cyclonedds -> cyclonedds" "$HIL --dds cyclonedds" "$HIL --dds cyclonedds --peer-dds cyclonedds"
rtt "hilumi fastdds -> cyclonedds" "$HIL --dds cyclonedds" "$HIL --dds fastdds --peer-dds cyclonedds"
rtt "hilumi cyclonedds -> fastdds" "$HIL --dds fastdds" "$HIL --dds cyclonedds --peer-dds fastdds"
rtt "raw fastdds -> raw fastdds" "$RF" "$RF --peer-dds fastdds --payload raw224"
rtt "raw cyclonedds -> raw fastdds" "$RF" "$RC --peer-dds fastdds"

# One short reliable stream, hilumi Fast DDS -> raw Cyclone (whose line is the
# subscriber's; the publisher's line is checked too).
domain=$((domain + 1))
$RC --role sub --profile bulk --peer-dds fastdds --domain $domain --lifetime 25 \
  > "$work/sub.out" 2> "$work/sub.log" &
sp=$!
sleep 0.3
pline=$(timeout -k 2 25 $HIL --role pub --dds fastdds --profile bulk --domain $domain \
          --duration 0.5 2> "$work/pub.log" | grep '^pub,')
# The publisher waited for every acknowledgment before it exited: the
# subscriber has all there is, and prints its line on SIGTERM.
kill -TERM $sp 2> /dev/null
wait $sp 2> /dev/null
record "hilumi fastdds bulk publisher line" 11 "$pline" "$work/pub.log"
record "raw cyclonedds bulk subscriber line" 13 "$(grep '^tput,' "$work/sub.out")" "$work/sub.log"
for p in $pids; do wait "$p" 2> /dev/null; done

python3 - "$lines" << 'EOF2'
import sys
passed = failed = 0
for entry in open(sys.argv[1]).read().splitlines():
    name, n, line, log = entry.split("\t")
    why = ""
    f = line.split(",")
    try:
        if len(f) != int(n):
            why = f"{len(f)} fields, expected {n}: {line!r}"
        elif f[0] == "rtt":
            [float(x) for x in f[7:]]  # requested .. first_reply_ms
            requested, ok, timeouts, errors = (int(x) for x in f[7:11])
            if ok != requested or timeouts or errors:
                why = f"{ok}/{requested} replies, {timeouts} timeouts, {errors} errors"
            elif not 0 < float(f[11]) <= float(f[14]):
                why = f"p50 {f[11]} us not in (0, max {f[14]}]"
        elif f[0] == "tput":
            [float(x) for x in f[6:]]
            if int(f[6]) <= 0:
                why = "no sample received"
        elif f[0] == "pub":
            [float(x) for x in f[5:]]
        else:
            why = f"not a result line: {line!r}"
    except ValueError as e:
        why = f"does not parse ({e}): {line!r}"
    if why:
        print(f"FAIL {name}: {why} [log: {log.strip()}]")
        failed += 1
    else:
        print(f"ok   {name}")
        passed += 1
print(f"{passed} passed, {failed} failed")
sys.exit(1 if failed else 0)
EOF2
