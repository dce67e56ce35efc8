#!/usr/bin/python3
"""Acceptance figures of the reference models, from `hilumi score episode` JSON.

Checks: Spearman(f(o_0, o_t), t/(L-1)) >= 0.8 over the held-out base episodes;
median ES in-distribution <= 0.5 x median ES on OOD episodes (the policy detector
responds to OOD states); median A_t on OOD episodes <= 0.5 x median A_t
in-distribution (the advantage detector responds too). Spearman's rho is computed
here from scratch (average ranks for ties, then Pearson on the ranks),
independent of the C++ code. Writes figures.json.
usage: reference_figures.py WORK_DIR
"""
import glob
import json
import os
import sys

import numpy as np


def ranks(x):
    x = np.asarray(x, dtype=float)
    order = np.argsort(x, kind="mergesort")
    r = np.empty(len(x))
    i = 0
    while i < len(x):
        j = i
        while j + 1 < len(x) and x[order[j + 1]] == x[order[i]]:
            j += 1
        r[order[i:j + 1]] = (i + j) / 2.0
        i = j + 1
    return r


def spearman(a, b):
    ra, rb = ranks(a), ranks(b)
    return float(np.corrcoef(ra, rb)[0, 1])


def load(work, prefix):
    docs = [json.load(open(p)) for p in sorted(glob.glob(os.path.join(work, prefix + "*.json")))]
    if not docs:
        sys.exit(f"no score files {prefix}*")
    return docs


work = sys.argv[1]
base = load(work, "scores_heldout_base_")
ood = load(work, "scores_heldout_ood_")
pred, true = [], []
for d in base:
    n = d["frames"]
    for f in d["per_frame"]:
        pred.append(f["progress_from_start"])
        true.append(f["frame"] / (n - 1))
rho = spearman(pred, true)
es_in = [f["energy_score"] for d in base for f in d["per_frame"] if f["energy_score"] is not None]
es_ood = [f["energy_score"] for d in ood for f in d["per_frame"] if f["energy_score"] is not None]
med_in, med_ood = float(np.median(es_in)), float(np.median(es_ood))
ratio = med_in / med_ood
adv_in = [f["advantage"] for d in base for f in d["per_frame"] if f["advantage"] is not None]
adv_ood = [f["advantage"] for d in ood for f in d["per_frame"] if f["advantage"] is not None]
adv_med_in, adv_med_ood = float(np.median(adv_in)), float(np.median(adv_ood))
adv_ratio = adv_med_ood / adv_med_in
print(f"advantage: Spearman(f(o_0,o_t), t/(L-1)) = {rho:.4f} over {len(pred)} frames of "
      f"{len(base)} held-out base episodes (goal >= 0.8)")
print(f"policy ES: median {med_in:.4f} in-distribution ({len(es_in)} frames) vs {med_ood:.4f} "
      f"OOD ({len(es_ood)} frames): ratio {ratio:.3f} (goal <= 0.5)")
print(f"advantage A_t: median {adv_med_in:.4f} in-distribution ({len(adv_in)} frames) vs "
      f"{adv_med_ood:.4f} OOD ({len(adv_ood)} frames): ratio {adv_ratio:.3f} (goal <= 0.5)")
failures = []
if not rho >= 0.8:
    failures.append(f"Spearman {rho:.4f} < 0.8")
if not ratio <= 0.5:
    failures.append(f"ES ratio {ratio:.3f} > 0.5")
if not (adv_med_in > 0 and adv_ratio <= 0.5):
    failures.append(f"A_t ratio {adv_ratio:.3f} > 0.5 (or in-distribution median <= 0)")
json.dump({"spearman": rho, "es_median_in": med_in, "es_median_ood": med_ood,
           "es_ratio": ratio, "advantage_median_in": adv_med_in,
           "advantage_median_ood": adv_med_ood, "advantage_ratio": adv_ratio},
          open(os.path.join(work, "figures.json"), "w"), indent=1)
for failure in failures:
    print("FAIL:", failure)
sys.exit(1 if failures else 0)
