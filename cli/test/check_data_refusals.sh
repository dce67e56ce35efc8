#!/usr/bin/env bash
# Bad inputs to the data commands get a clear message and a non-zero exit (never a crash),
# nothing recorded is overwritten, `dataset check` lists every defect in one run, and the
# tau_A calibration is carried to later rounds.
# KEEP_GOING=1 runs every check and reports all failures (used against an old binary).
# usage: check_data_refusals.sh HILUMI_BINARY WORK_DIR
set -u
bin=$1
work=$2
src=$(cd "$(dirname "$0")/../.." && pwd)
rm -rf "$work" && mkdir -p "$work" && cd "$work" || exit 1
failed=0
fail() {
  echo "FAIL: $*"
  failed=1
  [ "${KEEP_GOING:-0}" = 1 ] || exit 1
}
expect() {  # expect CODE PATTERN -- command...
  local code=$1 pattern=$2
  shift 3
  "$@" >out.txt 2>err.txt
  local rc=$?
  [ $rc -eq "$code" ] || { fail "'$*' exited $rc, expected $code: $(head -c 400 err.txt)"; return; }
  grep -q -- "$pattern" err.txt out.txt || fail "'$*' did not say '$pattern': $(head -c 400 err.txt)"
}
py=/usr/bin/python3
"$bin" sim demos --count 2 --out d 2>/dev/null || fail "sim demos failed"
before=$(sha256sum d/manifest.json)
expect 2 "refusing to overwrite" -- "$bin" sim demos --count 1 --out d
[ "$before" = "$(sha256sum d/manifest.json)" ] || fail "dataset was modified"
# A directory with unrelated files is not "new or empty" either.
mkdir u && echo hello > u/notes.txt
expect 2 "is not empty (notes.txt)" -- "$bin" sim demos --count 1 --out u
[ "$(ls u)" = notes.txt ] || fail "sim demos wrote into a non-empty directory: $(ls u)"
expect 2 "--situations" -- "$bin" sim demos --count 1 --out e --situations lava
expect 2 "noise" -- "$bin" sim demos --count 1 --out e --noise 3
expect 2 "advantage or policy" -- "$bin" sim segments --count 1 --out s --stream base
expect 0 "OK, 2 episodes" -- "$bin" dataset check d
expect 2 "not a directory" -- "$bin" dataset check nowhere

# dataset check lists every defect in one run, even when the manifest's total is wrong.
cp -r d all
$py - <<'PY'
import json
m = json.load(open("all/manifest.json"))
m["total_frames"] += 1
json.dump(m, open("all/manifest.json", "w"))
PY
rm all/episode_000000.hdf5
printf 'x' >> all/episode_000001.hdf5
echo hello > all/notes.txt
expect 1 "total_frames" -- "$bin" dataset check all
for pattern in "episode_000000.hdf5: listed in the manifest but missing" \
               "episode_000001.hdf5: SHA-256" "notes.txt: does not belong in a dataset" \
               "4 defect(s)"; do
  grep -qF -- "$pattern" out.txt || fail "dataset check all did not list '$pattern': $(cat out.txt)"
done

# Corrupt JPEG data is a defect in the JSON, and nothing is printed on stderr.
mkdir j && cp d/episode_000000.hdf5 j/
$py - <<'PY'
import h5py
with h5py.File("j/episode_000000.hdf5", "r+") as f:
    rows, sizes = f["/observations/images/wrist"], f["/observations/image_sizes/wrist"]
    n = int(sizes[3])
    jpeg = bytes(rows[3][:n])
    bad = jpeg[:-2] + b"\x11" * 10 + jpeg[-2:]  # junk before the end-of-image marker
    assert len(bad) <= rows.shape[1]
    row = rows[3]
    row[:len(bad)] = list(bad)
    rows[3] = row
    sizes[3] = len(bad)
PY
"$bin" dataset index j >/dev/null 2>&1
"$bin" dataset check j --json >out.txt 2>err.txt; rc=$?
[ $rc -eq 1 ] || fail "dataset check j --json exited $rc, expected 1"
[ ! -s err.txt ] || fail "dataset check --json printed on stderr: $(cat err.txt)"
$py -c "
import json, sys
doc = json.load(open('out.txt'))
want = 'episode_000000.hdf5: /observations/images/wrist[3]: decodes only with a warning: Corrupt JPEG'
sys.exit(0 if not doc['ok'] and any(d.startswith(want) for d in doc['defects']) else 1)
" || fail "corrupt JPEG not listed in the JSON: $(cat out.txt)"

