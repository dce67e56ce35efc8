#!/usr/bin/env bash
# `hilumi --help` lists every subcommand of the design; unbuilt ones exit 2
# and print nothing on stdout (no fake output).
set -u
bin=$1
help=$("$bin" --help) || { echo "--help failed"; exit 1; }
for sub in demo station serve coordinator admin trainer-bridge loadtest score sim; do
  grep -q "^  $sub" <<<"$help" || { echo "--help does not list '$sub'"; exit 1; }
done
for sub in demo station serve coordinator admin trainer-bridge loadtest; do
  out=$("$bin" "$sub" 2>/dev/null); rc=$?
  [ $rc -eq 2 ] || { echo "'hilumi $sub' exited $rc, expected 2"; exit 1; }
  [ -z "$out" ] || { echo "'hilumi $sub' printed on stdout: $out"; exit 1; }
done
echo '{"human": [[0,0,0,1,0,0,0,0]], "samples": [[[0,0,0,1,0,0,0,0]]]}' > /tmp/hilumi_one_sample.json
"$bin" score energy --input /tmp/hilumi_one_sample.json 2>/tmp/hilumi_err.txt; rc=$?
[ $rc -eq 2 ] || { echo "N = 1 exited $rc, expected 2"; exit 1; }
grep -q "N >= 2" /tmp/hilumi_err.txt || { echo "N = 1 error does not explain: $(cat /tmp/hilumi_err.txt)"; exit 1; }
echo "help and refusals OK"
