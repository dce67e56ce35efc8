// The reference backend: the built-in CPU models of common/models that the
// trainer bridge trains (docs/reference-models.md). A version's uri is the
// path of its model file; its sha256, when given, must match the file.
//
// Config (all optional):
//   seed: 1   # mixed with each request's frame id, so a repeated request gets the same samples
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "backends.h"
#include "hilumi/base/sha256.h"
#include "hilumi/config/yaml.h"
#include "hilumi/inference/observation.h"
#include "hilumi/models/advantage_model.h"
#include "hilumi/models/features.h"
#include "hilumi/models/reference_policy.h"

namespace hilumi::inference::internal {
namespace {

Result<Eigen::VectorXd> Features(const msg::Observation& o) {
  return models::ObservationFeatures(o.wrist().data(), o.third().data(), PoseFromMsg(o.state()));
}

uint64_t FrameSeed(uint64_t seed, const msg::FrameId& id) {
  uint64_t h = seed ^ 0x9e3779b97f4a7c15ULL;
  for (unsigned char c : id.site() + "/" + id.station() + "/" + id.episode()) {
    h = (h ^ c) * 0x100000001b3ULL;
  }
  return h ^ (id.frame() * 0xbf58476d1ce4e5b9ULL);
}

Status CheckArtifact(const ModelSpec& spec) {
  if (spec.uri.empty()) {
    return InvalidArgumentError("model " + spec.version +
                                ": no model file given (--policy-model / --advantage-model, or "
                                "models[].uri in the config)");
  }
  if (spec.sha256.empty()) return Status::Ok();
  HILUMI_ASSIGN_OR_RETURN(std::string actual, Sha256File(spec.uri));
  if (actual != spec.sha256) {
    return DataLossError("model " + spec.version + ": " + spec.uri + " has SHA-256 " + actual +
                         ", the announcement says " + spec.sha256);
  }
  return Status::Ok();
}

class ReferencePolicyModel final : public PolicyModel {
 public:
  ReferencePolicyModel(models::ReferencePolicy policy, uint64_t seed)
      : policy_(std::move(policy)), seed_(seed) {}

  std::vector<Result<std::vector<msg::ActionChunk>>> Sample(
      std::span<const msg::PolicyRequest* const> batch) override {
    std::vector<Result<std::vector<msg::ActionChunk>>> out;
    out.reserve(batch.size());
    for (const msg::PolicyRequest* r : batch) out.emplace_back(One(*r));
    return out;
  }

 private:
  Result<std::vector<msg::ActionChunk>> One(const msg::PolicyRequest& r) const {
    if (r.chunk_length() != policy_.chunk_length()) {
      return InvalidArgumentError("chunk_length " + std::to_string(r.chunk_length()) +
                                  ": this policy produces chunks of " +
                                  std::to_string(policy_.chunk_length()));
    }
    HILUMI_ASSIGN_OR_RETURN(Eigen::VectorXd features, Features(r.observation()));
    HILUMI_ASSIGN_OR_RETURN(
        std::vector<models::PoseChunk> chunks,
        policy_.Sample(features, PoseFromMsg(r.observation().state()), r.prompt(), r.num_samples(),
                       FrameSeed(seed_, r.observation().id())));
    std::vector<msg::ActionChunk> result(chunks.size());
    for (size_t k = 0; k < chunks.size(); ++k) {
      for (const dataset::PoseVector& v : chunks[k]) result[k].actions().push_back(PoseToMsg(v));
    }
    return result;
  }

  models::ReferencePolicy policy_;
  uint64_t seed_;
};

class ReferenceScorer final : public AdvantageScorer {
 public:
  explicit ReferenceScorer(models::AdvantageModel model) : model_(std::move(model)) {}
  std::vector<Result<double>> Score(std::span<const msg::AdvantageRequest* const> batch) override {
    std::vector<Result<double>> out;
    out.reserve(batch.size());
    for (const msg::AdvantageRequest* r : batch) out.emplace_back(One(*r));
    return out;
  }

 private:
  Result<double> One(const msg::AdvantageRequest& r) const {
    auto earlier = Features(r.earlier());
    if (!earlier.ok()) return earlier.status().WithContext("earlier");
    auto current = Features(r.current());
    if (!current.ok()) return current.status().WithContext("current");
    return model_.Predict(*earlier, *current, r.prompt());
  }
  models::AdvantageModel model_;
};

class ReferenceBackend final : public Backend {
 public:
  explicit ReferenceBackend(uint64_t seed) : seed_(seed) {}
  std::string name() const override { return "reference"; }

  Result<std::unique_ptr<PolicyModel>> LoadPolicy(const ModelSpec& spec) override {
    HILUMI_RETURN_IF_ERROR(CheckArtifact(spec));
    auto policy = models::ReferencePolicy::Load(spec.uri);
    if (!policy.ok()) return policy.status().WithContext("model " + spec.version);
    return std::unique_ptr<PolicyModel>(new ReferencePolicyModel(std::move(*policy), seed_));
  }
  Result<std::unique_ptr<AdvantageScorer>> LoadAdvantage(const ModelSpec& spec) override {
    HILUMI_RETURN_IF_ERROR(CheckArtifact(spec));
    auto model = models::AdvantageModel::Load(spec.uri);
    if (!model.ok()) return model.status().WithContext("model " + spec.version);
    return std::unique_ptr<AdvantageScorer>(new ReferenceScorer(std::move(*model)));
  }

 private:
  uint64_t seed_;
};

}  // namespace

Result<std::unique_ptr<Backend>> CreateReferenceBackend(const YAML::Node& config) {
  const std::string where = "backend (reference)";
  HILUMI_RETURN_IF_ERROR(config::OnlyKeys(config, where, {"seed"}));
  uint64_t seed = 1;
  HILUMI_RETURN_IF_ERROR(config::Get(config, "seed", &seed, where));
  return std::unique_ptr<Backend>(new ReferenceBackend(seed));
}

}  // namespace hilumi::inference::internal
