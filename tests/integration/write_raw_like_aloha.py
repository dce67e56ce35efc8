#!/usr/bin/python3
"""Writes an episode the way other ALOHA tools do (raw (T, H, W, 3) RGB cameras,
fixed-length string attributes) so the test can check hilumi reads it.

usage: write_raw_like_aloha.py OUT.hdf5 [--bad-time]
"""
import sys

import h5py
import numpy as np

out = sys.argv[1]
bad_time = "--bad-time" in sys.argv
T = 12
rng = np.random.default_rng(3)
with h5py.File(out, "w") as f:
    q = np.zeros((T, 8), np.float32)
    q[:, 0] = np.linspace(0, 0.1, T)
    q[:, 3] = 1.0
    q[:, 7] = 0.5
    f.create_dataset("/observations/qpos", data=q)
    f.create_dataset("/action", data=np.roll(q, -1, axis=0))
    t = 1.8e9 + np.arange(T) / 30.0
    if bad_time:
        t[5] = t[3]
    f.create_dataset("/timestamp", data=t)
    f.create_dataset("/frame_id", data=np.arange(T, dtype=np.int64))
    for cam in ("wrist", "third"):
        f.create_dataset(f"/observations/images/{cam}",
                         data=rng.integers(0, 255, (T, 224, 224, 3), dtype=np.uint8))
    attrs = dict(schema_version=1, episode_id="raw0", task="stack the red cube on the blue cube",
                 site="other-lab", station="s1", operator="op", round=0, stream="base",
                 trigger_kind="none", trigger_score=np.nan, trigger_threshold=np.nan,
                 trigger_frame=-1, truncated=0, sim=0, fps=30.0,
                 qpos_layout="px,py,pz,qw,qx,qy,qz,gripper", image_encoding="raw")
    for k, v in attrs.items():
        f.attrs[k] = np.bytes_(v) if isinstance(v, str) else v  # fixed-length strings
print("wrote", out)
