#!/usr/bin/env bash
# Bad inputs to the data commands get a clear message and exit 2, and nothing
# recorded is overwritten.
# usage: check_data_refusals.sh HILUMI_BINARY WORK_DIR
set -u
bin=$1
work=$2
rm -rf "$work" && mkdir -p "$work" && cd "$work" || exit 1
expect() {  # expect CODE PATTERN -- command...
  local code=$1 pattern=$2
  shift 3
  "$@" >out.txt 2>err.txt
  local rc=$?
  [ $rc -eq "$code" ] || { echo "'$*' exited $rc, expected $code: $(cat err.txt)"; exit 1; }
  grep -q -- "$pattern" err.txt out.txt || { echo "'$*' did not say '$pattern': $(cat err.txt)"; exit 1; }
}
"$bin" sim demos --count 2 --out d 2>/dev/null || { echo "sim demos failed"; exit 1; }
before=$(sha256sum d/manifest.json)
expect 2 "refusing to overwrite" -- "$bin" sim demos --count 1 --out d
[ "$before" = "$(sha256sum d/manifest.json)" ] || { echo "dataset was modified"; exit 1; }
expect 2 "--situations" -- "$bin" sim demos --count 1 --out e --situations lava
expect 2 "noise" -- "$bin" sim demos --count 1 --out e --noise 3
expect 2 "advantage or policy" -- "$bin" sim segments --count 1 --out s --stream base
expect 0 "OK, 2 episodes" -- "$bin" dataset check d
expect 2 "not a directory" -- "$bin" dataset check nowhere
"$bin" train-reference advantage --data d --out adv.hlm --steps 50 2>/dev/null || { echo "train failed"; exit 1; }
expect 2 "exists; pass --force" -- "$bin" train-reference advantage --data d --out adv.hlm
expect 2 "exactly one of --advantage" -- "$bin" train-reference policy --data d --out p.hlm
expect 2 "expected a policy model" -- "$bin" sim eval --policy adv.hlm --episodes 1
# A flipped byte in a model file is a checksum error, not a crash.
cp adv.hlm bad.hlm
printf '\x00' | dd of=bad.hlm bs=1 seek=200 conv=notrunc 2>/dev/null
expect 2 "SHA-256 mismatch" -- "$bin" train-reference policy --data d --advantage bad.hlm --out p.hlm
# A changed episode file after indexing is refused for training.
printf 'x' >> d/episode_000001.hdf5
expect 2 "does not match" -- "$bin" train-reference advantage --data d --out adv2.hlm
expect 1 "SHA-256" -- "$bin" dataset check d
echo "data command refusals OK"
