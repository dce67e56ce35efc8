// The reference policy pi_theta: a stochastic kernel-weighted nearest-
// neighbour policy over the training mixture, conditioned on the advantage-
// tagged prompt c^b (SPEC "Policy update (ACBC)").
//
// Training ("indexing"): every sample is (features of o_t, the next T actions
// relative to the pose at t, the ACBC label b, the instruction). Base samples
// are labelled with an advantage model: A = f(o_t, o_{t+K}, c), b = 1 iff
// A >= kappa_r (the top-eta cutoff of the base scores of the same task); frames with t + K >= L
// inherit the label of frame L - K - 1 (math::UnscoredFrames::kInheritLast:
// the end of a successful demonstration is as good as what led to it).
// Policy segments (D^P_r, r >= 1) are always b = 1. With history, every
// sample is indexed once and Mix(new, history) gives its kernel weight.
// A frame is indexed only with a whole chunk of T actions after it (its episode's
// actions, then the episode's action tail, dataset/episode.h), except in
// a whole demonstration (no trigger, not cut: base data or an SFT demo) that
// ends with the task done (its last frames' chunks hold the final pose:
// staying there is right). A segment ends at a subtask or a lease, a cut
// demonstration mid-task: what follows is unknown unless the station recorded
// it as the action tail, and a chunk padded with the last action would say
// "stop here". If no new frame has a whole chunk, the
// history alone is indexed (up to max_index, without Mix weights).
// Sampling: the k nearest samples with the prompt's label and instruction
// (standardised features, per-block weights) are weighted by a Gaussian
// kernel whose bandwidth is their median distance; N chunks are drawn from
// them and re-anchored at the current pose. Local correction (L > 0): the L
// nearest samples fit a kernel-weighted ridge regression of chunk on feature
// offset, and each drawn chunk is moved along that fit from its sample's
// features to the query's, so the policy follows where the cube is seen
// rather than replaying a neighbour's motion verbatim; the draw's spread
// (its residuals) stays.
// Threading: Sample() is const and safe from many threads.
#ifndef HILUMI_MODELS_REFERENCE_POLICY_H_
#define HILUMI_MODELS_REFERENCE_POLICY_H_

#include <Eigen/Core>
#include <functional>
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <utility>
#include <vector>

#include "hilumi/base/status.h"
#include "hilumi/models/advantage_model.h"
#include "hilumi/models/feature_scaling.h"
#include "hilumi/models/model_file.h"
#include "hilumi/models/training_data.h"

namespace hilumi::models {

using PoseChunk = std::vector<dataset::PoseVector>;

struct PolicyTrainOptions {
  size_t chunk_length = 20;  // T
  size_t horizon_k = 50;     // K, frames between o_t and o_{t+K} when scoring base data
  double eta = 0.3;          // top fraction of base samples labelled positive
  double alpha = 0.5;        // Mix weight of the new data
  size_t max_index = 30000;  // samples drawn into the index when there is history
  size_t neighbours = 4;     // k
  // Kernel weight of a neighbour whose ACBC label differs from the prompt's: 0 = only
  // same-label samples (hard conditioning), 1 = labels ignored.
  double other_label_weight = 0.1;
  // Distance weight of each feature block (after standardisation), see features.h.
  double colour_weight = 1.0;
  double thumbnail_weight = 1.0;
  double proprio_weight = 1.0;
  // Local linear correction: the L nearest samples (same task and label rule as the k) fit a
  // kernel-weighted ridge regression of chunk on feature offset, and each drawn chunk is moved
  // by it from its sample's features to the query's. 0 = off (the chunk as recorded), else
  // 2..kMaxLocalNeighbours.
  size_t local_neighbours = 128;  // L
  // The ridge lambda is this times trace(G) / L, G the Gram matrix of the L samples' weighted,
  // centred feature offsets: a multiple of their weighted spread, the same at any scale.
  double local_ridge = 0.1;
  bool plain_bc = false;  // label everything positive (the SFT baseline; no advantage model)
  uint64_t seed = 1;
};

// Label statistics of one training run, also stored in the model header.
struct LabelStats {
  std::map<std::string, double> kappa_by_task;  // kappa_r of each task (empty for plain BC)
  size_t positives = 0, negatives = 0, segment_samples = 0;
  // Frames of the given data (new and history) not indexed because their chunk of T actions
  // runs past the end of an episode that does not end with the task done (a segment, or a
  // cut demonstration): padding it with the last action would teach the policy to stop
  // there. 0 in model files written before this was counted.
  size_t incomplete_chunks = 0;
};

class ReferencePolicy {
 public:
  // `labeler` is required unless options.plain_bc. `init` (the previous round's
  // policy) contributes its feature standardisation, so scales stay comparable.
  static Result<ReferencePolicy> Train(const std::vector<const EpisodeData*>& fresh,
                                       const std::vector<const EpisodeData*>& history,
                                       const AdvantageModel* labeler,
                                       const PolicyTrainOptions& options,
                                       const ReferencePolicy* init);
  static Result<ReferencePolicy> Load(const std::string& path);
  Status Save(const std::string& path, const nlohmann::json& provenance);

