#!/usr/bin/python3
"""Tiny ONNX models for the onnx backend's tests, and what they must output.

Usage: make_onnx_models.py OUT_DIR

Writes into OUT_DIR (created if missing):
  policy.onnx, advantage.onnx       follow the contract of docs/onnx.md
  nan_policy.onnx, nan_advantage.onnx
                                    the same graphs with sqrt() of the state (of
                                    current_state), so a negative entry gives NaN
  bad_*.onnx                        each breaks the contract in one way
  *.png                             the camera frames the cases use
  expected.json                     the cases (frames, states, frame ids) and the
                                    outputs a correct backend gives for them

The expected outputs come from a forward pass written again in numpy below
(convolution, pooling, dense layers, the noise generator, the quaternion and
gripper post-processing), not from running the ONNX files: the test then
compares two independent implementations. Weights are drawn from a fixed seed,
so every run writes the same files.

Needs only Debian's python3-onnx and python3-numpy.
"""

import json
import math
import os
import struct
import sys
import zlib

import numpy as np
from onnx import TensorProto, checker, helper, numpy_helper, save

OPSET = 11        # what docs/onnx.md recommends for OpenCV 4.6
BATCH = 1         # declared batch dim: OpenCV 4.6 fails to import a Concat fed
                  # by a dynamic ("batch") dim, and runs a batch-1 model at any batch
IR_VERSION = 7
H = W = 32        # the models' image size (the contract's default is 224; the
                  # backend reads it from the model)
CHANNELS = 4      # convolution channels per camera
T = 6             # chunk length the policy produces
NOISE_SHAPE = (2, 2)  # per-row noise dims: flattened to 4 inside the model
HIDDEN = 16
SEED = 7          # the backend's `seed` option the expected outputs assume

M64 = (1 << 64) - 1
GOLDEN = 0x9E3779B97F4A7C15


# ---------------------------------------------------------------- weights

rng = np.random.default_rng(20240601)


def randn(*shape, scale=1.0):
    return (rng.standard_normal(shape) * scale).astype(np.float32)


def conv_weights():
    return randn(CHANNELS, 3, 3, 3, scale=0.5), randn(CHANNELS, scale=0.1)


POLICY = {}
POLICY["wrist_w"], POLICY["wrist_b"] = conv_weights()
POLICY["third_w"], POLICY["third_b"] = conv_weights()
POLICY_IN = 2 * CHANNELS + 8 + int(np.prod(NOISE_SHAPE))
POLICY["w1"] = randn(HIDDEN, POLICY_IN, scale=0.6)
POLICY["b1"] = randn(HIDDEN, scale=0.1)
POLICY["w2"] = randn(T * 8, HIDDEN, scale=0.3)
b2 = randn(T, 8, scale=0.1)
b2[:, 3] += 1.0   # quaternions near identity, far from the zero vector
b2[:, 7] += 0.5   # gripper mostly inside [0, 1]; a few rows get clamped
POLICY["b2"] = b2.reshape(-1)

ADVANTAGE = {}
ADVANTAGE["wrist_w"], ADVANTAGE["wrist_b"] = conv_weights()
ADVANTAGE["third_w"], ADVANTAGE["third_b"] = conv_weights()
ADVANTAGE_IN = 2 * (2 * CHANNELS + 8)
ADVANTAGE["w1"] = randn(HIDDEN, ADVANTAGE_IN, scale=0.5)
ADVANTAGE["b1"] = randn(HIDDEN, scale=0.1)
ADVANTAGE["w2"] = randn(1, HIDDEN, scale=0.5)
ADVANTAGE["b2"] = randn(1, scale=0.1)


# ---------------------------------------------------------------- ONNX graphs

def tensor(name, dims):
    return helper.make_tensor_value_info(name, TensorProto.FLOAT, dims)


def image_input(name, batch):
    return tensor(name, [batch, 3, H, W])


def init(name, array):
    return numpy_helper.from_array(np.asarray(array), name)


def camera_nodes(prefix, image, weights):
    """Conv(3x3, stride 2, pad 1) -> Relu -> GlobalAveragePool -> Flatten."""
    return [
        helper.make_node("Conv", [image, weights + "_w", weights + "_b"], [prefix + "_conv"],
                         kernel_shape=[3, 3], strides=[2, 2], pads=[1, 1, 1, 1]),
        helper.make_node("Relu", [prefix + "_conv"], [prefix + "_relu"]),
        helper.make_node("GlobalAveragePool", [prefix + "_relu"], [prefix + "_pool"]),
        helper.make_node("Flatten", [prefix + "_pool"], [prefix + "_feat"], axis=1),
    ]


