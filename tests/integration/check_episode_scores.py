#!/usr/bin/python3
"""Recomputes `hilumi score episode --with-samples` from its inputs, independently.

For every frame with an Energy Score, the human chunk is read from the episode
file (/action[t .. t+T-1], h5py) and the N policy chunks from the JSON; ES is
recomputed with numpy (rotation matrices, arccos of the trace, ordered-pair
double sum; quaternions normalised first, as hilumi documents). Also checks
that the trigger flags and onsets follow from the recomputed values.
usage: check_episode_scores.py EPISODE.hdf5 SCORES.json
"""
import json
import sys

import h5py
import numpy as np

W = (0.5, 0.25, 0.25)


def rotation(q):
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def rho(a, b):
    total = 0.0
    for u, v in zip(a, b):
        dp = np.sum((u[:3] - v[:3]) ** 2)
        c = (np.trace(rotation(u[3:7]).T @ rotation(v[3:7])) - 1.0) / 2.0
        dr = np.arccos(np.clip(c, -1.0, 1.0))
        total += W[0] * dp + W[1] * dr * dr + W[2] * (u[7] - v[7]) ** 2
    return np.sqrt(total / len(a))


def energy(samples, human):
    n = len(samples)
    fit = sum(rho(s, human) for s in samples) / n
    spread = sum(rho(samples[i], samples[j]) for i in range(n) for j in range(n) if i != j)
    return fit - spread / (2 * n * (n - 1))


def main():
    episode, scores = sys.argv[1], json.load(open(sys.argv[2]))
    with h5py.File(episode, "r") as f:
        actions = f["/action"][:].astype(np.float64)
    t_len, tau_p, tau_a = scores["chunk_length"], scores["tau_p"], scores["tau_a"]
    worst, checked = 0.0, 0
    onsets, was = [], False
    adv_onsets, adv_was = [], False
    for fr in scores["per_frame"]:
        t = fr["frame"]
        es = fr["energy_score"]
        if es is not None:
            samples = [np.array(c, dtype=np.float64) for c in fr["samples"]]
            if len(samples) != scores["samples"] or any(c.shape != (t_len, 8) for c in samples):
                sys.exit(f"frame {t}: samples are not N x T x 8")
            mine = energy(samples, actions[t:t + t_len])
            worst = max(worst, abs(mine - es))
            checked += 1
            if fr["policy_triggered"] != (es > tau_p):
                sys.exit(f"frame {t}: policy_triggered disagrees with ES {es} > {tau_p}")
        elif t + t_len <= len(actions):
            sys.exit(f"frame {t}: ES missing although t + T <= L")
        trig = bool(fr["policy_triggered"])
        if trig and not was:
            onsets.append(t)
        was = trig
        a = fr["advantage"]
        adv_trig = a is not None and a < tau_a
        if adv_trig != fr["advantage_triggered"]:
            sys.exit(f"frame {t}: advantage_triggered disagrees with A {a} < {tau_a}")
        if adv_trig and not adv_was:
            adv_onsets.append(t)
        adv_was = adv_trig
    if onsets != scores["policy_trigger_onsets"] or adv_onsets != scores["advantage_trigger_onsets"]:
        sys.exit("trigger onsets do not follow from the per-frame flags")
    if worst > 1e-6:
        sys.exit(f"ES differs from the numpy recomputation by {worst:.3g}")
    print(f"{episode}: ES of {checked} frames recomputed with numpy, worst abs diff {worst:.2e}; "
          f"{len(onsets)} policy and {len(adv_onsets)} advantage onsets consistent")


if __name__ == "__main__":
    main()
