#include "hilumi/models/calibration.h"

#include <algorithm>
#include <cmath>
#include <map>

#include "hilumi/math/advantage.h"
#include "hilumi/models/advantage_model.h"
#include "hilumi/models/episode_scoring.h"
#include "hilumi/models/reference_policy.h"

namespace hilumi::models {

std::vector<double> KApartAdvantages(const AdvantageModel& f, const EpisodeData& e,
                                     size_t horizon_k) {
  std::vector<double> out;
  for (size_t t = 0; t + horizon_k < e.size(); ++t) {
    out.push_back(f.Predict(e.features.row(static_cast<Eigen::Index>(t)).transpose(),
                            e.features.row(static_cast<Eigen::Index>(t + horizon_k)).transpose(),
                            e.meta.task));
  }
  return out;
}

const TaskCalibration* AdvantageCalibration::Find(const std::string& task) const {
  for (const TaskCalibration& t : tasks) {
    if (t.task == task) return &t;
  }
  return nullptr;
}

nlohmann::json AdvantageCalibration::ToJson() const {
  nlohmann::json per_task = nlohmann::json::array();
  for (const TaskCalibration& t : tasks) {
    per_task.push_back({{"task", t.task},
                        {"episodes", t.episodes},
                        {"pairs", t.pairs},
                        {"kappa", t.kappa},
                        {"tau_a", t.tau_a}});
  }
  return {{"horizon_k", horizon_k},
          {"eta", eta},
          {"source_sha256", source_sha256},
          {"tasks", per_task}};
}

Result<AdvantageCalibration> AdvantageCalibration::FromJson(const nlohmann::json& j) {
  auto bad = [](const std::string& what) { return DataLossError("calibration: " + what); };
  if (!j.is_object()) return bad("not an object");
  AdvantageCalibration c;
  auto k = j.find("horizon_k");
  auto eta = j.find("eta");
  auto source = j.find("source_sha256");
  auto tasks = j.find("tasks");
  if (k == j.end() || !k->is_number_unsigned() || *k == 0) return bad("horizon_k: expected >= 1");
  if (eta == j.end() || !eta->is_number() || !(*eta > 0.0 && *eta <= 1.0)) {
    return bad("eta: expected a number in (0, 1]");
  }
  if (source == j.end() || !source->is_string()) return bad("source_sha256: expected a string");
  if (tasks == j.end() || !tasks->is_array() || tasks->empty()) {
    return bad("tasks: expected a non-empty array");
  }
  c.horizon_k = k->get<size_t>();
  c.eta = eta->get<double>();
  c.source_sha256 = source->get<std::string>();
  for (size_t i = 0; i < tasks->size(); ++i) {
    const nlohmann::json& t = (*tasks)[i];
    const std::string where = "tasks[" + std::to_string(i) + "]";
    if (!t.is_object()) return bad(where + ": expected an object");
    TaskCalibration tc;
    auto task = t.find("task");
    auto episodes = t.find("episodes");
    auto pairs = t.find("pairs");
    auto kappa = t.find("kappa");
    auto tau = t.find("tau_a");
    if (task == t.end() || !task->is_string()) return bad(where + ".task: expected a string");
    if (episodes == t.end() || !episodes->is_number_unsigned()) {
      return bad(where + ".episodes: expected a count");
    }
    if (pairs == t.end() || !pairs->is_number_unsigned() || *pairs == 0) {
      return bad(where + ".pairs: expected a count >= 1");
    }
    for (const auto& [name, it] : {std::pair{"kappa", kappa}, std::pair{"tau_a", tau}}) {
      if (it == t.end() || !it->is_number() || !std::isfinite(it->get<double>())) {
        return bad(where + "." + name + ": expected a finite number");
      }
    }
    tc.task = task->get<std::string>();
    tc.episodes = episodes->get<size_t>();
    tc.pairs = pairs->get<size_t>();
    tc.kappa = kappa->get<double>();
    tc.tau_a = tau->get<double>();
    if (c.Find(tc.task) != nullptr) return bad(where + ": task '" + tc.task + "' appears twice");
    c.tasks.push_back(std::move(tc));
  }
  return c;
}

Result<BaseLabelsByTask> LabelBaseByTask(
    const std::vector<const EpisodeData*>& base,
    const std::function<Result<std::vector<double>>(const EpisodeData&)>& scores, size_t horizon_k,
    double eta) {
  BaseLabelsByTask out;
  std::map<std::string, std::vector<const EpisodeData*>> by_task;
  for (const EpisodeData* e : base) by_task[e->meta.task].push_back(e);
  for (const auto& [task, episodes] : by_task) {
    std::vector<math::BaseEpisodeScores> task_scores;
    for (const EpisodeData* e : episodes) {
      HILUMI_ASSIGN_OR_RETURN(std::vector<double> s, scores(*e));
      const size_t want = e->size() > horizon_k ? e->size() - horizon_k : 0;
      if (s.size() != want) {
        return InvalidArgumentError(e->file + ": " + std::to_string(s.size()) +
                                    " advantage scores for " + std::to_string(e->size()) +
                                    " frames and K = " + std::to_string(horizon_k) + "; expected " +
                                    std::to_string(want));
      }
      task_scores.push_back({e->size(), std::move(s)});
    }
    auto labels =
        math::LabelBaseEpisodes(task_scores, horizon_k, eta, math::UnscoredFrames::kInheritLast);
    if (!labels.ok()) return labels.status().WithContext("ACBC labels of task '" + task + "'");
    for (size_t i = 0; i < episodes.size(); ++i) out.labels[episodes[i]] = labels->labels[i];
    out.kappa_by_task[task] = labels->kappa;
    out.positives += labels->positives;
    out.negatives += labels->negatives;
  }
  return out;
}

Result<AdvantageCalibration> CalibrateAdvantage(const AdvantageModel& f0,
                                                const std::vector<const EpisodeData*>& episodes,
                                                size_t horizon_k, double eta) {
  if (horizon_k == 0) return InvalidArgumentError("calibration: horizon K must be >= 1");
  if (!(eta > 0.0 && eta <= 1.0)) return InvalidArgumentError("calibration: eta must be in (0, 1]");
  struct Pool {
    size_t episodes = 0;
    std::vector<double> scores;
  };
  std::map<std::string, Pool> by_task;  // sorted by task
  for (const EpisodeData* e : episodes) {
    if (e->meta.stream != dataset::EpisodeStream::kBase) continue;
    Pool& pool = by_task[e->meta.task];
    ++pool.episodes;
    const std::vector<double> a = KApartAdvantages(f0, *e, horizon_k);
    pool.scores.insert(pool.scores.end(), a.begin(), a.end());
  }
  if (by_task.empty()) {
    return InvalidArgumentError(
        "calibration: no base episodes; tau_A is calibrated on the base data D_0");
  }
  AdvantageCalibration out;
  out.horizon_k = horizon_k;
  out.eta = eta;
  for (const auto& [task, pool] : by_task) {
    if (pool.scores.empty()) {
      return InvalidArgumentError("calibration: task '" + task + "' has no base episode longer " +
                                  "than K = " + std::to_string(horizon_k) + " frames");
    }
    auto kappa = math::TopFractionCutoff(pool.scores, eta);
    if (!kappa.ok()) return kappa.status().WithContext("calibration of task '" + task + "'");
    out.tasks.push_back(
        {task, pool.episodes, pool.scores.size(), *kappa, math::AdvantageThreshold(*kappa)});
  }
  return out;
}

Result<std::vector<TaskPolicyThreshold>> CalibratePolicyThreshold(
    const ReferencePolicy& policy, const std::vector<const EpisodeData*>& episodes,
    const PolicyThresholdOptions& o, const std::function<void(size_t, size_t)>& progress) {
  if (!(o.quantile > 0.0 && o.quantile < 1.0)) {
    return InvalidArgumentError("tau_P calibration: the quantile must be in (0, 1)");
  }
  if (o.samples < 2 || o.samples > math::kMaxSamples) {
    return InvalidArgumentError("tau_P calibration: samples must be in 2.." +
                                std::to_string(math::kMaxSamples));
  }
  if (o.stride == 0) return InvalidArgumentError("tau_P calibration: stride must be >= 1");
  HILUMI_RETURN_IF_ERROR(math::ValidateWeights(o.weights));
  struct Pool {
    size_t episodes = 0;
    std::vector<double> scores;
  };
  std::map<std::string, Pool> by_task;
  const size_t t_len = policy.chunk_length();
  for (size_t i = 0; i < episodes.size(); ++i) {
    const EpisodeData* e = episodes[i];
    if (e->meta.stream == dataset::EpisodeStream::kBase) {
      Pool& pool = by_task[e->meta.task];
      ++pool.episodes;
      for (size_t t = 0; t + t_len <= e->size(); t += o.stride) {
        auto es = FrameEnergyScore(*e, policy, t, o.samples, o.seed, o.weights);
        if (!es.ok()) return es.status().WithContext(e->file);
        pool.scores.push_back(es->energy_score);
      }
    }
    if (progress) progress(i + 1, episodes.size());
  }
  if (by_task.empty()) {
    return InvalidArgumentError("tau_P calibration: no base episodes among the data");
  }
  std::vector<TaskPolicyThreshold> out;
  for (const auto& [task, pool] : by_task) {
    if (pool.scores.empty()) {
      return InvalidArgumentError("tau_P calibration: task '" + task +
                                  "' has no base episode of "
                                  "at least T = " +
                                  std::to_string(t_len) + " frames");
    }
    TaskPolicyThreshold t;
    t.task = task;
    t.episodes = pool.episodes;
    t.frames = pool.scores.size();
    HILUMI_ASSIGN_OR_RETURN(t.median, math::Quantile(pool.scores, 0.5));
    HILUMI_ASSIGN_OR_RETURN(t.tau_p, math::Quantile(pool.scores, o.quantile));
    t.max = *std::max_element(pool.scores.begin(), pool.scores.end());
    out.push_back(std::move(t));
  }
  return out;
}

}  // namespace hilumi::models
