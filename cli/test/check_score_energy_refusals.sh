#!/usr/bin/env bash
# `hilumi score energy` refuses every bad input with exit 2 and a message naming it: never
# a crash (exit >= 128), a hang, an unbounded read, or a silent null.
# usage: check_score_energy_refusals.sh HILUMI_BINARY WORK_DIR
set -u
bin=$1
work=$2
rm -rf "$work" && mkdir -p "$work" && cd "$work" || exit 1
# KEEP_GOING=1 runs every check and reports all failures (used to run the checks against
# an old binary).
failed=0
fail() {
  echo "FAIL: $*"
  failed=1
  [ "${KEEP_GOING:-0}" = 1 ] || exit 1
}
# refuses PATTERN FILE: exit 2 within 20 s and 2 GB of address space, PATTERN on stderr.
refuses() {
  local pattern=$1 input=$2
  ( ulimit -v 2000000; timeout 20 "$bin" score energy --input "$input" ) >out.txt 2>err.txt
  local rc=$?
  [ $rc -eq 2 ] || { fail "--input $input exited $rc, expected 2: $(head -c 300 err.txt)"; return; }
  grep -qF -- "$pattern" err.txt || fail "--input $input did not say '$pattern': $(cat err.txt)"
  [ ! -s out.txt ] || fail "--input $input printed a result: $(head -c 300 out.txt)"
}
ok='[0,0,0, 1,0,0,0, 0.5]'
one_sample() {  # a document with the human chunk [$ok] and samples [$1] and [$ok]
  echo "{\"human\": [$ok], \"samples\": [[$1], [$ok]]}"
}
one_sample '[1e400,0,0, 1,0,0,0, 0.5]' > overflow.json
refuses "number 1e400 at byte" overflow.json
one_sample '[1e308,0,0, 1,0,0,0, 0.5]' > huge.json
refuses "samples[0][0]: position px is 1e+308, expected metres within +-1000" huge.json
one_sample '[1e154,1e154,1e154, 1,0,0,0, 0.5]' > big.json
refuses "samples[0][0]: position px is 1e+154" big.json
one_sample '[0,0,0, 1,0,0,0, -5]' > grip_low.json
refuses "samples[0][0]: gripper is -5, expected an opening in [0, 1]" grip_low.json
one_sample '[0,0,0, 1,0,0,0, 7]' > grip_high.json
refuses "gripper is 7" grip_high.json
echo "{\"human\": [$ok], \"human\": [$ok], \"samples\": [[$ok], [$ok]]}" > dup.json
refuses 'duplicate key "human"' dup.json
echo "{\"human\": [$ok], \"samples\": [[$ok], [$ok]], \"tau\": 3}" > extra.json
refuses 'unknown field "tau"' extra.json
refuses "/dev/zero: longer than the 16 MiB" /dev/zero
mkdir adir
refuses "adir: is a directory" adir
refuses "nowhere.json: cannot open: No such file" nowhere.json
/usr/bin/python3 -c "
import json
ok = [0, 0, 0, 1, 0, 0, 0, 0.5]
json.dump({'human': [ok], 'samples': [[ok]] * 257}, open('n257.json', 'w'))
json.dump({'human': [ok] * 257, 'samples': [[ok] * 257] * 2}, open('t257.json', 'w'))
json.dump({'human': [ok] * 256, 'samples': [[ok] * 256] * 256}, open('largest.json', 'w'))
open('deep.json', 'w').write('[' * 100000 + ']' * 100000)
"
refuses "samples: has 257 chunks, at most N = 256" n257.json
refuses "human: has 257 actions, at most T = 256" t257.json
refuses "nested deeper than 64 levels" deep.json
# Standard input is bounded too.
( ulimit -v 2000000; head -c 20000000 /dev/zero | timeout 20 "$bin" score energy --input - ) \
  >out.txt 2>err.txt
rc=$?
[ $rc -eq 2 ] && grep -qF "longer than the 16 MiB" err.txt || fail "stdin: exit $rc: $(cat err.txt)"
# The largest accepted input (N = T = 256) is scored, within the time limit.
start=$(date +%s%N)
timeout 20 "$bin" score energy --input largest.json >out.txt 2>err.txt || fail "largest: $(cat err.txt)"
grep -q '"energy_score":0.0' out.txt || fail "largest: $(head -c 200 out.txt)"
echo "largest input (N = T = 256) scored in $(( ($(date +%s%N) - start) / 1000000 )) ms"
[ $failed = 0 ] || exit 1
echo "score energy refusals OK"
