// The synthetic backend: no model, a configurable latency and an output that
// is a pure function of the request, for load tests and for tests that must
// tell which request an answer belongs to.
//
// Config (all optional):
//   latency_ms: 0          # per model call (one call per micro-batch)
//   latency_jitter_ms: 0   # + uniform [0, jitter) per call
//   per_request_ms: 0      # + this per request in the batch
//   load_ms: 0             # time to "load" a version
//   step_m: 0.001          # chunk k, step j: state.position + (j + 1) * step_m along x
//   noise_m: 0.0           # + a deterministic offset in [-noise, noise] per sample and axis
//   advantage: 0.5         # score returned for every advantage request
//   seed: 1
//   refuse_prompt: ""      # a request whose prompt contains this (non-empty) word is
//                          # answered INVALID_ARGUMENT, as a real model refuses bad input
#include <chrono>
#include <cstdint>
#include <memory>
#include <mutex>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "backends.h"
#include "hilumi/config/yaml.h"

namespace hilumi::inference::internal {
namespace {

struct SyntheticOptions {
  double latency_ms = 0.0;
  double latency_jitter_ms = 0.0;
  double per_request_ms = 0.0;
  double load_ms = 0.0;
  double step_m = 0.001;
  double noise_m = 0.0;
  double advantage = 0.5;
  uint64_t seed = 1;
  std::string refuse_prompt;
};

// The backend-level refusal of refuse_prompt (a stand-in for a corrupt image).
template <typename Req>
Status Refusal(const SyntheticOptions& o, const Req& r) {
  if (!o.refuse_prompt.empty() && r.prompt().find(o.refuse_prompt) != std::string::npos) {
    return InvalidArgumentError("the synthetic model refuses prompts containing '" +
                                o.refuse_prompt + "'");
  }
  return Status::Ok();
}

// splitmix64: a fixed, platform-independent mix, so outputs repeat exactly.
uint64_t Mix(uint64_t x) {
  x += 0x9e3779b97f4a7c15ULL;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
  return x ^ (x >> 31);
}

uint64_t HashString(uint64_t h, const std::string& s) {
  for (unsigned char c : s) h = Mix(h ^ c);
  return h;
}

// In [-1, 1).
double Unit(uint64_t h) { return static_cast<double>(h >> 11) * 0x1.0p-52 - 1.0; }

class Latency {
 public:
  explicit Latency(const SyntheticOptions& o) : options_(o), rng_(o.seed) {}
  void Wait(size_t requests) {
    double ms = options_.latency_ms + options_.per_request_ms * static_cast<double>(requests);
    if (options_.latency_jitter_ms > 0) {
      std::lock_guard<std::mutex> lock(mutex_);
      ms += std::uniform_real_distribution<double>(0.0, options_.latency_jitter_ms)(rng_);
    }
    if (ms > 0) std::this_thread::sleep_for(std::chrono::duration<double, std::milli>(ms));
  }

 private:
  SyntheticOptions options_;
  std::mutex mutex_;
  std::mt19937_64 rng_;
};

class SyntheticPolicy final : public PolicyModel {
 public:
  SyntheticPolicy(const SyntheticOptions& o, std::string version)
      : options_(o), latency_(o), version_hash_(HashString(o.seed, version)) {}

  std::vector<Result<std::vector<msg::ActionChunk>>> Sample(
      std::span<const msg::PolicyRequest* const> batch) override {
    latency_.Wait(batch.size());
    std::vector<Result<std::vector<msg::ActionChunk>>> out;
    out.reserve(batch.size());
    for (const msg::PolicyRequest* r : batch) {
      if (Status refused = Refusal(options_, *r); !refused.ok()) {
        out.emplace_back(std::move(refused));
      } else {
        out.emplace_back(One(*r));
      }
    }
    return out;
  }

