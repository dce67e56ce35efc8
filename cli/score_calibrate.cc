// `hilumi score calibrate --policy M --data DIR...`: tau_P per task from the Energy Scores
// of held-out base episodes (models::CalibratePolicyThreshold).
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <set>

#include "command.h"
#include "hilumi/models/calibration.h"
#include "hilumi/models/reference_policy.h"
#include "hilumi/models/training_data.h"
#include "progress.h"
#include "score_energy.h"

namespace hilumi::cli {
namespace {

struct CalibrateArgs {
  std::string policy;
  std::vector<std::string> data;
  models::PolicyThresholdOptions options;
  std::string weights = "0.5,0.25,0.25";
  bool json = false;
};

int Run(CalibrateArgs& a) {
  const std::string what = "score calibrate";
  auto weights = ParseWeights(a.weights);
  if (!weights.ok()) return Fail(what, weights.status());
  a.options.weights = *weights;
  auto policy = models::ReferencePolicy::Load(a.policy);
  if (!policy.ok()) return Fail(what, policy.status().WithContext("--policy"));
  std::set<std::string> seen;
  for (const std::string& dir : a.data) {
    std::error_code ec;
    const std::string key = std::filesystem::weakly_canonical(dir, ec).string();
    if (!seen.insert(ec ? dir : key).second) {
      return Fail(what, InvalidArgumentError("--data " + dir + " is given twice"));
    }
  }
  std::vector<models::DatasetData> loaded;
  for (const std::string& dir : a.data) {
    std::optional<Progress> progress;
    auto data = models::LoadDataset(dir, [&](size_t done, size_t total) {
      if (!progress) progress.emplace(what + ": features of " + dir, total, "frames");
      progress->Update(done);
    });
    if (!data.ok()) return Fail(what, data.status().WithContext("--data"));
    if (progress) progress->Finish(std::to_string(data->frames()) + " frames");
    loaded.push_back(std::move(*data));
  }
  std::vector<const models::EpisodeData*> episodes;
  for (const auto& d : loaded) {
    for (const auto& e : d.episodes) episodes.push_back(&e);
  }
  std::optional<Progress> progress;
  progress.emplace(what + ": Energy Scores", episodes.size(), "episodes");
  auto tasks = models::CalibratePolicyThreshold(
      *policy, episodes, a.options, [&](size_t done, size_t) { progress->Update(done); });
  if (!tasks.ok()) return Fail(what, tasks.status());
  progress->Finish();
  nlohmann::json out = {{"policy", a.policy},
                        {"data", a.data},
                        {"quantile", a.options.quantile},
                        {"samples", a.options.samples},
                        {"stride", a.options.stride},
                        {"seed", a.options.seed},
                        {"weights", a.weights},
                        {"tasks", nlohmann::json::array()}};
  for (const models::TaskPolicyThreshold& t : *tasks) {
    out["tasks"].push_back({{"task", t.task},
                            {"episodes", t.episodes},
                            {"frames", t.frames},
                            {"median_es", t.median},
                            {"max_es", t.max},
                            {"tau_p", t.tau_p}});
  }
  if (a.json) {
    std::cout << out.dump(2) << "\n";
    return kExitOk;
  }
  for (const models::TaskPolicyThreshold& t : *tasks) {
    std::printf(
        "tau_P calibration, task '%s': ES of %zu frames of %zu base episodes: median %.4f, "
        "max %.4f; the %g quantile is tau_P = %.4f\n",
        t.task.c_str(), t.frames, t.episodes, t.median, t.max, a.options.quantile, t.tau_p);
  }
  std::printf("plan a round with it: hilumi admin round plan ... --tau-p <tau_P>\n");
  return kExitOk;
}

}  // namespace

void AddScoreCalibrateCommand(CLI::App& score, Commands& out) {
  auto a = std::make_shared<CalibrateArgs>();
  auto* cal = score.add_subcommand(
      "calibrate",
      "calibrate the policy trigger's tau_P per task from base demonstrations the policy was\n"
      "NOT trained on (held out: on its training frames a nearest-neighbour policy repeats the\n"
      "human chunk). ES(H_t) at every --stride-th frame with t+T <= L; tau_P = the --quantile\n"
      "of those values (linear interpolation, numpy.quantile's default), so about 1 - quantile\n"
      "of in-distribution probes trigger. Frame t's samples are drawn with the same seed as\n"
      "`score episode --seed`, so its ES values can be checked there. Exit 2 on bad input.");
  cal->add_option("--policy", a->policy, "reference policy model (the round's theta)")->required();
  cal->add_option("--data", a->data, "dataset directories of held-out base episodes")->required();
  cal->add_option("--quantile", a->options.quantile, "quantile of base-frame ES, in (0, 1)")
      ->capture_default_str();
  cal->add_option("--samples", a->options.samples, "N policy samples per frame")
      ->capture_default_str();
  cal->add_option("--stride", a->options.stride, "score every stride-th frame")
      ->capture_default_str();
  cal->add_option("--seed", a->options.seed, "sampling seed")->capture_default_str();
  cal->add_option("--weights", a->weights, "chunk distance weights lp,lR,lg")
      ->capture_default_str();
  cal->add_flag("--json", a->json, "print the result as JSON");
  out.push_back({cal, [a] { return Run(*a); }});
}

}  // namespace hilumi::cli
