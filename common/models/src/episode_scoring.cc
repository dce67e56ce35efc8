#include "hilumi/models/episode_scoring.h"

#include <array>
#include <cmath>

#include "hilumi/math/advantage.h"
#include "hilumi/models/calibration.h"

namespace hilumi::models {

Result<math::Action> ToAction(const dataset::PoseVector& pose, const std::string& where) {
  std::array<double, dataset::kPoseSize> flat;
  for (int i = 0; i < dataset::kPoseSize; ++i) flat[i] = pose[i];
  return math::MakeAction(flat, where);
}

Result<math::EnergyScoreResult> FrameEnergyScore(const EpisodeData& e,
                                                 const ReferencePolicy& policy, size_t t,
                                                 size_t samples, uint64_t seed,
                                                 const math::ChunkWeights& weights,
                                                 std::vector<PoseChunk>* drawn) {
  const size_t t_len = policy.chunk_length();
  if (t + t_len > e.size()) {
    return InvalidArgumentError("frame " + std::to_string(t) + ": a chunk of " +
                                std::to_string(t_len) +
                                " actions needs t + T <= L = " + std::to_string(e.size()));
  }
  math::Chunk human;
  for (size_t k = 0; k < t_len; ++k) {
    HILUMI_ASSIGN_OR_RETURN(math::Action a,
                            ToAction(e.action[t + k], "action[" + std::to_string(t + k) + "]"));
    human.push_back(a);
  }
  const Eigen::VectorXd ft = e.features.row(static_cast<Eigen::Index>(t)).transpose();
  HILUMI_ASSIGN_OR_RETURN(auto chunks,
                          policy.Sample(ft, e.qpos[t], TaggedPromptText(e.meta.task, true), samples,
                                        seed * 0x9E3779B97F4A7C15ull + t));
  std::vector<math::Chunk> converted;
  for (const auto& chunk : chunks) {
    math::Chunk c;
    for (const auto& pose : chunk) {
      HILUMI_ASSIGN_OR_RETURN(math::Action a, ToAction(pose, "policy sample"));
      c.push_back(a);
    }
    converted.push_back(std::move(c));
  }
  HILUMI_ASSIGN_OR_RETURN(math::EnergyScoreResult es, math::EnergyScore(converted, human, weights));
  if (drawn) *drawn = std::move(chunks);
  return es;
}

Result<EpisodeScores> ScoreEpisode(const EpisodeData& e, const ReferencePolicy& policy,
                                   const AdvantageModel& advantage, const ScoreOptions& o) {
  if (o.samples < 2 || o.samples > math::kMaxSamples) {
    return InvalidArgumentError("--samples must be in 2.." + std::to_string(math::kMaxSamples) +
                                " for the Energy Score");
  }
  if (o.horizon_k == 0) return InvalidArgumentError("--horizon-k must be >= 1");
  if (!std::isfinite(o.tau_p) || !std::isfinite(o.tau_a)) {
    return InvalidArgumentError("tau_P and tau_A must be finite");
  }
  HILUMI_RETURN_IF_ERROR(math::ValidateWeights(o.weights));
  EpisodeScores out;
  out.chunk_length = policy.chunk_length();
  const size_t t_len = policy.chunk_length();
  const Eigen::VectorXd f0 = e.features.row(0).transpose();
  // A_t = f(o_{t-K}, o_t, c) is the K-apart advantage of the pair starting at t - K.
  const std::vector<double> k_apart = KApartAdvantages(advantage, e, o.horizon_k);
  bool policy_was = false, advantage_was = false;
  for (size_t t = 0; t < e.size(); ++t) {
    FrameScore s;
    s.frame = t;
    const Eigen::VectorXd ft = e.features.row(static_cast<Eigen::Index>(t)).transpose();
    s.progress_from_start = advantage.Predict(f0, ft, e.meta.task);
    if (t + t_len <= e.size()) {
      std::vector<PoseChunk> drawn;
      HILUMI_ASSIGN_OR_RETURN(math::EnergyScoreResult es,
                              FrameEnergyScore(e, policy, t, o.samples, o.seed, o.weights, &drawn));
      s.energy = es;
      if (o.keep_samples) s.samples = std::move(drawn);
      s.policy_triggered = math::PolicyOodTriggered(es.energy_score, o.tau_p);
    }
    if (t >= o.horizon_k) {
      s.advantage = k_apart[t - o.horizon_k];
      s.advantage_triggered = math::AdvantageTriggered(*s.advantage, o.tau_a);
    }
    if (s.policy_triggered && !policy_was) out.policy_onsets.push_back(t);
    if (s.advantage_triggered && !advantage_was) out.advantage_onsets.push_back(t);
    policy_was = s.policy_triggered;
    advantage_was = s.advantage_triggered;
    out.frames.push_back(s);
  }
  return out;
}

}  // namespace hilumi::models
