// The openpi backend (hilumi/inference/openpi_backend.h): config, LoadPolicy
// and Sample(). The wire format is in openpi_protocol.cc, the connections in
// openpi_client.cc.
#include "hilumi/inference/openpi_backend.h"

#include <cmath>
#include <cstdlib>
#include <memory>
#include <set>
#include <string>
#include <utility>
#include <vector>

#include "backends.h"
#include "hilumi/config/yaml.h"
#include "openpi_client.h"
#include "openpi_protocol.h"

namespace hilumi::inference {
namespace {

constexpr uint32_t kMaxTimeoutMs = 600000;
constexpr uint32_t kMaxActionColumn = 4095;

class OpenpiPolicy final : public PolicyModel {
 public:
  OpenpiPolicy(OpenpiOptions options, std::unique_ptr<internal::OpenpiPool> pool)
      : options_(std::move(options)), pool_(std::move(pool)) {}

  void SetProgressHook(std::function<void()> progress) override {
    pool_->SetProgressHook(std::move(progress));
  }

  std::vector<Result<std::vector<msg::ActionChunk>>> Sample(
      std::span<const msg::PolicyRequest* const> batch) override {
    std::vector<Result<std::string>> payloads;
    payloads.reserve(batch.size());
    std::vector<internal::OpenpiPool::CallSpec> calls;
    for (size_t i = 0; i < batch.size(); ++i) {
      payloads.push_back(internal::EncodeObservation(*batch[i], options_));
      if (!payloads[i].ok()) continue;
      for (uint32_t k = 0; k < batch[i]->num_samples(); ++k) calls.push_back({&*payloads[i], i});
    }
    std::vector<Result<std::string>> replies = pool_->CallAll(calls);

    std::vector<Result<std::vector<msg::ActionChunk>>> out;
    out.reserve(batch.size());
    size_t next_reply = 0;
    for (size_t i = 0; i < batch.size(); ++i) {
      if (!payloads[i].ok()) {
        out.emplace_back(payloads[i].status());
        continue;
      }
      const msg::PolicyRequest& r = *batch[i];
      std::vector<msg::ActionChunk> chunks;
      Status failed;
      for (uint32_t k = 0; k < r.num_samples(); ++k) {
        Result<std::string>& reply = replies[next_reply++];
        if (!failed.ok()) continue;
        Result<msg::ActionChunk> chunk = ToChunk(reply, r);
        if (!chunk.ok()) {
          failed = chunk.status().WithContext("openpi sample " + std::to_string(k + 1) + " of " +
                                              std::to_string(r.num_samples()));
          continue;
        }
        chunks.push_back(std::move(*chunk));
      }
      if (failed.ok()) {
        out.emplace_back(std::move(chunks));
      } else {
        out.emplace_back(std::move(failed));
      }
    }
    return out;
  }

 private:
  Result<msg::ActionChunk> ToChunk(const Result<std::string>& reply,
                                   const msg::PolicyRequest& r) const {
    if (!reply.ok()) return reply.status();
    HILUMI_ASSIGN_OR_RETURN(internal::ActionMatrix actions, internal::DecodeActions(*reply));
    return internal::MapActions(actions, r.chunk_length(), options_, r.observation().state());
  }

  OpenpiOptions options_;
  std::unique_ptr<internal::OpenpiPool> pool_;
};

class OpenpiBackend final : public Backend {
 public:
  explicit OpenpiBackend(OpenpiOptions options) : options_(std::move(options)) {}
  std::string name() const override { return "openpi"; }

