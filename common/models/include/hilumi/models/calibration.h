// The advantage trigger's threshold tau_A, calibrated per task (SPEC.md,
// "Advantage trigger"; paper Sec. on the advantage trigger):
//   evaluate f_psi0 on every K-apart pair (o_t, o_{t+K}) of the task's base
//   episodes D_0; kappa_0 = the top-eta cutoff of those predictions
//   (math::TopFractionCutoff); tau_A = kappa_0 / 2.
// tau_A is a property of f_psi0 and D_0, so it is computed once, when the
// round-0 model is trained, and every later model continued from it (--init)
// carries the same calibration in its file. Tasks are calibrated separately
// because progress over K frames differs from task to task.
//
// KApartAdvantages() is the one place that evaluates f on K-apart pairs; the
// calibration, the ACBC labels (kappa_r) and the offline scoring all use it.
// Threading: pure functions over const models.
#ifndef HILUMI_MODELS_CALIBRATION_H_
#define HILUMI_MODELS_CALIBRATION_H_

#include <functional>
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "hilumi/base/status.h"
#include "hilumi/math/advantage.h"
#include "hilumi/math/energy_score.h"
#include "hilumi/models/training_data.h"

namespace hilumi::models {

class AdvantageModel;
class ReferencePolicy;

// f(o_t, o_{t+K}, c) for t = 0 .. L-K-1 (empty if L <= K), c = the episode's task.
std::vector<double> KApartAdvantages(const AdvantageModel& f, const EpisodeData& episode,
                                     size_t horizon_k);

struct TaskCalibration {
  std::string task;     // the instruction c
  size_t episodes = 0;  // base episodes of the task that were evaluated
  size_t pairs = 0;     // K-apart pairs in them
  double kappa = 0.0;   // kappa_0, top-eta cutoff of f_psi0 on those pairs
  double tau_a = 0.0;   // kappa_0 / 2
};

struct AdvantageCalibration {
  size_t horizon_k = 0;
  double eta = 0.0;
  // SHA-256 of the f_psi0 model file the calibration was computed with; empty while that
  // model itself has not been saved yet (it is the model carrying the calibration).
  std::string source_sha256;
  std::vector<TaskCalibration> tasks;  // sorted by task

  // The calibration of `task`, or nullptr.
  const TaskCalibration* Find(const std::string& task) const;
  nlohmann::json ToJson() const;
  // Parses what ToJson() wrote; errors name the bad field.
  static Result<AdvantageCalibration> FromJson(const nlohmann::json& j);
};

// Calibrates f_psi0 on the base episodes among `episodes` (other streams are ignored), task by
// task. Every task present needs at least one episode longer than K.
Result<AdvantageCalibration> CalibrateAdvantage(const AdvantageModel& f0,
                                                const std::vector<const EpisodeData*>& episodes,
                                                size_t horizon_k, double eta);

// ACBC labels of base episodes, task by task (SPEC.md, "Policy update"): kappa_r is the
// top-eta cutoff of each task's own base scores A_{r,t} = f_psi_r(o_t, o_{t+K}, c), and
// b = 1[A >= kappa_r]; frames with t + K >= L inherit the label of frame L - K - 1
// (math::UnscoredFrames::kInheritLast). `scores(e)` gives A_t for t = 0..L-K-1 of episode
// e (KApartAdvantages for a model in this process, or an external trainer's scores file);
// a wrong count is an error naming the file.
struct BaseLabelsByTask {
  std::map<std::string, double> kappa_by_task;
  std::map<const EpisodeData*, std::vector<math::AcbcLabel>> labels;  // per frame (size L)
  size_t positives = 0, negatives = 0;
};
Result<BaseLabelsByTask> LabelBaseByTask(
    const std::vector<const EpisodeData*>& base,
    const std::function<Result<std::vector<double>>(const EpisodeData&)>& scores, size_t horizon_k,
    double eta);

// The policy trigger's threshold tau_P, calibrated from base data the policy was not
// trained on (held-out base demonstrations: on its own training frames a nearest-neighbour
// policy gives back the human chunk and ES is near 0, which says nothing about new ones).
// Per task: ES(H_t) (FrameEnergyScore) at every `stride`-th frame t with t + T <= L of
// the task's base episodes, and tau_P = the `quantile` of those values (math::Quantile), so
// an in-distribution probe exceeds it with probability about 1 - quantile. The paper's
// shared 1.2 is for its scale of actions; the simulator's ES is about 0.015 on base frames
// (docs/reference-models.md).
struct PolicyThresholdOptions {
  double quantile = 0.99;
  size_t samples = 10;  // N
  size_t stride = 1;    // every stride-th frame
  uint64_t seed = 1;
  math::ChunkWeights weights;
};

struct TaskPolicyThreshold {
  std::string task;
  size_t episodes = 0;  // base episodes of the task
  size_t frames = 0;    // frames whose ES was computed
  double median = 0.0;  // of those ES values
  double max = 0.0;
  double tau_p = 0.0;  // their `quantile`
};

// Sorted by task. `progress(done, total)` after each episode, if set. Episodes of other
// streams than base are ignored; a task with no frame to score is an error.
Result<std::vector<TaskPolicyThreshold>> CalibratePolicyThreshold(
    const ReferencePolicy& policy, const std::vector<const EpisodeData*>& episodes,
    const PolicyThresholdOptions& options,
    const std::function<void(size_t, size_t)>& progress = nullptr);

}  // namespace hilumi::models

#endif  // HILUMI_MODELS_CALIBRATION_H_
