#!/usr/bin/python3
"""Checks `hilumi score energy` against the independent reference in
tests/pyref/hilumi_reference.py (numpy, rotation matrices, SPEC.md's ordered-pair
double sum; no code shared with hilumi). Random N = 10, T = 20 inputs at three
position scales and two weightings; agreement required to 1e-9 relative.
"""
import json
import os
import subprocess
import sys
import tempfile

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..",
                                "tests", "pyref"))
from hilumi_reference import energy_score  # noqa: E402


def random_chunk(rng, t, scale):
    q = rng.normal(size=(t, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    p = rng.normal(scale=scale, size=(t, 3))
    g = rng.uniform(0.0, 1.0, size=(t, 1))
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
        os.unlink(f.name)
        got = json.loads(out.stdout)
        ref = energy_score(samples, human, weights)
        rel = abs(got["energy_score"] - ref) / max(abs(ref), 1e-300)
        worst = max(worst, rel)
        if rel > 1e-9:
            print(f"trial {trial}: hilumi {got['energy_score']!r} vs reference {ref!r} (rel {rel:.3g})")
            return 1
        if got["triggered"] != (ref > 0.3):
            print(f"trial {trial}: triggered {got['triggered']} but the reference ES is {ref}")
            return 1
        if abs(got["fit_term"] - got["spread_term"] - got["energy_score"]) > 1e-12:
            print(f"trial {trial}: energy_score != fit_term - spread_term")
            return 1
    print(f"30 random N=10, T=20 inputs agree; worst relative difference {worst:.3g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