def write_model(path, nodes, inputs, outputs, initializers):
    graph = helper.make_graph(nodes, "hilumi_test", inputs, outputs, initializers)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)],
                              producer_name="hilumi make_onnx_models.py")
    model.ir_version = IR_VERSION
    checker.check_model(model)
    save(model, path)


def policy_model(path, *, wrist="wrist", state_dim=8, action_dim=8, sqrt_state=False,
                 noise_input=True, batch=BATCH):
    state_feat = "state"
    nodes = camera_nodes("w", wrist, "wrist") + camera_nodes("t", "third", "third")
    if sqrt_state:
        nodes.append(helper.make_node("Sqrt", ["state"], ["state_sqrt"]))
        state_feat = "state_sqrt"
    features = ["w_feat", "t_feat", state_feat]
    inputs = [image_input(wrist, batch), image_input("third", batch),
              tensor("state", [batch, state_dim])]
    if noise_input:
        nodes.append(helper.make_node("Flatten", ["noise"], ["noise_flat"], axis=1))
        features.append("noise_flat")
        inputs.append(tensor("noise", [batch, *NOISE_SHAPE]))
    nodes += [
        helper.make_node("Concat", features, ["h0"], axis=1),
        helper.make_node("Gemm", ["h0", "w1", "b1"], ["h1"], transB=1),
        helper.make_node("Tanh", ["h1"], ["h1_act"]),
        helper.make_node("Gemm", ["h1_act", "w2", "b2"], ["flat"], transB=1),
        helper.make_node("Reshape", ["flat", "action_shape"], ["actions"]),
    ]
    in_dim = 2 * CHANNELS + state_dim + (int(np.prod(NOISE_SHAPE)) if noise_input else 0)
    w1 = POLICY["w1"][:, :in_dim] if in_dim <= POLICY_IN else randn(HIDDEN, in_dim)
    w2 = POLICY["w2"]
    b2_flat = POLICY["b2"]
    if action_dim != 8:
        w2 = randn(T * action_dim, HIDDEN)
        b2_flat = randn(T * action_dim)
    initializers = [
        init("wrist_w", POLICY["wrist_w"]), init("wrist_b", POLICY["wrist_b"]),
        init("third_w", POLICY["third_w"]), init("third_b", POLICY["third_b"]),
        init("w1", w1), init("b1", POLICY["b1"]), init("w2", w2), init("b2", b2_flat),
        init("action_shape", np.array([-1, T, action_dim], dtype=np.int64)),
    ]
    write_model(path, nodes, inputs, [tensor("actions", [batch, T, action_dim])],
                initializers)


def advantage_model(path, *, output="advantage", sqrt_current_state=False):
    nodes = []
    features = []
    for when in ("earlier", "current"):
        nodes += camera_nodes(when + "_w", when + "_wrist", "wrist")
        nodes += camera_nodes(when + "_t", when + "_third", "third")
        state = when + "_state"
        if when == "current" and sqrt_current_state:
            nodes.append(helper.make_node("Sqrt", [state], ["current_state_sqrt"]))
            state = "current_state_sqrt"
        features += [when + "_w_feat", when + "_t_feat", state]
    nodes += [
        helper.make_node("Concat", features, ["h0"], axis=1),
        helper.make_node("Gemm", ["h0", "w1", "b1"], ["h1"], transB=1),
        helper.make_node("Relu", ["h1"], ["h1_act"]),
        helper.make_node("Gemm", ["h1_act", "w2", "b2"], [output], transB=1),
    ]
    inputs = []
    for when in ("earlier", "current"):
        inputs += [image_input(when + "_wrist", BATCH), image_input(when + "_third", BATCH),
                   tensor(when + "_state", [BATCH, 8])]
    initializers = [init(k, v) for k, v in ADVANTAGE.items()]
    write_model(path, nodes, inputs, [tensor(output, [BATCH, 1])], initializers)


# ---------------------------------------------------------------- numpy forward pass

