#include "hilumi/models/model_file.h"

#include <cstring>

#include "hilumi/base/file_util.h"
#include "hilumi/base/json.h"
#include "hilumi/base/sha256.h"
#include "hilumi/models/features.h"

namespace hilumi::models {
namespace {

constexpr char kMagic[8] = {'H', 'L', 'M', 'O', 'D', 'E', 'L', '1'};
// 2: policies may carry the local correction (local_neighbours, local_ridge), which a build
// reading only version 1 would silently leave out; version-1 files still load.
constexpr int64_t kFormatVersion = 2;
constexpr int64_t kOldestFormatVersion = 1;
constexpr size_t kTrailer = 64;  // hex SHA-256 of the bytes before it

void PutU64(std::string& out, uint64_t v) {
  for (int i = 0; i < 8; ++i) out.push_back(static_cast<char>((v >> (8 * i)) & 0xff));
}

uint64_t GetU64(const std::string& in, size_t at) {
  uint64_t v = 0;
  for (int i = 0; i < 8; ++i)
    v |= static_cast<uint64_t>(static_cast<uint8_t>(in[at + i])) << (8 * i);
  return v;
}

}  // namespace

Status WriteModelFile(const std::string& path, ModelFile& file) {
  nlohmann::json header = file.header;
  header["kind"] = file.kind;
  header["format_version"] = kFormatVersion;
  header["feature_spec"] = kFeatureSpec;
  std::string payload;
  nlohmann::json tensors = nlohmann::json::array();
  for (const auto& [name, m] : file.tensors) {
    tensors.push_back(
        {{"name", name}, {"rows", m.rows()}, {"cols", m.cols()}, {"offset", payload.size()}});
    payload.append(reinterpret_cast<const char*>(m.data()), sizeof(double) * m.size());
  }
  header["tensors"] = tensors;
  const std::string header_text = header.dump();
  std::string bytes(kMagic, sizeof kMagic);
  PutU64(bytes, header_text.size());
  bytes += header_text;
  PutU64(bytes, payload.size());
  bytes += payload;
  bytes += Sha256Hex(bytes.data(), bytes.size());
  if (bytes.size() > kMaxModelFileBytes) {
    return InvalidArgumentError(path + ": the model would be " + std::to_string(bytes.size()) +
                                " bytes, more than model files may have (1 GiB); it would not "
                                "load again");
  }
  HILUMI_RETURN_IF_ERROR(WriteFileAtomically(path, bytes));
  file.header = header;
  file.sha256 = Sha256Hex(bytes.data(), bytes.size());
  return Status::Ok();
}

Result<ModelFile> ReadModelFile(const std::string& path, const std::string& expected_kind) {
  HILUMI_ASSIGN_OR_RETURN(std::string bytes, ReadFileBytes(path, kMaxModelFileBytes));
  auto corrupt = [&](const std::string& why) {
    return DataLossError("model file " + path + " is corrupt or truncated: " + why);
  };
  if (bytes.size() < sizeof kMagic + 16 + kTrailer || std::memcmp(bytes.data(), kMagic, 8) != 0) {
    return InvalidArgumentError("model file " + path +
                                ": not a hilumi model (magic HLMODEL1 missing)");
  }
  const uint64_t header_len = GetU64(bytes, 8);
  if (header_len > bytes.size() - 8 - 16 - kTrailer) return corrupt("header length out of range");
  const size_t payload_at = 16 + header_len + 8;
  const uint64_t payload_len = GetU64(bytes, 16 + header_len);
  if (payload_len != bytes.size() - payload_at - kTrailer)
    return corrupt("payload length mismatch");
  const std::string expected = Sha256Hex(bytes.data(), bytes.size() - kTrailer);
  if (bytes.compare(bytes.size() - kTrailer, kTrailer, expected) != 0) {
    return corrupt("SHA-256 mismatch");
  }
  ModelFile file;
  auto header = ParseJson(std::string_view(bytes).substr(16, header_len), "header");
  if (!header.ok()) return corrupt(header.status().message());
  if (!header->is_object()) return corrupt("header: not a JSON object");
  file.header = std::move(*header);
  try {
    file.kind = file.header.at("kind").get<std::string>();
    const int64_t version = file.header.at("format_version").get<int64_t>();
    if (version < kOldestFormatVersion || version > kFormatVersion) {
      return InvalidArgumentError("model file " + path + ": format_version " +
                                  file.header["format_version"].dump() + ", this build reads " +
                                  std::to_string(kOldestFormatVersion) + " to " +
                                  std::to_string(kFormatVersion));
    }
    const std::string spec = file.header.at("feature_spec").get<std::string>();
    if (spec != kFeatureSpec) {
      return InvalidArgumentError("model file " + path + ": trained on features '" + spec +
                                  "', this build computes '" + kFeatureSpec + "'");
    }
    const nlohmann::json& tensors = file.header.at("tensors");
    if (!tensors.is_array()) return corrupt("header: tensors is not an array");
    const uint64_t max_elements = payload_len / sizeof(double);
    for (const auto& t : tensors) {
      const nlohmann::json& jr = t.at("rows");
      const nlohmann::json& jc = t.at("cols");
      const nlohmann::json& jo = t.at("offset");
      if (!jr.is_number_unsigned() || !jc.is_number_unsigned() || !jo.is_number_unsigned()) {
        return corrupt("tensor shape or offset is not a non-negative integer");
      }
      const uint64_t rows = jr.get<uint64_t>(), cols = jc.get<uint64_t>();
      const uint64_t offset = jo.get<uint64_t>();
      // Checked without overflow: rows * cols doubles must fit in the payload after offset.
      if (rows > max_elements || cols > max_elements || offset > payload_len ||
          (rows != 0 && cols > max_elements / rows) ||
          rows * cols * sizeof(double) > payload_len - offset) {
        return corrupt("tensor out of range");
      }
      const std::string name = t.at("name").get<std::string>();
      if (file.tensors.count(name)) return corrupt("tensor '" + name + "' appears twice");
      Matrix m(static_cast<Eigen::Index>(rows), static_cast<Eigen::Index>(cols));
      if (m.size() > 0) {
        std::memcpy(m.data(), bytes.data() + payload_at + offset, rows * cols * sizeof(double));
      }
      file.tensors[name] = std::move(m);
    }
  } catch (const nlohmann::json::exception& e) {
    return corrupt(std::string("header: ") + e.what());
  }
  if (!expected_kind.empty() && file.kind != expected_kind) {
    auto article = [](const std::string& k) {
      return k.find_first_of("aeiou") == 0 ? "an " : "a ";
    };
    return InvalidArgumentError("model file " + path + " is " + article(file.kind) + file.kind +
                                " model, expected " + article(expected_kind) + expected_kind +
                                " model");
  }
  file.sha256 = Sha256Hex(bytes.data(), bytes.size());
  return file;
}

Result<Matrix> TakeTensor(const ModelFile& file, const std::string& name, Eigen::Index rows,
                          Eigen::Index cols) {
  auto it = file.tensors.find(name);
  if (it == file.tensors.end()) return DataLossError("model tensor '" + name + "' is missing");
  if ((rows >= 0 && it->second.rows() != rows) || (cols >= 0 && it->second.cols() != cols)) {
    return DataLossError("model tensor '" + name + "' is " + std::to_string(it->second.rows()) +
                         "x" + std::to_string(it->second.cols()) + ", expected " +
                         std::to_string(rows) + "x" + std::to_string(cols));
  }
  return it->second;
}

}  // namespace hilumi::models
