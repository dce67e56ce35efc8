// What the openpi backend sends and how it reads the answer, without any
// networking: a PolicyRequest becomes one observation map, an openpi reply
// becomes its (H, D) `actions` matrix, and the first T rows of that become
// one ActionChunk of absolute poses (OpenpiOptions' keys and action layout).
//
// Threading: free functions, no shared state.
#ifndef HILUMI_INFERENCE_SRC_OPENPI_PROTOCOL_H_
#define HILUMI_INFERENCE_SRC_OPENPI_PROTOCOL_H_

#include <cstddef>
#include <string>
#include <string_view>
#include <vector>

#include "hilumi/base/status.h"
#include "hilumi/inference.h"
#include "hilumi/inference/openpi_backend.h"

namespace hilumi::inference::internal {

// The observation map of `request` as msgpack bytes: both camera frames
// decoded, resized to image_width x image_height and sent as RGB uint8 (H, W,
// 3) arrays, the state as float32 [px, py, pz, qw, qx, qy, qz, gripper], the
// prompt as a str, under the configured keys (an empty key is left out).
// INVALID_ARGUMENT names an image that does not decode.
Result<std::string> EncodeObservation(const msg::PolicyRequest& request,
                                      const OpenpiOptions& options);

// A row-major matrix of doubles.
struct ActionMatrix {
  size_t rows = 0;             // H, the policy's action horizon
  size_t cols = 0;             // D, the policy's action dimension
  std::vector<double> values;  // rows * cols

  double at(size_t row, size_t col) const { return values[row * cols + col]; }
};

// The `actions` entry of an openpi reply: a 2-D numpy array of any numeric
// dtype. DATA_LOSS for bytes that are not msgpack, INTERNAL for a reply
// without a 2-D `actions` array (naming what it has instead).
Result<ActionMatrix> DecodeActions(std::string_view reply);

// The first `chunk_length` rows of `actions` as absolute poses: columns by
// options.action_columns, positions offset by state.position when they are
// deltas, quaternion normalised, gripper clamped to [0, 1]. INVALID_ARGUMENT
// if H < chunk_length or a configured column is >= D; INTERNAL for a
// non-finite value or a quaternion of (near) zero norm, naming the row.
Result<msg::ActionChunk> MapActions(const ActionMatrix& actions, uint32_t chunk_length,
                                    const OpenpiOptions& options, const msg::ActionPose& state);

}  // namespace hilumi::inference::internal

#endif  // HILUMI_INFERENCE_SRC_OPENPI_PROTOCOL_H_