def conv2d_stride2_pad1(x, w, b):
    """x [3, H, W], w [C, 3, 3, 3] -> [C, H/2, W/2] (cross-correlation, as ONNX Conv)."""
    padded = np.pad(x.astype(np.float64), ((0, 0), (1, 1), (1, 1)))
    out_h = (x.shape[1] + 2 - 3) // 2 + 1
    out_w = (x.shape[2] + 2 - 3) // 2 + 1
    out = np.zeros((w.shape[0], out_h, out_w))
    for dy in range(3):
        for dx in range(3):
            patch = padded[:, dy:dy + 2 * out_h:2, dx:dx + 2 * out_w:2]  # [3, oh, ow]
            out += np.einsum("ci,ihw->chw", w[:, :, dy, dx].astype(np.float64), patch)
    return out + b.astype(np.float64)[:, None, None]


def camera_features(image_chw, weights, prefix):
    conv = conv2d_stride2_pad1(image_chw, weights[prefix + "_w"], weights[prefix + "_b"])
    return np.maximum(conv, 0.0).mean(axis=(1, 2))


def dense(x, w, b):
    return w.astype(np.float64) @ x + b.astype(np.float64)


def policy_forward(wrist, third, state, noise):
    h0 = np.concatenate([camera_features(wrist, POLICY, "wrist"),
                         camera_features(third, POLICY, "third"), state, noise.reshape(-1)])
    h1 = np.tanh(dense(h0, POLICY["w1"], POLICY["b1"]))
    return dense(h1, POLICY["w2"], POLICY["b2"]).reshape(T, 8)


def advantage_forward(earlier, current):
    h0 = np.concatenate([
        camera_features(earlier["wrist"], ADVANTAGE, "wrist"),
        camera_features(earlier["third"], ADVANTAGE, "third"), earlier["state"],
        camera_features(current["wrist"], ADVANTAGE, "wrist"),
        camera_features(current["third"], ADVANTAGE, "third"), current["state"]])
    h1 = np.maximum(dense(h0, ADVANTAGE["w1"], ADVANTAGE["b1"]), 0.0)
    return float(dense(h1, ADVANTAGE["w2"], ADVANTAGE["b2"])[0])


# ---------------------------------------------------------------- the backend's noise

def splitmix_step(x):
    x = (x + GOLDEN) & M64
    x = ((x ^ (x >> 30)) * 0xBF58476D1CE4E5B9) & M64
    x = ((x ^ (x >> 27)) * 0x94D049BB133111EB) & M64
    return x ^ (x >> 31)


def frame_key(seed, frame_id):
    h = seed
    for c in (frame_id["site"] + "/" + frame_id["station"] + "/" + frame_id["episode"]).encode():
        h = splitmix_step(h ^ c)
    return splitmix_step(h ^ frame_id["frame"])


def noise_draws(seed, frame_id, sample, count):
    """docs/onnx.md, "Noise": sample n reads a SplitMix64 stream whose state
    starts at Mix(key ^ Mix(n)); each draw is Box-Muller of two outputs."""
    state = splitmix_step(frame_key(seed, frame_id) ^ splitmix_step(sample))

    def next_u64():
        nonlocal state
        out = splitmix_step(state)  # SplitMix64: advance by GOLDEN, then mix
        state = (state + GOLDEN) & M64
        return out

    out = []
    for _ in range(count):
        u1 = ((next_u64() >> 11) + 0.5) * 2.0 ** -53  # in (0, 1): log() stays finite
        u2 = (next_u64() >> 11) * 2.0 ** -53
        out.append(math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2))
    return np.array(out, dtype=np.float32)


# ---------------------------------------------------------------- post-processing

def quat_mul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw])


def to_poses(raw, state, relative):
    poses = []
    for action in raw.astype(np.float64):
        p = action[0:3].copy()
        q = action[3:7] / np.linalg.norm(action[3:7])
        g = min(max(action[7], 0.0), 1.0)
        if relative:
            p = p + state[0:3]
            q = quat_mul(q, state[3:7])
            q = q / np.linalg.norm(q)
        poses.append([*p, *q, g])
    return poses


# ---------------------------------------------------------------- frames and cases

def write_png(path, rgb):
    """An 8-bit RGB PNG, filter 0 on every row (no dependency beyond zlib)."""
    height, width, _ = rgb.shape
    rows = b"".join(b"\x00" + rgb[y].tobytes() for y in range(height))

    def chunk(kind, data):
        body = kind + data
        return struct.pack(">I", len(data)) + body + struct.pack(">I", zlib.crc32(body))

    header = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    with open(path, "wb") as f:
        f.write(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) +
                chunk(b"IDAT", zlib.compress(rows, 9)) + chunk(b"IEND", b""))


