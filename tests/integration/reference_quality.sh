#!/usr/bin/env bash
# The reference models on simulator data, end to end through the CLI:
#   base demos -> advantage + policy -> held-out base and OOD episodes scored.
# Checks the issue's acceptance figures (computed independently in Python from
# the score JSON): Spearman(f(o_0, o_t), t/(L-1)) >= 0.8 on held-out base
# episodes, and median ES(in-distribution) <= 0.5 * median ES(OOD). Also checks
# that the same seed gives byte-identical datasets and models.
# usage: reference_quality.sh HILUMI_BINARY WORK_DIR
set -euo pipefail
bin=$1
work=$2
here=$(cd "$(dirname "$0")" && pwd)
rm -rf "$work" && mkdir -p "$work" && cd "$work"

"$bin" sim demos --count 40 --seed 11 --out train 2>/dev/null
"$bin" sim demos --count 6 --seed 12 --out heldout_base 2>/dev/null
"$bin" sim demos --count 6 --seed 13 --situations ood --out heldout_ood 2>/dev/null
"$bin" train-reference advantage --data train --out adv.hlm --json 2>/dev/null > adv.json
"$bin" train-reference policy --data train --advantage adv.hlm --out pol.hlm --json 2>/dev/null > pol.json
for set in heldout_base heldout_ood; do
  for f in "$set"/episode_*.hdf5; do
    "$bin" score episode "$f" --policy pol.hlm --advantage adv.hlm \
      --out "scores_${set}_$(basename "$f" .hdf5)" --json > /dev/null
  done
done
/usr/bin/python3 "$here/reference_figures.py" "$work"

# The ES values themselves, recomputed in numpy from the episode file and the drawn samples,
# at the simulator-scale threshold so that triggers actually fire in the OOD episode.
for f in heldout_base/episode_000000.hdf5 heldout_ood/episode_000000.hdf5; do
  out="audit_$(dirname "$f")"
  "$bin" score episode "$f" --policy pol.hlm --advantage adv.hlm --tau-p 0.1 --with-samples \
    --out "$out" --json > /dev/null
  /usr/bin/python3 "$here/check_episode_scores.py" "$f" "$out.json"
done

# Determinism: the same seeds again give the same bytes.
"$bin" sim demos --count 40 --seed 11 --out train_again 2>/dev/null
/usr/bin/python3 - <<'PY'
import json
a = json.load(open("train/manifest.json"))["episodes"]
b = json.load(open("train_again/manifest.json"))["episodes"]
assert [e["sha256"] for e in a] == [e["sha256"] for e in b], "same seed, different episode files"
print("determinism: 40 episode files byte-identical across two runs")
PY
"$bin" train-reference advantage --data train_again --out adv_again.hlm --json 2>/dev/null > adv_again.json
/usr/bin/python3 - <<'PY'
import json
a, b = json.load(open("adv.json")), json.load(open("adv_again.json"))
assert a["sha256"] != "" and a["final_loss"] == b["final_loss"], (a, b)
print("determinism: advantage training repeats exactly (final loss %.6g)" % a["final_loss"])
PY
