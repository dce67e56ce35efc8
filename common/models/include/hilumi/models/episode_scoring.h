// Offline replay of a recorded episode through both HIL-UMI detectors.
//
// For every frame t of an episode:
//   - policy OOD: N chunks drawn from the policy at o_t (positive tag) are
//     compared with the human chunk H_t = (a_t .. a_{t+T-1}) by the Energy
//     Score; defined while t + T <= L. Trigger: ES > tau_P.
//   - advantage: for t >= K, A_t = f(o_{t-K}, o_t, c). Trigger: A_t < tau_A.
//   - progress from the start, f(o_0, o_t, c): the model's progress curve.
// Onsets are the frames where a trigger condition becomes true after being
// false (where a station would cue the operator).
// Threading: a pure computation over const models.
#ifndef HILUMI_MODELS_EPISODE_SCORING_H_
#define HILUMI_MODELS_EPISODE_SCORING_H_

#include <optional>
#include <vector>

#include "hilumi/math/energy_score.h"
#include "hilumi/models/advantage_model.h"
#include "hilumi/models/reference_policy.h"
#include "hilumi/models/training_data.h"

namespace hilumi::models {

struct ScoreOptions {
  double tau_p = math::kDefaultTauP;
  double tau_a = 0.0;
  size_t samples = 10;    // N
  size_t horizon_k = 50;  // K
  uint64_t seed = 1;
  math::ChunkWeights weights;
  bool keep_samples = false;  // keep the N drawn chunks per frame (for audits and re-checks)
};

struct FrameScore {
  size_t frame = 0;
  std::optional<math::EnergyScoreResult> energy;  // absent when t + T > L
  std::optional<double> advantage;                // absent when t < K
  double progress_from_start = 0.0;
  bool policy_triggered = false;
  bool advantage_triggered = false;
  std::vector<PoseChunk> samples;  // the N policy chunks ES was computed on, if kept
};

struct EpisodeScores {
  std::vector<FrameScore> frames;
  std::vector<size_t> policy_onsets;
  std::vector<size_t> advantage_onsets;
  size_t chunk_length = 0;
};

Result<EpisodeScores> ScoreEpisode(const EpisodeData& episode, const ReferencePolicy& policy,
                                   const AdvantageModel& advantage, const ScoreOptions& options);

// ES(H_t) at frame t of `episode`: the human chunk (a_t .. a_{t+T-1}) against `samples`
// chunks drawn from `policy` at o_t with the positive tag, drawn with the seed
// seed * 0x9E3779B97F4A7C15 + t (ScoreEpisode and the tau_P calibration use it, so both give
// the same value for one seed and frame). Needs t + T <= L. `drawn`, if given, receives the
// chunks.
Result<math::EnergyScoreResult> FrameEnergyScore(const EpisodeData& episode,
                                                 const ReferencePolicy& policy, size_t t,
                                                 size_t samples, uint64_t seed,
                                                 const math::ChunkWeights& weights,
                                                 std::vector<PoseChunk>* drawn = nullptr);

// math::Action of a stored pose, or an error naming `where`.
Result<math::Action> ToAction(const dataset::PoseVector& pose, const std::string& where);

}  // namespace hilumi::models

#endif  // HILUMI_MODELS_EPISODE_SCORING_H_