def make_frames(out_dir):
    frames = {}
    image_rng = np.random.default_rng(99)
    for i in range(6):
        yy, xx = np.mgrid[0:H, 0:W]
        rgb = np.stack([(xx * 8 + 40 * i) % 256, (yy * 8 + 17 * i) % 256,
                        ((xx + yy) * 4 + 90 * i) % 256], axis=-1)
        rgb = (rgb + image_rng.integers(0, 30, size=rgb.shape)) % 256
        rgb = rgb.astype(np.uint8)
        name = "frame%d.png" % i
        write_png(os.path.join(out_dir, name), rgb)
        frames[name] = (rgb.astype(np.float32) / 255.0).transpose(2, 0, 1)  # RGB, CHW, [0, 1]
    return frames


def unit_state(p, axis_angle, g):
    angle = np.linalg.norm(axis_angle)
    axis = np.asarray(axis_angle) / angle
    q = [math.cos(angle / 2), *(axis * math.sin(angle / 2))]
    return [*p, *q, g]


def main():
    if len(sys.argv) != 2:
        sys.exit("usage: make_onnx_models.py OUT_DIR")
    out_dir = sys.argv[1]
    os.makedirs(out_dir, exist_ok=True)
    join = lambda name: os.path.join(out_dir, name)

    policy_model(join("policy.onnx"))
    policy_model(join("nan_policy.onnx"), sqrt_state=True)
    policy_model(join("bad_input_name.onnx"), wrist="image")
    policy_model(join("bad_state_shape.onnx"), state_dim=7)
    policy_model(join("bad_action_shape.onnx"), action_dim=7)
    policy_model(join("bad_no_noise.onnx"), noise_input=False)
    policy_model(join("bad_symbolic_batch.onnx"), batch="batch")  # OpenCV 4.6 cannot import it
    advantage_model(join("advantage.onnx"))
    advantage_model(join("nan_advantage.onnx"), sqrt_current_state=True)
    advantage_model(join("bad_advantage_output.onnx"), output="score")

    frames = make_frames(out_dir)
    states = [
        unit_state([0.10, 0.20, 0.30], [0.0, 0.0, 0.3], 0.5),
        unit_state([0.05, 0.25, 0.12], [0.2, -0.1, 0.4], 1.0),
        unit_state([0.30, 0.02, 0.08], [0.5, 0.5, 0.0], 0.0),
        unit_state([0.12, 0.40, 0.22], [0.0, 0.7, 0.1], 0.25),
    ]
    names = sorted(frames)
    policy_cases = []
    for i, state in enumerate(states):
        frame_id = {"site": "lab-a", "station": "st-%d" % (i + 1), "episode": "ep-1",
                    "frame": 100 + 37 * i}
        wrist, third = names[i % len(names)], names[(i + 2) % len(names)]
        num_samples = [3, 10, 2, 5][i]
        raw = [policy_forward(frames[wrist], frames[third], np.array(state),
                              noise_draws(SEED, frame_id, n, int(np.prod(NOISE_SHAPE))))
               for n in range(num_samples)]
        policy_cases.append({
            "id": frame_id, "wrist": wrist, "third": third, "state": state,
            "num_samples": num_samples,
            "absolute": [to_poses(r, np.array(state), relative=False) for r in raw],
            "relative": [to_poses(r, np.array(state), relative=True) for r in raw],
        })

    advantage_cases = []
    for i in range(4):
        earlier = {"wrist": names[i], "third": names[(i + 1) % len(names)], "state": states[i]}
        current = {"wrist": names[(i + 3) % len(names)], "third": names[(i + 4) % len(names)],
                   "state": states[(i + 1) % len(states)]}
        value = advantage_forward(
            {"wrist": frames[earlier["wrist"]], "third": frames[earlier["third"]],
             "state": np.array(earlier["state"])},
            {"wrist": frames[current["wrist"]], "third": frames[current["third"]],
             "state": np.array(current["state"])})
        advantage_cases.append({"earlier": earlier, "current": current, "advantage": value})

    expected = {"seed": SEED, "image_size": [W, H], "chunk_length": T,
                "noise_shape": list(NOISE_SHAPE), "policy": policy_cases,
                "advantage": advantage_cases}
    with open(join("expected.json"), "w") as f:
        json.dump(expected, f, indent=1)


if __name__ == "__main__":
    main()
