// The openpi backend: a client of openpi's websocket policy server (the way a
// lab serves pi0.5 from a GPU box), so that hilumi's stations can run the
// real policy. docs/openpi.md explains how to point hilumi at such a server.
//
// Protocol (openpi_client.websocket_client_policy): on connect the server
// sends one binary msgpack frame with its metadata; after that every request
// is one binary msgpack map (the observation) and every reply one map whose
// `actions` is an (H, D) numpy array, carried msgpack-numpy style. A text
// frame from the server is its error message (a Python traceback); openpi
// closes the connection after it.
//
// One openpi call returns one sample, so a PolicyRequest with N =
// num_samples costs N calls, spread over `connections` websocket connections
// that the loaded model keeps open (one worker thread each). A request
// succeeds only if all N calls do; its result is then N chunks of the first
// T = chunk_length rows of `actions`, mapped to absolute poses by
// `action_columns` and `action_positions`, quaternions normalised, gripper
// clamped to [0, 1].
//
// Config (the `backend:` map of the server config; every key optional,
// unknown keys refused):
//   url: ws://gpu-box:8000      # the policy server; a ModelSpec.uri starting with
//                               # ws:// overrides it; "" = every spec must give one
//   api_key: ""                 # sent as "Authorization: Api-Key <key>" ("" = no header)
//   api_key_env: ""             # or: the environment variable holding the key
//   connections: 10             # websocket connections per loaded policy, 1..64
//   connect_timeout_ms: 3000    # TCP connect + websocket handshake + metadata frame
//   request_timeout_ms: 5000    # from sending one observation to its whole reply
//   reconnect_initial_ms: 100   # wait before retrying after a failed connect, doubling
//   reconnect_max_ms: 5000      # ... up to this
//   image_width: 224            # both camera frames are resized to this (RGB uint8 HWC)
//   image_height: 224
//   image_key: observation/image              # third-person camera ("" = not sent)
//   wrist_image_key: observation/wrist_image  # wrist camera ("" = not sent)
//   state_key: observation/state  # float32 [px, py, pz, qw, qx, qy, qz, gripper] ("" = not sent)
//   prompt_key: prompt            # the instruction with its advantage tag ("" = not sent)
//   action_columns: [0, 1, 2, 3, 4, 5, 6, 7]  # columns of `actions` holding
//                                              # px, py, pz, qw, qx, qy, qz, gripper
//   action_positions: absolute    # or delta: px, py, pz are offsets from the request's
//                                 # state position (each row from the same state)
//
// Threading: the Backend may be used from any thread (LoadPolicy keeps no
// state in the backend). A loaded model's Sample() may be called by one
// thread at a time (calls from more threads are serialised); different
// loaded models share nothing and run at once. A loaded model owns its
// connections and worker threads and may outlive the Backend; its destructor
// closes them (waiting at most request_timeout_ms for a call in flight).
#ifndef HILUMI_INFERENCE_OPENPI_BACKEND_H_
#define HILUMI_INFERENCE_OPENPI_BACKEND_H_

#include <yaml-cpp/yaml.h>

#include <array>
#include <cstdint>
#include <memory>
#include <string>

#include "hilumi/base/status.h"
#include "hilumi/inference/backend.h"

namespace hilumi::inference {

// How the position columns of `actions` are to be read.
enum class OpenpiPositions {
  kAbsolute,  // positions in the task frame, like the request's state
  kDelta,     // offsets from the request's state position
};

struct OpenpiOptions {
  std::string url;                      // ws://host:port[/path]; "" = ModelSpec.uri must be one
  std::string api_key;                  // "Authorization: Api-Key <key>"; "" = no header
  uint32_t connections = 10;            // concurrent websocket connections per loaded policy
  uint32_t connect_timeout_ms = 3000;   // deadline of connect + handshake + metadata
  uint32_t request_timeout_ms = 5000;   // deadline of one call: send to whole reply
  uint32_t reconnect_initial_ms = 100;  // first wait after a failed connect
  uint32_t reconnect_max_ms = 5000;     // the wait doubles up to this
  uint32_t image_width = 224;           // camera frames are resized to this width
  uint32_t image_height = 224;          // ... and height
  std::string image_key = "observation/image";              // third-person camera, "" = omitted
  std::string wrist_image_key = "observation/wrist_image";  // wrist camera, "" = omitted
  std::string state_key = "observation/state";              // float32 8-vector, "" = omitted
  std::string prompt_key = "prompt";                        // instruction, "" = omitted
  // Columns of `actions` holding px, py, pz, qw, qx, qy, qz, gripper.
  std::array<uint32_t, 8> action_columns = {0, 1, 2, 3, 4, 5, 6, 7};
  OpenpiPositions action_positions = OpenpiPositions::kAbsolute;  // how px, py, pz are meant
};

// Reads the `backend:` map (null = defaults). INVALID_ARGUMENT names an
// unknown key, a value of the wrong type or out of range, a url that is not
// ws://host:port[/path], or repeated action columns.
Result<OpenpiOptions> ParseOpenpiOptions(const YAML::Node& config);

// The backend. LoadPolicy(spec) connects all `connections` to spec.uri (if
// it starts with ws://) or to `url`, and fails unless each receives the
// server's metadata frame within connect_timeout_ms (UNAVAILABLE,
// DEADLINE_EXCEEDED or INTERNAL naming the server and the cause).
// spec.sha256 is not checked: the artifact lives on the lab's server.
// LoadAdvantage is UNIMPLEMENTED: openpi serves policies only.
Result<std::unique_ptr<Backend>> CreateOpenpiBackend(const OpenpiOptions& options);

}  // namespace hilumi::inference

#endif  // HILUMI_INFERENCE_OPENPI_BACKEND_H_