  Result<std::unique_ptr<PolicyModel>> LoadPolicy(const ModelSpec& spec) override {
    const std::string model = "model " + spec.version;
    std::string url = options_.url;
    if (spec.uri.starts_with("ws://") || spec.uri.starts_with("wss://")) {
      url = spec.uri;
    } else if (spec.uri.find("://") != std::string::npos) {
      return InvalidArgumentError(model + ": uri '" + spec.uri +
                                  "' is not a ws:// url of an openpi server");
    }
    if (url.empty()) {
      return InvalidArgumentError(model + ": no openpi server: its uri is not a ws:// url and " +
                                  "the backend config has no url");
    }
    auto server = internal::ParseWsUrl(url);
    if (!server.ok()) return server.status().WithContext(model);
    internal::ConnectionOptions c;
    c.server = *server;
    c.api_key = options_.api_key;
    c.connect_timeout = std::chrono::milliseconds(options_.connect_timeout_ms);
    c.request_timeout = std::chrono::milliseconds(options_.request_timeout_ms);
    c.reconnect_initial = std::chrono::milliseconds(options_.reconnect_initial_ms);
    c.reconnect_max = std::chrono::milliseconds(options_.reconnect_max_ms);
    auto pool = internal::OpenpiPool::Create(c, options_.connections);
    if (!pool.ok()) return pool.status().WithContext(model);
    return std::unique_ptr<PolicyModel>(new OpenpiPolicy(options_, std::move(*pool)));
  }

  Result<std::unique_ptr<AdvantageScorer>> LoadAdvantage(const ModelSpec& spec) override {
    return UnimplementedError("model " + spec.version +
                              ": openpi serves policies only; load advantage models with the "
                              "reference or onnx backend");
  }

