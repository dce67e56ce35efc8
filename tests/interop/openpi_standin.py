#!/usr/bin/python3
"""A stand-in for openpi's websocket policy server, for hilumi's openpi backend tests.

It speaks the protocol of openpi's serving/websocket_policy_server.py: after the
websocket handshake it sends one binary msgpack frame with its metadata; each
request is one binary msgpack map (the observation) and each reply one map with
an (H, D) `actions` array; numpy values travel msgpack-numpy style (maps with the
bytes keys b"__ndarray__" / b"__npgeneric__"). An exception while serving a
request is sent back as a text frame holding the traceback, after which the
connection is closed with code 1011, as openpi does.

It checks what it receives as an openpi input transform would (keys present,
both images uint8 of shape (S, S, 3), the state float32 of shape (8,), the prompt
a str) and answers a text error frame otherwise.

Actions are a pure function of the request's state s = [px, py, pz, qw, qx, qy,
qz, g], for row k = 0..H-1:
  position   p_k = s.p + (k + 1) * 0.01 * (1, -1, 0.5)   (minus s.p with --positions delta)
  quaternion q_k = (1 + 0.1 k) * (s.q * (cos(a/2), 0, 0, sin(a/2))), a = 0.05 (k + 1)
             (a rotation about z, deliberately not unit length)
  gripper    g_k = s.g + 0.1 (k + 1)   (deliberately not clipped to [0, 1])
The eight values go to the columns --layout names; every other column is NaN.

Run with /usr/bin/python3 (Debian's python3-websockets, -msgpack, -numpy).
It prints "listening <port>" on stdout once it accepts connections.
"""

import argparse
import asyncio
import functools
import http
import json
import os
import sys
import traceback

import msgpack
import numpy as np
import websockets
import websockets.exceptions


# --- msgpack-numpy, as openpi_client/msgpack_numpy.py encodes it -----------------


def pack_array(obj):
    if isinstance(obj, (np.ndarray, np.generic)) and obj.dtype.kind in ("V", "O", "c"):
        raise ValueError(f"Unsupported dtype: {obj.dtype}")
    if isinstance(obj, np.ndarray):
        return {b"__ndarray__": True, b"data": obj.tobytes(), b"dtype": obj.dtype.str,
                b"shape": obj.shape}
    if isinstance(obj, np.generic):
        return {b"__npgeneric__": True, b"data": obj.item(), b"dtype": obj.dtype.str}
    return obj


def unpack_array(obj):
    if b"__ndarray__" in obj:
        return np.ndarray(buffer=obj[b"data"], dtype=np.dtype(obj[b"dtype"]), shape=obj[b"shape"])
    if b"__npgeneric__" in obj:
        return np.dtype(obj[b"dtype"]).type(obj[b"data"])
    return obj


packb = functools.partial(msgpack.packb, default=pack_array)
unpackb = functools.partial(msgpack.unpackb, object_hook=unpack_array)


# --- the policy --------------------------------------------------------------------


def quat_mul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw])


def check_observation(obs, args):
    """Raises as openpi's input transforms would on a malformed observation."""
    if not isinstance(obs, dict):
        raise TypeError(f"observation must be a dict, got {type(obs).__name__}")
    for key in (args.image_key, args.wrist_image_key, args.state_key, args.prompt_key):
        if key not in obs:
            raise KeyError(key)
    for key in (args.image_key, args.wrist_image_key):
        image = obs[key]
        if not isinstance(image, np.ndarray) or image.dtype != np.uint8:
            raise ValueError(f"{key}: expected a uint8 image, got "
                             f"{getattr(image, 'dtype', type(image).__name__)}")
        expected = (args.image_size, args.image_size, 3)
        if image.shape != expected:
            raise ValueError(f"{key}: expected shape {expected}, got {image.shape}")
    state = obs[args.state_key]
    if not isinstance(state, np.ndarray) or state.dtype != np.float32 or state.shape != (8,):
        raise ValueError(f"{args.state_key}: expected float32 of shape (8,), got "
                         f"{getattr(state, 'dtype', None)} {getattr(state, 'shape', None)}")
    if not isinstance(obs[args.prompt_key], str):
        raise TypeError(f"{args.prompt_key}: expected a str")


def actions_for(state, args):
    s = state.astype(np.float64)
    out = np.full((args.action_horizon, args.action_dim), np.nan)
    for k in range(args.action_horizon):
        p = s[0:3] + (k + 1) * 0.01 * np.array([1.0, -1.0, 0.5])
        if args.positions == "delta":
            p = p - s[0:3]
        a = 0.05 * (k + 1)
        q = (1.0 + 0.1 * k) * quat_mul(s[3:7], np.array([np.cos(a / 2), 0.0, 0.0, np.sin(a / 2)]))
        g = s[7] + 0.1 * (k + 1)
        for column, value in zip(args.layout, [*p, *q, g]):
            out[k, column] = value
    return out.astype(np.dtype(args.action_dtype))


# --- the server ----------------------------------------------------------------------


