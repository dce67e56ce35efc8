#!/usr/bin/python3
"""Checks `hilumi score calibrate` against numpy.

tau_P must be numpy.quantile (linear, its default) of the Energy Scores that
`hilumi score episode` computed for the same held-out base frames with the same
seed, read from its JSON; the frame count, median and maximum must agree too.
Then on frames it was not computed from: on a second held-out base set (seed 14)
at most 5 % of the frames may exceed it (1 - quantile = 1 % is expected), and on
the OOD episodes at least half must (the trigger separates the two).
Writes tau_p_figures.json. usage: check_tau_p.py WORK_DIR
"""
import glob
import json
import os
import sys

import numpy as np

work = sys.argv[1]
cal = json.load(open(os.path.join(work, "tau_p.json")))
if len(cal["tasks"]) != 1:
    sys.exit(f"expected one task, got {cal['tasks']}")
task = cal["tasks"][0]


def es_values(prefix):
    paths = sorted(glob.glob(os.path.join(work, prefix + "*.json")))
    if not paths:
        sys.exit(f"no score files {prefix}*")
    return [f["energy_score"] for p in paths for f in json.load(open(p))["per_frame"]
            if f["energy_score"] is not None]


base = np.array(es_values("scores_heldout_base_"))
ood = np.array(es_values("scores_heldout_ood_"))
fresh = np.array(es_values("scores_fresh_base_"))
q = cal["quantile"]
want = float(np.quantile(base, q))
problems = []
if task["frames"] != len(base):
    problems.append(f"frames: calibrate {task['frames']}, score episode {len(base)}")
for name, got, ref in [("tau_p", task["tau_p"], want),
                       ("median_es", task["median_es"], float(np.median(base))),
                       ("max_es", task["max_es"], float(base.max()))]:
    if abs(got - ref) > 1e-12 * max(1.0, abs(ref)):
        problems.append(f"{name}: calibrate {got!r}, numpy {ref!r}")
tau = task["tau_p"]
above_fresh = float(np.mean(fresh > tau))
above_ood = float(np.mean(ood > tau))
figures = {"tau_p": tau, "quantile": q, "base_frames": len(base), "fresh_base_frames": len(fresh),
           "ood_frames": len(ood), "fresh_base_share_above": above_fresh,
           "ood_share_above": above_ood}
json.dump(figures, open(os.path.join(work, "tau_p_figures.json"), "w"), indent=2)
print(f"tau_P = {tau:.4f} (the {q} quantile of {len(base)} held-out base frames, numpy agrees); "
      f"frames above it: other base {above_fresh:.3f} of {len(fresh)}, "
      f"OOD {above_ood:.3f} of {len(ood)}")
if above_fresh > 0.05:
    problems.append(f"{above_fresh:.3f} of the other base frames above tau_P, expected <= 0.05")
if above_ood < 0.5:
    problems.append(f"only {above_ood:.3f} of OOD frames above tau_P, expected at least 0.5")
if problems:
    sys.exit("tau_P calibration: " + "; ".join(problems))
