#!/usr/bin/python3
"""Reads hilumi dataset directories the way openpi's ALOHA converter does.

openpi's examples/aloha_real/convert_aloha_data_to_lerobot.py globs
episode_*.hdf5, takes every key under /observations/images without "depth" as a
camera, reads /observations/qpos and /action whole as (T, D) arrays, and for
each frame decodes the camera with cv2.imdecode(..., 1) then BGR->RGB (or takes
it raw when the dataset is 4-D). This script repeats those reads for every frame
of every camera of every file, with Debian's h5py and OpenCV, and checks what
the converter would get (224x224x3 uint8 images), plus the hilumi attributes
documented in docs/dataset-format.md.

usage: read_like_openpi.py DIR [DIR ...]
"""
import glob
import json
import os
import sys

import cv2
import h5py
import numpy as np

REQUIRED_ATTRS = {
    "schema_version": np.integer, "episode_id": str, "task": str, "site": str,
    "station": str, "operator": str, "round": np.integer, "stream": str,
    "trigger_kind": str, "trigger_score": np.floating, "trigger_threshold": np.floating,
    "trigger_frame": np.integer, "truncated": np.integer, "sim": np.integer,
    "fps": np.floating, "qpos_layout": str, "image_encoding": str,
}


def fail(msg):
    print("FAIL:", msg)
    sys.exit(1)


def check_dir(d):
    files = sorted(glob.glob(os.path.join(d, "episode_*.hdf5")))
    if not files:
        fail(f"{d}: no episode_*.hdf5")
    manifest = json.load(open(os.path.join(d, "manifest.json")))
    by_file = {e["file"]: e for e in manifest["episodes"]}
    with h5py.File(files[0], "r") as ep:
        cameras = [k for k in ep["/observations/images"].keys() if "depth" not in k]
    if sorted(cameras) != ["third", "wrist"]:
        fail(f"{files[0]}: cameras {cameras}")
    streams = set()
    frames_total = 0
    images = 0
    for path in files:
        with h5py.File(path, "r") as ep:
            state = ep["/observations/qpos"][:]
            action = ep["/action"][:]
            stamps = ep["/timestamp"][:]
            if state.ndim != 2 or state.shape[1] != 8 or state.dtype != np.float32:
                fail(f"{path}: qpos {state.shape} {state.dtype}")
            if action.shape != state.shape or action.dtype != np.float32:
                fail(f"{path}: action {action.shape} {action.dtype}")
            n = state.shape[0]
            if stamps.shape != (n,) or not np.all(np.diff(stamps) > 0):
                fail(f"{path}: timestamp not (T,) strictly increasing")
            # docs/dataset-format.md's rule, restated here on purpose: this
            # reader shares nothing with hilumi (math::kQuaternionNormTolerance).
            if not np.allclose(np.linalg.norm(state[:, 3:7], axis=1), 1.0, atol=1e-3):
                fail(f"{path}: qpos quaternions not unit")
            if np.any(state[:, 7] < 0) or np.any(state[:, 7] > 1):
                fail(f"{path}: gripper outside [0, 1]")
            # The converter's per-frame image read.
            for cam in cameras:
                ds = ep[f"/observations/images/{cam}"]
                for i in range(n):
                    if ds.ndim == 4:
                        img = ds[i]
                    else:
                        img = cv2.cvtColor(cv2.imdecode(ds[i], 1), cv2.COLOR_BGR2RGB)
                    if img is None or img.shape != (224, 224, 3) or img.dtype != np.uint8:
                        fail(f"{path}: {cam}[{i}] decodes to {None if img is None else img.shape}")
                    images += 1
            for name, kind in REQUIRED_ATTRS.items():
                if name not in ep.attrs:
                    fail(f"{path}: attribute {name} missing")
                value = ep.attrs[name]
                ok = isinstance(value, str) if kind is str else isinstance(value, kind)
                if not ok:
                    fail(f"{path}: attribute {name} is {type(value).__name__}")
            if ep.attrs["qpos_layout"] != "px,py,pz,qw,qx,qy,qz,gripper":
                fail(f"{path}: qpos_layout {ep.attrs['qpos_layout']}")
            streams.add(ep.attrs["stream"])
            entry = by_file[os.path.basename(path)]
            if entry["frames"] != n:
                fail(f"{path}: manifest says {entry['frames']} frames, file has {n}")
            frames_total += n
    if images != 2 * frames_total:
        fail(f"{d}: decoded {images} images for {frames_total} frames of 2 cameras")
    print(f"{d}: {len(files)} files, {frames_total} frames, {images} images decoded, streams "
          f"{sorted(streams)}, cameras {cameras}: read like openpi's converter")
    return streams


def main():
    streams = set()
    for d in sys.argv[1:]:
        streams |= check_dir(d)
    print("streams seen:", sorted(streams))


if __name__ == "__main__":
    main()
