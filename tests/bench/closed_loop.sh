#!/usr/bin/env bash
# The closed-loop figures of docs/reference-models.md, from scratch: base data, advantage
# model, three base policies, one round of corrective policy segments, and a reference
# policy trained on full perturbed demonstrations; every policy evaluated with `sim eval`.
# Prints one line per evaluation: policy, scenes, success rate, task progress.
# usage: tests/bench/closed_loop.sh HILUMI_BINARY WORK_DIR      (under 5 min on 2 cores)
set -euo pipefail
bin=$1
work=$2
rm -rf "$work" && mkdir -p "$work" && cd "$work"
q() { "$@" 2>/dev/null >/dev/null; }
q "$bin" sim demos --count 100 --seed 5 --out D0
q "$bin" train-reference advantage --data D0 --out adv0.hlm
q "$bin" train-reference policy --data D0 --plain-bc --out bc.hlm
q "$bin" train-reference policy --data D0 --advantage adv0.hlm --other-label-weight 0 --out hard.hlm
q "$bin" train-reference policy --data D0 --advantage adv0.hlm --out acbc.hlm
# One round: 120 corrective policy segments on perturbed scenes, indexed with the base data.
q "$bin" sim segments --count 120 --seed 21 --stream policy --round 1 --situations perturbed \
  --out r1_policy
q "$bin" train-reference policy --data r1_policy --history D0 --advantage adv0.hlm \
  --init acbc.hlm --out acbc_r1.hlm
# Reference point: plain BC on 100 full demonstrations of perturbed scenes.
q "$bin" sim demos --count 100 --seed 31 --situations perturbed --out Dp
q "$bin" train-reference policy --data Dp --plain-bc --out bc_perturbed.hlm
evaluate() {  # evaluate POLICY EPISODES SEED SITUATIONS
  "$bin" sim eval --policy "$1.hlm" --episodes "$2" --seed "$3" --situations "$4" --json \
    2>/dev/null > "eval_$1_$3_$4.json"
  /usr/bin/python3 -c "
import json; d = json.load(open('eval_$1_$3_$4.json'))
print(f\"$1  $4 seed $3 ($2): success {d['success_rate']:.0%}, progress {d['task_progress']:.2f}\")"
}
for p in bc hard acbc; do
  evaluate "$p" 30 1 base
  evaluate "$p" 30 2 base
  evaluate "$p" 30 1 perturbed
done
evaluate acbc_r1 20 1 base
evaluate acbc_r1 20 1 perturbed
evaluate bc_perturbed 20 1 perturbed
echo "segments: $(/usr/bin/python3 -c "import json; print(json.load(open('r1_policy/manifest.json'))['total_frames'])") frames"
