// The versioned, checksummed container every reference model is stored in.
//
// Layout (little-endian):
//   "HLMODEL1"                       8-byte magic
//   u64 header length, header        JSON: kind, feature_spec, format_version,
//                                    tensors [{name, rows, cols, offset}], and
//                                    whatever the model adds (training data
//                                    manifests, parent model, options)
//   u64 payload length, payload      float64 tensors, row-major
//   64 bytes: lower-case hex SHA-256 of everything before it
// A file that is truncated, altered or of another kind fails to load with a
// message that says which.
// Threading: plain values.
#ifndef HILUMI_MODELS_MODEL_FILE_H_
#define HILUMI_MODELS_MODEL_FILE_H_

#include <Eigen/Core>
#include <map>
#include <nlohmann/json.hpp>
#include <string>

#include "hilumi/base/status.h"

namespace hilumi::models {

// Model files are at most this large, when written and when read.
inline constexpr size_t kMaxModelFileBytes = size_t{1} << 30;

using Matrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

struct ModelFile {
  std::string kind;       // "policy" | "advantage"
  nlohmann::json header;  // model-specific header fields
  std::map<std::string, Matrix> tensors;
  std::string sha256;  // of the file, set by Read/Write
};

// Serialises and writes atomically; sets file.sha256 on success.
Status WriteModelFile(const std::string& path, ModelFile& file);
// Reads and verifies magic, lengths, checksum, feature spec and (if not empty) kind.
Result<ModelFile> ReadModelFile(const std::string& path, const std::string& expected_kind);

// A tensor of the given shape, or an error naming it.
Result<Matrix> TakeTensor(const ModelFile& file, const std::string& name, Eigen::Index rows,
                          Eigen::Index cols);

}  // namespace hilumi::models

#endif  // HILUMI_MODELS_MODEL_FILE_H_
