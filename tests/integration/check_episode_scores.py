#!/usr/bin/python3
"""Recomputes `hilumi score episode --with-samples` from its inputs, independently.

For every frame with an Energy Score, the human chunk is read from the episode
file (/action[t .. t+T-1], h5py) and the N policy chunks from the JSON; ES is
recomputed with tests/pyref/hilumi_reference.py and must agree to 1e-12 (the
figure docs/reference-models.md gives). The policy trigger flags and onsets are
then derived from the recomputed ES (ES > tau_P) and must equal hilumi's. The
advantage model is opaque to Python, so its flags are checked against the
reported A_t (A_t < tau_A) and its onsets against those flags.
The CSV must carry exactly the file's timestamps and the JSON's scores.
With --expect-policy-onset, at least one policy onset must occur.

usage: check_episode_scores.py EPISODE.hdf5 SCORES.json SCORES.csv [--expect-policy-onset]
"""
import csv
import json
import os
import sys

import h5py
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "pyref"))
from hilumi_reference import energy_score  # noqa: E402

TOLERANCE = 1e-12


def onsets_of(flags):
    out, was = [], False
    for t, flag in flags:
        if flag and not was:
            out.append(t)
        was = flag
    return out


def main():
    episode, scores = sys.argv[1], json.load(open(sys.argv[2]))
    rows = list(csv.DictReader(open(sys.argv[3])))
    expect_onset = "--expect-policy-onset" in sys.argv[4:]
    with h5py.File(episode, "r") as f:
        actions = f["/action"][:].astype(np.float64)
        stamps = f["/timestamp"][:]
    t_len, tau_p, tau_a = scores["chunk_length"], scores["tau_p"], scores["tau_a"]
    worst, checked = 0.0, 0
    policy_flags, advantage_flags = [], []
    for fr in scores["per_frame"]:
        t = fr["frame"]
        es = fr["energy_score"]
        mine = None
        if es is not None:
            samples = [np.array(c, dtype=np.float64) for c in fr["samples"]]
            if len(samples) != scores["samples"] or any(c.shape != (t_len, 8) for c in samples):
                sys.exit(f"frame {t}: samples are not N x T x 8")
            mine = energy_score(samples, actions[t:t + t_len])
            worst = max(worst, abs(mine - es))
            checked += 1
        elif t + t_len <= len(actions):
            sys.exit(f"frame {t}: ES missing although t + T <= L")
        if mine is None:
            expected = False
        elif abs(mine - tau_p) <= TOLERANCE:
            expected = fr["policy_triggered"]  # within rounding of the threshold: either is right
        else:
            expected = mine > tau_p
        if fr["policy_triggered"] != expected:
            sys.exit(f"frame {t}: policy_triggered is {fr['policy_triggered']}, but the "
                     f"recomputed ES {mine} against tau_P {tau_p} says {expected}")
        policy_flags.append((t, expected))
        a = fr["advantage"]
        adv_trig = a is not None and a < tau_a
        if adv_trig != fr["advantage_triggered"]:
            sys.exit(f"frame {t}: advantage_triggered disagrees with A {a} < {tau_a}")
        advantage_flags.append((t, adv_trig))
        row = rows[t]
        if int(row["frame"]) != t or float(row["timestamp"]) != stamps[t]:
            sys.exit(f"frame {t}: CSV timestamp {row['timestamp']} is not the file's {stamps[t]!r}")
        if es is not None and float(row["energy_score"]) != es:
            sys.exit(f"frame {t}: CSV energy_score {row['energy_score']} is not the JSON's {es!r}")
    if worst > TOLERANCE:
        sys.exit(f"ES differs from the numpy recomputation by {worst:.3g} (> {TOLERANCE})")
    policy_onsets = onsets_of(policy_flags)
    if policy_onsets != scores["policy_trigger_onsets"]:
        sys.exit(f"policy onsets {scores['policy_trigger_onsets']} do not follow from the "
                 f"recomputed ES, which gives {policy_onsets}")
    if onsets_of(advantage_flags) != scores["advantage_trigger_onsets"]:
        sys.exit("advantage onsets do not follow from the per-frame flags")
    if expect_onset and not policy_onsets:
        sys.exit(f"no policy trigger onset at tau_P = {tau_p}, expected at least one")
    if len(rows) != len(scores["per_frame"]):
        sys.exit(f"CSV has {len(rows)} rows for {len(scores['per_frame'])} frames")
    print(f"{episode}: ES of {checked} frames recomputed, worst abs diff {worst:.2e} "
          f"(<= {TOLERANCE}); {len(policy_onsets)} policy onsets from the recomputed ES and "
          f"{len(scores['advantage_trigger_onsets'])} advantage onsets consistent; CSV exact")


if __name__ == "__main__":
    main()
