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
failed=0
passed=0

# check NAME LINE FIELDS: LINE is a CSV line of FIELDS fields whose numeric
# fields parse; prints why not.
check_csv() {
  python3 - "$@" << 'EOF'
import sys
name, line, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
f = line.split(",")
if len(f) != n:
    sys.exit(f"{name}: {len(f)} fields, expected {n}: {line!r}")
if f[0] == "rtt":
    nums = [float(x) for x in f[7:]]  # requested .. first_reply_ms
    requested, ok, timeouts, errors = (int(float(x)) for x in f[7:11])
    if ok != requested or timeouts or errors:
        sys.exit(f"{name}: {ok}/{requested} replies, {timeouts} timeouts, {errors} errors")
    if not 0 < float(f[11]) <= float(f[14]):
        sys.exit(f"{name}: p50 {f[11]} us not in (0, max {f[14]}]")
elif f[0] == "tput":
    nums = [float(x) for x in f[6:]]
    if int(f[6]) <= 0:
        sys.exit(f"{name}: no sample received")
elif f[0] == "pub":
    nums = [float(x) for x in f[5:]]
EOF
}

result() {  # result NAME OK? WHY
  if [ "$2" = 0 ]; then
    echo "ok   $1"
    passed=$((passed + 1))
  else
    echo "FAIL $1: $3"
    failed=$((failed + 1))
  fi
}

# rtt NAME "REPLIER CMD" "REQUESTER CMD"
rtt() {
  domain=$((domain + 1))
  $2 --role replier --domain $domain --lifetime 30 > /dev/null 2> "$work/replier.log" &
  local rp=$!
  local line
  line=$(timeout -k 2 25 $3 --role requester --domain $domain --rate max --count 5 --warmup 2 \
           --max-seconds 10 2> "$work/requester.log" | grep '^rtt,')
  kill -TERM $rp 2> /dev/null
  wait $rp 2> /dev/null
  local why
  why=$(check_csv "$1" "$line" 20 2>&1)
  result "$1" $? "$why $(tail -n 3 "$work/requester.log" | tr '\n' ' ')"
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
waited=0
while kill -0 $sp 2> /dev/null && [ $waited -lt 100 ]; do
  sleep 0.1
  waited=$((waited + 1))
done
kill -TERM $sp 2> /dev/null
wait $sp 2> /dev/null
why=$(check_csv "bulk publisher" "$pline" 11 2>&1)
result "hilumi fastdds bulk publisher line" $? "$why $(tail -n 3 "$work/pub.log" | tr '\n' ' ')"
why=$(check_csv "bulk subscriber" "$(grep '^tput,' "$work/sub.out")" 13 2>&1)
result "raw cyclonedds bulk subscriber line" $? "$why $(tail -n 3 "$work/sub.log" | tr '\n' ' ')"

echo "$passed passed, $failed failed"
[ $failed = 0 ]
