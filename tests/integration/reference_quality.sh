#!/usr/bin/env bash
# The reference models on simulator data, end to end through the CLI:
#   base demos -> advantage + policy -> held-out base and OOD episodes scored.
# Checks, in Python from the score JSON (reference_figures.py): Spearman(f(o_0, o_t),
# t/(L-1)) >= 0.8 on held-out base episodes, median ES(in-distribution) <= 0.5 * median
# ES(OOD), and median A_t(OOD) <= 0.5 * median A_t(in-distribution).
# Recomputes every frame's ES of one base and one OOD episode with numpy and derives the
# trigger onsets from it (check_episode_scores.py); the OOD episode must trigger.
# `score calibrate`'s tau_P is numpy.quantile of the held-out base ES (check_tau_p.py).
# Determinism: the same commands and seeds, run again in another directory, give the
# same bytes for every dataset file, the advantage model and the policy (cmp).
# usage: reference_quality.sh HILUMI_BINARY WORK_DIR
set -euo pipefail
bin=$1
work=$2
here=$(cd "$(dirname "$0")" && pwd)
rm -rf "$work" && mkdir -p "$work" && cd "$work"

# Everything that must repeat byte for byte; run in a directory of its own.
make_models() {
  "$bin" sim demos --count 40 --seed 11 --out train 2>/dev/null >/dev/null
  "$bin" train-reference advantage --data train --out adv.hlm --json 2>/dev/null > adv.json
  "$bin" train-reference policy --data train --advantage adv.hlm --out pol.hlm --json \
    2>/dev/null > pol.json
}
make_models
"$bin" sim demos --count 6 --seed 12 --out heldout_base 2>/dev/null
"$bin" sim demos --count 6 --seed 13 --situations ood --out heldout_ood 2>/dev/null
for set in heldout_base heldout_ood; do
  for f in "$set"/episode_*.hdf5; do
    "$bin" score episode "$f" --policy pol.hlm --advantage adv.hlm \
      --out "scores_${set}_$(basename "$f" .hdf5)" --json > /dev/null
  done
done
/usr/bin/python3 "$here/reference_figures.py" "$work"

# tau_P from the held-out base episodes, against numpy.quantile of the ES values `score
# episode` gave for the same frames (same seed), and how it splits frames it was not
# computed from: a second held-out base set (seed 14) and the OOD episodes.
"$bin" score calibrate --policy pol.hlm --data heldout_base --json 2>/dev/null > tau_p.json
"$bin" sim demos --count 4 --seed 14 --out fresh_base 2>/dev/null
for f in fresh_base/episode_*.hdf5; do
  "$bin" score episode "$f" --policy pol.hlm --advantage adv.hlm \
    --out "scores_fresh_base_$(basename "$f" .hdf5)" --json > /dev/null
done
/usr/bin/python3 "$here/check_tau_p.py" "$work"

# The ES values themselves, recomputed in numpy from the episode file and the drawn samples,
# at the simulator-scale threshold so that triggers fire in the OOD episode.
for f in heldout_base/episode_000000.hdf5 heldout_ood/episode_000000.hdf5; do
  out="audit_$(dirname "$f")"
  "$bin" score episode "$f" --policy pol.hlm --advantage adv.hlm --tau-p 0.1 --with-samples \
    --out "$out" --json > /dev/null
  expect=()
  [ "$(dirname "$f")" = heldout_ood ] && expect=(--expect-policy-onset)
  /usr/bin/python3 "$here/check_episode_scores.py" "$f" "$out.json" "$out.csv" "${expect[@]}"
done

# Determinism: the same commands again, in their own directory, give the same bytes.
mkdir again
(cd again && make_models)
for f in train/* adv.hlm pol.hlm; do
  cmp "$f" "again/$f" || { echo "determinism: $f differs between two identical runs"; exit 1; }
done
echo "determinism: $(ls train | wc -l) dataset files, adv.hlm and pol.hlm byte-identical" \
     "across two runs"
