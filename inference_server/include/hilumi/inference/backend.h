// The interface every inference backend implements (reference, openpi, onnx,
// synthetic), and the registry that builds one by name from its config.
//
// A Backend loads model versions; a loaded version is a PolicyModel or an
// AdvantageScorer. The server (server.h) validates each request's header,
// sizes and pose before a backend sees it (ValidatePolicyRequest below), then
// hands the model a micro-batch: one call with every request that arrived
// within the batching window. A model returns one result per request, in
// order. An error result of code INVALID_ARGUMENT means the request itself
// was bad (e.g. a JPEG that does not decode) and is answered
// REPLY_INVALID_ARGUMENT; any other code is answered REPLY_INTERNAL. A result
// must never depend on another request of the same batch.
//
// Output frame: chunks are absolute poses in the request's task frame (the
// frame of Observation.state), T = request.chunk_length actions each, N =
// request.num_samples chunks, quaternions unit length (w, x, y, z), gripper
// in [0, 1].
//
// Threading: Load* may be called from any thread, also while other loaded
// models run. Sample()/Score() of one model are called by one worker thread
// at a time; different models may run at once.
#ifndef HILUMI_INFERENCE_BACKEND_H_
#define HILUMI_INFERENCE_BACKEND_H_

#include <yaml-cpp/yaml.h>

#include <functional>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "hilumi/base/status.h"
#include "hilumi/inference.h"
#include "hilumi/status.h"

namespace hilumi::inference {

// What a backend is asked to load (from msg::ModelVersion or the server config).
struct ModelSpec {
  std::string version;                      // model_version, unique in the pool
  msg::ModelKind kind = msg::MODEL_POLICY;  // which of the two models it is
  std::string uri;                          // file path or URI the backend understands
  std::string sha256;  // expected SHA-256 of the artifact file ("" = unchecked)
};

// A loaded policy version pi_theta.
class PolicyModel {
 public:
  virtual ~PolicyModel() = default;
  // For each request: request.num_samples chunks of request.chunk_length absolute poses.
  virtual std::vector<Result<std::vector<msg::ActionChunk>>> Sample(
      std::span<const msg::PolicyRequest* const> batch) = 0;
  // A backend whose Sample() is many smaller steps (openpi: N websocket calls
  // per request) calls `progress` after each step, from any thread, so that a
  // long call that keeps making progress is not taken for a hung one. The
  // server sets it once, before the first Sample(). Default: no steps.
  virtual void SetProgressHook(std::function<void()> progress) { (void)progress; }
};

// A loaded advantage-model version f_psi.
class AdvantageScorer {
 public:
  virtual ~AdvantageScorer() = default;
  // For each request: A = f(o_{t-K}, o_t, c).
  virtual std::vector<Result<double>> Score(
      std::span<const msg::AdvantageRequest* const> batch) = 0;
};

class Backend {
 public:
  virtual ~Backend() = default;
  // "reference", "openpi", "onnx" or "synthetic": what ServerStatus.backend says.
  virtual std::string name() const = 0;
  // Loads one version; UNIMPLEMENTED if this backend has no such kind of model
  // (openpi serves policies only), NOT_FOUND / DATA_LOSS for a missing or
  // damaged artifact.
  virtual Result<std::unique_ptr<PolicyModel>> LoadPolicy(const ModelSpec& spec) = 0;
  virtual Result<std::unique_ptr<AdvantageScorer>> LoadAdvantage(const ModelSpec& spec) = 0;
};

// The backend `name` configured by `config` (the `backend:` map of the server
// config; null = defaults). INVALID_ARGUMENT names an unknown backend or a bad
// field.
Result<std::unique_ptr<Backend>> CreateBackend(const std::string& name, const YAML::Node& config);

// Every backend name CreateBackend knows, for --help and errors.
std::vector<std::string> BackendNames();

// Limits a server enforces before any backend runs.
inline constexpr uint32_t kMaxSamples = 64;        // N
inline constexpr uint32_t kMaxChunkLength = 256;   // T
inline constexpr size_t kMaxImageBytes = 4 << 20;  // one encoded camera frame
inline constexpr uint32_t kMaxImageSide = 4096;    // declared width / height

// INVALID_ARGUMENT naming the first bad field: N in 2..kMaxSamples, T in
// 1..kMaxChunkLength, both images present (jpeg or png, at most
// kMaxImageBytes, declared sides 1..kMaxImageSide), a finite pose with a unit
// quaternion (|q| within 1e-3 of 1) and gripper opening in [0, 1].
Status ValidatePolicyRequest(const msg::PolicyRequest& request);
// The same checks for both observations; K >= 1.
Status ValidateAdvantageRequest(const msg::AdvantageRequest& request);

}  // namespace hilumi::inference

#endif  // HILUMI_INFERENCE_BACKEND_H_