class Stats:
    def __init__(self, path):
        self.path = path
        self.values = {"connections": 0, "open": 0, "in_flight": 0, "max_in_flight": 0,
                       "requests": 0, "replies": 0, "error_frames": 0, "refused_handshakes": 0}
        self.write()

    def add(self, key, delta=1):
        self.values[key] += delta
        if key == "in_flight":
            self.values["max_in_flight"] = max(self.values["max_in_flight"], self.values[key])
        self.write()

    def write(self):
        if not self.path:
            return
        tmp = self.path + ".tmp"
        with open(tmp, "w") as f:
            json.dump(self.values, f)
        os.replace(tmp, self.path)


async def serve(args):
    stats = Stats(args.stats_file)
    serial = asyncio.Lock()
    metadata = {"standin": True, "action_horizon": np.int64(args.action_horizon),
                "action_dim": np.int64(args.action_dim)}

    def process_request(path, headers):
        if args.api_key and headers.get("Authorization") != f"Api-Key {args.api_key}":
            stats.add("refused_handshakes")
            return http.HTTPStatus.UNAUTHORIZED, [], b"missing or wrong api key\n"
        return None

    async def infer(obs):
        if args.fail_prompt and args.fail_prompt in obs.get(args.prompt_key, ""):
            raise RuntimeError(f"stand-in policy failed on purpose: prompt contains "
                               f"{args.fail_prompt!r}")
        check_observation(obs, args)
        if args.mode == "error":
            raise RuntimeError("stand-in policy in --mode error")
        delay = (args.slow_ms if args.mode == "slow" else args.delay_ms) / 1000.0
        if args.serial:  # openpi's server runs infer() on its event loop: one at a time
            async with serial:
                await asyncio.sleep(delay)
        else:
            await asyncio.sleep(delay)
        return {"actions": actions_for(obs[args.state_key], args),
                "server_timing": {"infer_ms": delay * 1000.0}}

    async def handler(websocket, path=None):
        stats.add("connections")
        stats.add("open")
        try:
            if args.mode == "no-metadata":
                await websocket.wait_closed()
                return
            await websocket.send(packb(metadata))
            while True:
                message = await websocket.recv()
                stats.add("requests")
                stats.add("in_flight")
                try:
                    if isinstance(message, str):
                        raise TypeError("expected a binary frame, got a text frame")
                    reply = await infer(unpackb(message))
                except Exception:
                    stats.add("error_frames")
                    await websocket.send(traceback.format_exc())
                    await websocket.close(code=1011, reason="Internal server error. Traceback "
                                          "included in previous frame.")
                    return
                finally:
                    stats.add("in_flight", -1)
                await websocket.send(packb(reply))
                stats.add("replies")
        except websockets.exceptions.ConnectionClosed:
            pass
        finally:
            stats.add("open", -1)

    async with websockets.serve(handler, args.host, args.port, compression=None, max_size=None,
                                process_request=process_request) as server:
        port = server.sockets[0].getsockname()[1]
        print(f"listening {port}", flush=True)
        await asyncio.Future()


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=0, help="0 = pick a free port (printed)")
    p.add_argument("--action-horizon", type=int, default=50, help="H, rows of actions")
    p.add_argument("--action-dim", type=int, default=8, help="D, columns of actions")
    p.add_argument("--action-dtype", default="<f4", help="numpy dtype of actions, e.g. <f4, <f8")
    p.add_argument("--layout", default="0,1,2,3,4,5,6,7",
                   help="columns of px,py,pz,qw,qx,qy,qz,gripper")
    p.add_argument("--positions", choices=["absolute", "delta"], default="absolute")
    p.add_argument("--mode", choices=["normal", "error", "slow", "no-metadata"], default="normal",
                   help="error: every request gets a text error frame; slow: replies after "
                        "--slow-ms; no-metadata: never sends the metadata frame")
    p.add_argument("--delay-ms", type=float, default=0.0, help="latency of each reply")
    p.add_argument("--slow-ms", type=float, default=60000.0, help="latency in --mode slow")
    p.add_argument("--serial", action="store_true",
                   help="one inference at a time over all connections, as openpi's server")
    p.add_argument("--api-key", default="", help="refuse handshakes without this Api-Key")
    p.add_argument("--fail-prompt", default="",
                   help="answer a text error frame to prompts containing this")
    p.add_argument("--image-size", type=int, default=224, help="expected image side")
    p.add_argument("--image-key", default="observation/image")
    p.add_argument("--wrist-image-key", default="observation/wrist_image")
    p.add_argument("--state-key", default="observation/state")
    p.add_argument("--prompt-key", default="prompt")
    p.add_argument("--stats-file", default="", help="JSON counters, rewritten on every event")
    args = p.parse_args()
    args.layout = [int(c) for c in args.layout.split(",")]
    if len(args.layout) != 8 or len(set(args.layout)) != 8 or max(args.layout) >= args.action_dim:
        p.error("--layout needs 8 different columns below --action-dim")
    try:
        asyncio.run(serve(args))
    except KeyboardInterrupt:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