 private:
  std::vector<msg::ActionChunk> One(const msg::PolicyRequest& r) const {
    const msg::FrameId& id = r.observation().id();
    uint64_t h = HashString(version_hash_, id.site() + "/" + id.station() + "/" + id.episode());
    h = Mix(h ^ id.frame());
    std::vector<msg::ActionChunk> chunks(r.num_samples());
    for (uint32_t k = 0; k < r.num_samples(); ++k) {
      const uint64_t hk = Mix(h ^ (k + 1));
      const double dx = options_.noise_m * Unit(Mix(hk ^ 1));
      const double dy = options_.noise_m * Unit(Mix(hk ^ 2));
      const double dz = options_.noise_m * Unit(Mix(hk ^ 3));
      chunks[k].actions().resize(r.chunk_length());
      for (uint32_t j = 0; j < r.chunk_length(); ++j) {
        msg::ActionPose p = r.observation().state();
        p.position().x(p.position().x() + options_.step_m * (j + 1) + dx);
        p.position().y(p.position().y() + dy);
        p.position().z(p.position().z() + dz);
        chunks[k].actions()[j] = p;
      }
    }
    return chunks;
  }

  SyntheticOptions options_;
  Latency latency_;
  uint64_t version_hash_;
};

class SyntheticScorer final : public AdvantageScorer {
 public:
  explicit SyntheticScorer(const SyntheticOptions& o) : options_(o), latency_(o) {}
  std::vector<Result<double>> Score(std::span<const msg::AdvantageRequest* const> batch) override {
    latency_.Wait(batch.size());
    std::vector<Result<double>> out;
    for (const msg::AdvantageRequest* r : batch) {
      Status refused = Refusal(options_, *r);
      out.emplace_back(refused.ok() ? Result<double>(options_.advantage)
                                    : Result<double>(std::move(refused)));
    }
    return out;
  }

 private:
  SyntheticOptions options_;
  Latency latency_;
};

class SyntheticBackend final : public Backend {
 public:
  explicit SyntheticBackend(const SyntheticOptions& o) : options_(o) {}
  std::string name() const override { return "synthetic"; }
  Result<std::unique_ptr<PolicyModel>> LoadPolicy(const ModelSpec& spec) override {
    WaitLoad();
    return std::unique_ptr<PolicyModel>(new SyntheticPolicy(options_, spec.version));
  }
  Result<std::unique_ptr<AdvantageScorer>> LoadAdvantage(const ModelSpec&) override {
    WaitLoad();
    return std::unique_ptr<AdvantageScorer>(new SyntheticScorer(options_));
  }

 private:
  void WaitLoad() const {
    if (options_.load_ms > 0) {
      std::this_thread::sleep_for(std::chrono::duration<double, std::milli>(options_.load_ms));
    }
  }
  SyntheticOptions options_;
};

}  // namespace

Result<std::unique_ptr<Backend>> CreateSyntheticBackend(const YAML::Node& config) {
  const std::string where = "backend (synthetic)";
  HILUMI_RETURN_IF_ERROR(
      config::OnlyKeys(config, where,
                       {"latency_ms", "latency_jitter_ms", "per_request_ms", "load_ms", "step_m",
                        "noise_m", "advantage", "seed", "refuse_prompt"}));
  SyntheticOptions o;
  HILUMI_RETURN_IF_ERROR(config::Get(config, "latency_ms", &o.latency_ms, where));
  HILUMI_RETURN_IF_ERROR(config::Get(config, "latency_jitter_ms", &o.latency_jitter_ms, where));
  HILUMI_RETURN_IF_ERROR(config::Get(config, "per_request_ms", &o.per_request_ms, where));
  HILUMI_RETURN_IF_ERROR(config::Get(config, "load_ms", &o.load_ms, where));
  HILUMI_RETURN_IF_ERROR(config::Get(config, "step_m", &o.step_m, where));
  HILUMI_RETURN_IF_ERROR(config::Get(config, "noise_m", &o.noise_m, where));
  HILUMI_RETURN_IF_ERROR(config::Get(config, "advantage", &o.advantage, where));
  HILUMI_RETURN_IF_ERROR(config::Get(config, "seed", &o.seed, where));
  HILUMI_RETURN_IF_ERROR(config::Get(config, "refuse_prompt", &o.refuse_prompt, where));
  for (double v : {o.latency_ms, o.latency_jitter_ms, o.per_request_ms, o.load_ms, o.noise_m}) {
    if (v < 0) return InvalidArgumentError(where + ": times and noise must be >= 0");
  }
  if (o.latency_ms + o.latency_jitter_ms > 60000 || o.load_ms > 600000) {
    return InvalidArgumentError(where + ": latency above 60 s or load above 600 s");
  }
  return std::unique_ptr<Backend>(new SyntheticBackend(o));
}

}  // namespace hilumi::inference::internal