  // N chunks of T absolute poses for observation features `features` at pose `qpos`.
  // `prompt` is the instruction, optionally with the advantage tag; untagged = positive.
  Result<std::vector<PoseChunk>> Sample(const Eigen::VectorXd& features,
                                        const dataset::PoseVector& qpos, const std::string& prompt,
                                        size_t n, uint64_t seed) const;

  size_t chunk_length() const { return chunk_length_; }
  size_t index_size() const { return static_cast<size_t>(index_.rows()); }
  const LabelStats& label_stats() const { return stats_; }
  const std::string& sha256() const { return sha256_; }

 private:
  // For each of the first `draws` candidates (the k that chunks are drawn from), its chunk's
  // correction from the local ridge fit over the candidates `weights` covers; empty when the
  // fit has nothing to stand on (zero total weight, all offsets equal).
  Matrix LocalCorrection(const std::vector<std::pair<double, Eigen::Index>>& candidates,
                         const std::vector<double>& weights, size_t draws,
                         const Eigen::RowVectorXd& query) const;

  FeatureScaling scaling_;
  Eigen::VectorXd weights_;         // per-feature distance weights
  Matrix index_;                    // M x D standardised, weighted features
  Matrix chunks_;                   // M x (T * 8): dp(3), q_rel(4), g(1) per step
  std::vector<uint8_t> labels_;     // M
  std::vector<double> mix_weight_;  // M, a sample's Mix weight (1 without history)
  std::vector<uint32_t> task_of_;   // M, index into tasks_
  std::vector<std::string> tasks_;
  size_t chunk_length_ = 20;
  size_t neighbours_ = 4;
  double other_label_weight_ = 0.0;
  size_t local_neighbours_ = 0;
  double local_ridge_ = 1.0;
  LabelStats stats_;
  std::string sha256_;
};

// Upper bound on L: each query solves an L x L system.
inline constexpr size_t kMaxLocalNeighbours = 1024;
// L is 0 or 2..kMaxLocalNeighbours, the ridge finite and > 0.
Status ValidateLocalCorrection(size_t neighbours, double ridge);

// Splits math::TagPrompt() output ("<instruction> Advantage: positive") back into its
// instruction and label; an untagged prompt counts as positive.
struct TaggedPrompt {
  std::string instruction;
  bool positive = true;
};
TaggedPrompt SplitPrompt(const std::string& prompt);
// The prompt c^b the policy is queried and trained with (math::TagPrompt).
std::string TaggedPromptText(const std::string& instruction, bool positive);

}  // namespace hilumi::models

#endif  // HILUMI_MODELS_REFERENCE_POLICY_H_