# A manifest that is not a regular file (here a FIFO that answers differently each time it is
# read) is a defect; the check reads it at most once and never dereferences a failed read.
mkdir fifo && cp d/episode_*.hdf5 fifo/ && mkfifo fifo/manifest.json
( timeout 10 sh -c 'cat d/manifest.json > fifo/manifest.json; sleep 1
                   echo "not json" > fifo/manifest.json' 2>/dev/null & )
timeout 20 "$bin" dataset check fifo >out.txt 2>err.txt; rc=$?
[ $rc -eq 1 ] || fail "dataset check with a FIFO manifest exited $rc, expected 1: $(cat err.txt)"
grep -q "manifest.json: missing or not a regular file" out.txt ||
  fail "FIFO manifest not reported: $(cat out.txt)"

# A file on which libhdf5 itself crashes (found by tests/fuzz) is a defect, not a crash.
mkdir h5crash && cp "$src/tests/fuzz/regressions/episode/libhdf5_h5hg_read_memcpy_overlap.hdf5" \
  h5crash/episode_000000.hdf5
expect 1 "episode_000000.hdf5: HDF5 crashed reading it" -- "$bin" dataset check h5crash
# A 23 KB file whose string attribute claims 3.9 GB: libhdf5's allocation fails in the reader
# (the old reader spent 41 s and 7.6 GB of memory on it), within 20 s.
mkdir h5huge && cp "$src/tests/fuzz/regressions/episode/libhdf5_h5t_conv_vlen_huge_malloc.hdf5" \
  h5huge/episode_000000.hdf5
expect 1 "@site: attribute site: read failed" -- timeout 20 "$bin" dataset check h5huge

"$bin" train-reference advantage --data d --out adv.hlm --steps 50 >adv.txt 2>/dev/null ||
  fail "train failed"
grep -q "tau_A calibration, task 'stack the red cube on the blue cube'" adv.txt ||
  fail "round-0 calibration not printed: $(cat adv.txt)"
expect 2 "exists; pass --force" -- "$bin" train-reference advantage --data d --out adv.hlm
expect 2 "exactly one of --advantage" -- "$bin" train-reference policy --data d --out p.hlm
expect 2 "expected a policy model" -- "$bin" sim eval --policy adv.hlm --episodes 1
# A flipped byte in a model file is a checksum error, not a crash.
cp adv.hlm bad.hlm
printf '\x00' | dd of=bad.hlm bs=1 seek=200 conv=notrunc 2>/dev/null
expect 2 "SHA-256 mismatch" -- "$bin" train-reference policy --data d --advantage bad.hlm --out p.hlm

# Round 1: a model trained with --init and --history carries the round-0 calibration, and
# score episode uses it without --tau-a.
"$bin" sim segments --count 2 --seed 3 --stream advantage --round 1 --out r1 2>/dev/null >/dev/null
"$bin" train-reference advantage --data r1 --history d --init adv.hlm --out adv1.hlm --steps 20 \
  >adv1.txt 2>/dev/null || fail "round-1 training failed"
grep -q "tau_A calibration (carried from --init)" adv1.txt ||
  fail "round-1 model does not carry the calibration: $(cat adv1.txt)"
[ "$(grep -o 'tau_A = kappa_0/2 = [0-9.]*' adv.txt)" = "$(grep -o 'tau_A = kappa_0/2 = [0-9.]*' adv1.txt)" ] ||
  fail "round-1 tau_A differs from round 0"
"$bin" train-reference policy --data d --advantage adv1.hlm --out p1.hlm >/dev/null 2>&1 ||
  fail "policy training failed"
expect 0 "from the advantage model's calibration for this task" -- \
  "$bin" score episode d/episode_000000.hdf5 --policy p1.hlm --advantage adv1.hlm --out s1
# tau_A holds only at the K it was calibrated at: another K needs --tau-a.
k=$(grep -o ' K=[0-9]* pairs' adv.txt | head -1 | grep -o '[0-9]*')
[ -n "$k" ] || fail "no calibration K in: $(cat adv.txt)"
expect 2 "calibrated at" -- \
  "$bin" score episode d/episode_000000.hdf5 --policy p1.hlm --advantage adv1.hlm --out s3 \
  --horizon-k $((k + 1))
expect 0 "from --tau-a" -- \
  "$bin" score episode d/episode_000000.hdf5 --policy p1.hlm --advantage adv1.hlm --out s4 \
  --horizon-k $((k + 1)) --tau-a 0.2
expect 2 "carried over" -- "$bin" train-reference advantage --data r1 --history d --init adv.hlm \
  --out adv2.hlm --eta 0.5

# A correctly checksummed model whose calibration is malformed is refused, not a crash.
$py - <<'PY'
import hashlib, json, struct
data = open("adv1.hlm", "rb").read()
n = struct.unpack("<Q", data[8:16])[0]
header = json.loads(data[16:16 + n])
del header["calibration"]["tasks"][0]["tau_a"]
text = json.dumps(header).encode()
body = data[:8] + struct.pack("<Q", len(text)) + text + data[16 + n:-64]
open("badcal.hlm", "wb").write(body + hashlib.sha256(body).hexdigest().encode())
PY
expect 2 "calibration: tasks\[0\].tau_a" -- \
  "$bin" score episode d/episode_000000.hdf5 --policy p1.hlm --advantage badcal.hlm --out s2

# score calibrate: its flags are checked, an advantage model is not a policy, data with no
# base episode gives no tau_P, and good input prints one per task.
expect 2 "quantile must be in (0, 1)" -- "$bin" score calibrate --policy p1.hlm --data d --quantile 1
expect 2 "samples must be in 2" -- "$bin" score calibrate --policy p1.hlm --data d --samples 1
expect 2 "expected a policy model" -- "$bin" score calibrate --policy adv1.hlm --data d
expect 2 "no base episodes" -- "$bin" score calibrate --policy p1.hlm --data r1
expect 2 "is given twice" -- "$bin" score calibrate --policy p1.hlm --data d --data ./d
expect 0 "task 'stack the red cube on the blue cube'.*tau_P = " -- "$bin" score calibrate --policy p1.hlm --data d --stride 5

# A changed episode file after indexing is refused for training, and the progress lines
# printed before the refusal show plausible rates (feature extraction cannot exceed 10^5/s).
printf 'x' >> d/episode_000001.hdf5
expect 2 "does not match" -- "$bin" train-reference advantage --data d --out adv3.hlm
rates=$(grep -o '([0-9.]*/s)' err.txt | tr -d '(/s)')
for rate in $rates; do
  $py -c "import sys; sys.exit(0 if float('$rate') <= 1e5 else 1)" ||
    fail "implausible progress rate $rate/s: $(cat err.txt)"
done
expect 1 "SHA-256" -- "$bin" dataset check d
[ $failed = 0 ] || exit 1
echo "data command refusals OK"
