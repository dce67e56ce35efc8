#!/usr/bin/python3
"""Checks `hilumi score energy` against an independent implementation.

The reference here shares no code with hilumi: numpy, rotation matrices from
quaternions, the paper's arccos-of-trace formula with a clamp, and the
double sum over ordered pairs n != m exactly as written in SPEC.md. Random
N = 10, T = 20 inputs; agreement required to 1e-9 relative.
"""
import json
import subprocess
import sys
import tempfile

import numpy as np


def rotation(q):
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def rho(a, b, w):
    total = 0.0
    for u, v in zip(a, b):
        dp = np.sum((u[:3] - v[:3]) ** 2)
        c = (np.trace(rotation(u[3:7]).T @ rotation(v[3:7])) - 1.0) / 2.0
        dr = np.arccos(np.clip(c, -1.0, 1.0))
        dg = (u[7] - v[7]) ** 2
        total += w[0] * dp + w[1] * dr * dr + w[2] * dg
    return np.sqrt(total / len(a))


def energy(samples, human, w):
    n = len(samples)
    fit = sum(rho(s, human, w) for s in samples) / n
    spread = sum(rho(samples[i], samples[j], w) for i in range(n) for j in range(n) if i != j)
    return fit - spread / (2 * n * (n - 1))


def random_chunk(rng, t, scale):
    q = rng.normal(size=(t, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    p = rng.normal(scale=scale, size=(t, 3))
    g = rng.uniform(0.0, 0.08, size=(t, 1))
    return np.hstack([p, q, g])


def main():
    binary = sys.argv[1]
    rng = np.random.default_rng(2026)
    worst = 0.0
    for trial in range(30):
        scale = [0.01, 0.1, 1.0][trial % 3]
        weights = [(0.5, 0.25, 0.25), (1.0, 0.1, 2.0)][trial % 2]
        human = random_chunk(rng, 20, scale)
        samples = [random_chunk(rng, 20, scale) for _ in range(10)]
        doc = {"human": human.tolist(), "samples": [s.tolist() for s in samples]}
        with tempfile.NamedTemporaryFile("w", suffix=".json", delete=False) as f:
            json.dump(doc, f)
        out = subprocess.run([binary, "score", "energy", "--input", f.name, "--tau-p", "0.3",
                              "--weights", ",".join(map(repr, weights))],
                             capture_output=True, text=True, check=True)
        got = json.loads(out.stdout)
        ref = energy(samples, human, weights)
        rel = abs(got["energy_score"] - ref) / max(abs(ref), 1e-300)
        worst = max(worst, rel)
        if rel > 1e-9:
            print(f"trial {trial}: hilumi {got['energy_score']!r} vs reference {ref!r} (rel {rel:.3g})")
            return 1
        if got["triggered"] != (got["energy_score"] > 0.3):
            print(f"trial {trial}: triggered flag disagrees with ES > tau_p")
            return 1
        if abs(got["fit_term"] - got["spread_term"] - got["energy_score"]) > 1e-12:
            print(f"trial {trial}: energy_score != fit_term - spread_term")
            return 1
    print(f"30 random N=10, T=20 inputs agree; worst relative difference {worst:.3g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