 private:
  OpenpiOptions options_;
};

Status ValidateOptions(const OpenpiOptions& o, const std::string& where) {
  if (!o.url.empty())
    HILUMI_RETURN_IF_ERROR(internal::ParseWsUrl(o.url).status().WithContext(where));
  for (char ch : o.api_key) {
    if (ch < 0x21 || ch > 0x7e) {
      return InvalidArgumentError(where + ": api_key must be printable ASCII without spaces");
    }
  }
  if (o.connections < 1 || o.connections > kMaxSamples) {
    return InvalidArgumentError(where + ": connections must be 1.." + std::to_string(kMaxSamples) +
                                ", got " + std::to_string(o.connections));
  }
  for (auto [name, value] : {std::pair{"connect_timeout_ms", o.connect_timeout_ms},
                             std::pair{"request_timeout_ms", o.request_timeout_ms}}) {
    if (value < 1 || value > kMaxTimeoutMs) {
      return InvalidArgumentError(where + ": " + name + " must be 1.." +
                                  std::to_string(kMaxTimeoutMs) + ", got " + std::to_string(value));
    }
  }
  if (o.reconnect_max_ms < o.reconnect_initial_ms || o.reconnect_max_ms > kMaxTimeoutMs) {
    return InvalidArgumentError(where + ": reconnect_max_ms must be reconnect_initial_ms.." +
                                std::to_string(kMaxTimeoutMs));
  }
  if (o.image_width < 1 || o.image_width > kMaxImageSide || o.image_height < 1 ||
      o.image_height > kMaxImageSide) {
    return InvalidArgumentError(where + ": image_width and image_height must be 1.." +
                                std::to_string(kMaxImageSide));
  }
  std::set<std::string> keys;
  for (const std::string* key : {&o.image_key, &o.wrist_image_key, &o.state_key, &o.prompt_key}) {
    if (!key->empty() && !keys.insert(*key).second) {
      return InvalidArgumentError(where + ": observation key '" + *key + "' is used twice");
    }
  }
  std::set<uint32_t> columns(o.action_columns.begin(), o.action_columns.end());
  if (columns.size() != o.action_columns.size() || *columns.rbegin() > kMaxActionColumn) {
    return InvalidArgumentError(where + ": action_columns must be 8 different columns in 0.." +
                                std::to_string(kMaxActionColumn));
  }
  return Status::Ok();
}

Status ReadColumns(const YAML::Node& config, const std::string& where, OpenpiOptions* o) {
  const YAML::Node node = config["action_columns"];
  if (!node) return Status::Ok();
  const std::string field = config::FieldName(config, where, "action_columns");
  if (!node.IsSequence() || node.size() != o->action_columns.size()) {
    return InvalidArgumentError(field +
                                " must be a list of 8 column indices (px, py, pz, qw, qx, qy, "
                                "qz, gripper)");
  }
  for (size_t i = 0; i < node.size(); ++i) {
    const YAML::Node item = node[i];
    long double v = -1;
    try {
      v = item.as<long double>();
    } catch (const YAML::Exception&) {
    }
    if (!item.IsScalar() || v != std::floor(v) || v < 0 || v > kMaxActionColumn) {
      return InvalidArgumentError(field + "[" + std::to_string(i) + "] must be a column index 0.." +
                                  std::to_string(kMaxActionColumn));
    }
    o->action_columns[i] = static_cast<uint32_t>(v);
  }
  return Status::Ok();
}

}  // namespace

Result<OpenpiOptions> ParseOpenpiOptions(const YAML::Node& config) {
  const std::string where = "backend (openpi)";
  HILUMI_RETURN_IF_ERROR(config::OnlyKeys(
      config, where,
      {"url", "api_key", "api_key_env", "connections", "connect_timeout_ms", "request_timeout_ms",
       "reconnect_initial_ms", "reconnect_max_ms", "image_width", "image_height", "image_key",
       "wrist_image_key", "state_key", "prompt_key", "action_columns", "action_positions"}));
  OpenpiOptions o;
  std::string api_key_env, positions = "absolute";
  HILUMI_RETURN_IF_ERROR(config::Get(config, "url", &o.url, where));
  HILUMI_RETURN_IF_ERROR(config::Get(config, "api_key", &o.api_key, where));
  HILUMI_RETURN_IF_ERROR(config::Get(config, "api_key_env", &api_key_env, where));
  HILUMI_RETURN_IF_ERROR(config::Get(config, "connections", &o.connections, where));
  HILUMI_RETURN_IF_ERROR(config::Get(config, "connect_timeout_ms", &o.connect_timeout_ms, where));
  HILUMI_RETURN_IF_ERROR(config::Get(config, "request_timeout_ms", &o.request_timeout_ms, where));
  HILUMI_RETURN_IF_ERROR(
      config::Get(config, "reconnect_initial_ms", &o.reconnect_initial_ms, where));
  HILUMI_RETURN_IF_ERROR(config::Get(config, "reconnect_max_ms", &o.reconnect_max_ms, where));
  HILUMI_RETURN_IF_ERROR(config::Get(config, "image_width", &o.image_width, where));
  HILUMI_RETURN_IF_ERROR(config::Get(config, "image_height", &o.image_height, where));
  HILUMI_RETURN_IF_ERROR(config::Get(config, "image_key", &o.image_key, where));
  HILUMI_RETURN_IF_ERROR(config::Get(config, "wrist_image_key", &o.wrist_image_key, where));
  HILUMI_RETURN_IF_ERROR(config::Get(config, "state_key", &o.state_key, where));
  HILUMI_RETURN_IF_ERROR(config::Get(config, "prompt_key", &o.prompt_key, where));
  HILUMI_RETURN_IF_ERROR(ReadColumns(config, where, &o));
  HILUMI_RETURN_IF_ERROR(config::Get(config, "action_positions", &positions, where));
  if (positions == "delta") {
    o.action_positions = OpenpiPositions::kDelta;
  } else if (positions != "absolute") {
    return InvalidArgumentError(config::FieldName(config, where, "action_positions") +
                                " must be absolute or delta, got '" + positions + "'");
  }
  if (!api_key_env.empty()) {
    if (!o.api_key.empty()) {
      return InvalidArgumentError(where + ": give api_key or api_key_env, not both");
    }
    const char* value = std::getenv(api_key_env.c_str());
    if (value == nullptr || *value == '\0') {
      return InvalidArgumentError(where + ": api_key_env names " + api_key_env +
                                  ", which is not set or empty");
    }
    o.api_key = value;
  }
  HILUMI_RETURN_IF_ERROR(ValidateOptions(o, where));
  return o;
}

Result<std::unique_ptr<Backend>> CreateOpenpiBackend(const OpenpiOptions& options) {
  HILUMI_RETURN_IF_ERROR(ValidateOptions(options, "openpi backend"));
  return std::unique_ptr<Backend>(new OpenpiBackend(options));
}

namespace internal {

Result<std::unique_ptr<Backend>> CreateOpenpiBackend(const YAML::Node& config) {
  HILUMI_ASSIGN_OR_RETURN(OpenpiOptions options, ParseOpenpiOptions(config));
  return inference::CreateOpenpiBackend(options);
}

}  // namespace internal
}  // namespace hilumi::inference
