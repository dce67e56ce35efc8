#!/usr/bin/env bash
# `hilumi demo` end to end with small settings (1 round, B = 60, SFT arm), then its output
# checked by check_demo.py against the files the processes wrote; a directory that is not a
# demo's is refused; a failed second seed leaves seed 1's report marked incomplete.
# Domain 136.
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
# A seed after the first that fails leaves the report of the seeds before it, marked
# incomplete: seed 2's directory is made a plain file once seed 1 has begun, so seed 2
# cannot write its base data.
"$bin" demo --out partial --rounds 1 --budget 60 --base-demos 8 --eval-episodes 1 --seeds 2 \
  --domain 136 > partial.log 2>&1 &
demo_pid=$!
for _ in $(seq 1 600); do [ -d partial/seed-1 ] && break; sleep 0.1; done
[ -d partial/seed-1 ] || { kill $demo_pid; cat partial.log; echo "FAIL: seed 1 never began"; exit 1; }
touch partial/seed-2
if wait $demo_pid; then
  cat partial.log; echo "FAIL: the demo succeeded though seed 2 could not run"; exit 1
fi
grep -q "seed 2 failed; the report of seed 1 is in partial/report.json, marked incomplete" \
  partial.log || { tail -20 partial.log; exit 1; }
grep -q "INCOMPLETE: seed 2 failed" partial.log || { tail -20 partial.log; exit 1; }
/usr/bin/python3 - partial <<'PY'
import json, os, sys
out = sys.argv[1]
r = json.load(open(os.path.join(out, "report.json")))
assert [s["seed"] for s in r["seeds"]] == [1], r["seeds"]
assert len(r["seeds"][0]["rounds"]) == 2, "seed 1: rounds 0 and 1"
assert r["incomplete"]["failed_seed"] == 2 and r["incomplete"]["seeds_requested"] == 2, r["incomplete"]
assert "seed 2" in r["incomplete"]["error"], r["incomplete"]
assert r["summary"]["rounds"][1]["hil_tps"]["seeds"] == 1
assert "INCOMPLETE: seed 2" in open(os.path.join(out, "index.html")).read()
PY
echo "ok"
