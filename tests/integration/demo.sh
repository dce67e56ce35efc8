#!/usr/bin/env bash
# `hilumi demo` end to end with small settings (1 round, B = 60, SFT arm), then its output
# checked by check_demo.py against the files the processes wrote. Domain 136.
set -eu
bin=$1
work=$2
here=$(cd "$(dirname "$0")" && pwd)
rm -rf "$work"
mkdir -p "$work"
cd "$work"
"$bin" demo --out out --rounds 1 --budget 60 --base-demos 8 --eval-episodes 2 --compare-sft \
  --domain 136 > demo.log 2>&1 || { tail -40 demo.log; for f in out/seed-1/logs/*.log; do echo "== $f"; tail -20 "$f"; done; exit 1; }
tail -8 demo.log
/usr/bin/python3 "$here/check_demo.py" out 1 60 1
# A directory that is not an earlier demo's is refused and left as it was.
mkdir -p other && touch other/keep
if "$bin" demo --out other --rounds 1 --budget 60 --domain 136 > refused.log 2>&1; then
  echo "FAIL: demo ran into a directory that is not a demo's"; exit 1
fi
grep -q "not an earlier demo's directory" refused.log || { cat refused.log; exit 1; }
[ -f other/keep ] || { echo "FAIL: the refused directory was touched"; exit 1; }
echo "ok"
