// `hilumi score episode FILE.hdf5 --policy M --advantage M`: replay a recorded
// episode through both detectors; CSV + JSON + PNG, and where triggers fire.
#include <charconv>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>

#include "command.h"
#include "hilumi/base/file_util.h"
#include "hilumi/dataset/hdf5_episode.h"
#include "hilumi/math/advantage.h"
#include "hilumi/models/episode_scoring.h"
#include "plot.h"
#include "score_energy.h"

namespace hilumi::cli {
namespace {

struct EpisodeArgs {
  std::string file;
  std::string policy;
  std::string advantage;
  std::optional<double> tau_p;
  std::optional<double> tau_a;
  std::string out;
  size_t samples = 10;
  std::optional<size_t> horizon_k;
  uint64_t seed = 1;
  std::string weights = "0.5,0.25,0.25";
  bool json = false;
  bool with_samples = false;
};

// The shortest text that reads back as exactly `v` (CSV cells and labels); "" for NaN.
std::string Num(double v) {
  if (!std::isfinite(v)) return "";
  char buf[32];
  const auto [end, ec] = std::to_chars(buf, buf + sizeof buf, v);
  return ec == std::errc() ? std::string(buf, end) : std::string();
}

nlohmann::json OrNull(const std::optional<double>& v) {
  return v ? nlohmann::json(*v) : nlohmann::json();
}

int Run(const EpisodeArgs& a) {
  const std::string what = "score episode";
  for (const auto& [flag, value] : {std::pair{"--tau-p", a.tau_p}, std::pair{"--tau-a", a.tau_a}}) {
    if (value && !std::isfinite(*value)) {
      return Fail(what, InvalidArgumentError(std::string(flag) + " must be a finite number"));
    }
  }
  auto weights = ParseWeights(a.weights);
  if (!weights.ok()) return Fail(what, weights.status());
  auto policy = models::ReferencePolicy::Load(a.policy);
  if (!policy.ok()) return Fail(what, policy.status().WithContext("--policy"));
  auto advantage = models::AdvantageModel::Load(a.advantage);
  if (!advantage.ok()) return Fail(what, advantage.status().WithContext("--advantage"));
  auto episode = dataset::ReadEpisodeFile(a.file);
  if (!episode.ok()) return Fail(what, episode.status());
  const std::string& task = episode->meta.task;
  const auto& calibration = advantage->calibration();
  models::ScoreOptions options;
  options.tau_p = a.tau_p.value_or(math::kDefaultTauP);
  options.samples = a.samples;
  options.horizon_k =
      a.horizon_k.value_or(calibration ? calibration->horizon_k : math::kDefaultHorizonK);
  options.seed = a.seed;
  options.weights = *weights;
  options.keep_samples = a.with_samples;
  std::string tau_a_source = "--tau-a";
  if (a.tau_a) {
    options.tau_a = *a.tau_a;
  } else if (!calibration) {
    return Fail(what, InvalidArgumentError("--tau-a not given and the advantage model carries no "
                                           "calibration (written before per-task calibration)"));
  } else if (const models::TaskCalibration* c = calibration->Find(task); c == nullptr) {
    return Fail(what, InvalidArgumentError("--tau-a not given and the advantage model has no "
                                           "calibration for the task '" +
                                           task + "' of " + a.file));
  } else if (options.horizon_k != calibration->horizon_k) {
    // tau_A = kappa_0 / 2 holds for the K it was measured at only.
    return Fail(what, InvalidArgumentError(
                          "--horizon-k " + std::to_string(options.horizon_k) +
                          " differs from the K = " + std::to_string(calibration->horizon_k) +
                          " the advantage model's tau_A was calibrated at; give --tau-a too, "
                          "or leave --horizon-k out"));
  } else {
    options.tau_a = c->tau_a;
    tau_a_source = "the advantage model's calibration for this task (kappa_0 / 2)";
  }
  auto data = models::ComputeEpisodeData(*episode, a.file);
  if (!data.ok()) return Fail(what, data.status());
  auto scores = models::ScoreEpisode(*data, *policy, *advantage, options);
  if (!scores.ok()) return Fail(what, scores.status().WithContext(a.file));

  const std::string prefix =
      a.out.empty() ? std::filesystem::path(a.file).stem().string() + "_score" : a.out;
  // CSV: one row per frame.
  std::string csv =
      "frame,timestamp,energy_score,fit_term,spread_term,policy_triggered,advantage,"
      "advantage_triggered,progress_from_start\n";
  nlohmann::json frames = nlohmann::json::array();
  std::vector<double> es_series, adv_series;
  for (const auto& f : scores->frames) {
    const double es = f.energy ? f.energy->energy_score : NAN;
    const double adv = f.advantage.value_or(NAN);
    es_series.push_back(es);
    adv_series.push_back(adv);
    csv += std::to_string(f.frame) + "," + Num(episode->timestamp[f.frame]) + "," + Num(es) + "," +
           Num(f.energy ? f.energy->fit_term : NAN) + "," +
           Num(f.energy ? f.energy->spread_term : NAN) + "," + (f.policy_triggered ? "1" : "0") +
           "," + Num(adv) + "," + (f.advantage_triggered ? "1" : "0") + "," +
           Num(f.progress_from_start) + "\n";
    frames.push_back({{"frame", f.frame},
                      {"energy_score", f.energy ? nlohmann::json(es) : nlohmann::json()},
                      {"advantage", OrNull(f.advantage)},
                      {"progress_from_start", f.progress_from_start},
                      {"policy_triggered", f.policy_triggered},
                      {"advantage_triggered", f.advantage_triggered}});
    if (a.with_samples && f.energy) frames.back()["samples"] = f.samples;
  }
  auto median = [](std::vector<double> v) {
    std::erase_if(v, [](double x) { return !std::isfinite(x); });
    if (v.empty()) return nlohmann::json();
    std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
    return nlohmann::json(v[v.size() / 2]);
  };
  nlohmann::json doc = {
      {"file", a.file},
      {"episode_id", episode->meta.episode_id},
      {"stream", std::string(dataset::EpisodeStreamName(episode->meta.stream))},
      {"frames", episode->size()},
      {"policy", {{"file", a.policy}, {"sha256", policy->sha256()}}},
      {"advantage_model", {{"file", a.advantage}, {"sha256", advantage->sha256()}}},
      {"tau_p", options.tau_p},
      {"tau_a", options.tau_a},
      {"tau_a_source", tau_a_source},
      {"samples", options.samples},
      {"chunk_length", scores->chunk_length},
      {"horizon_k", options.horizon_k},
      {"median_energy_score", median(es_series)},
      {"median_advantage", median(adv_series)},
      {"policy_trigger_onsets", scores->policy_onsets},
      {"advantage_trigger_onsets", scores->advantage_onsets},
      {"per_frame", frames}};
  if (auto st = WriteFileAtomically(prefix + ".csv", csv); !st.ok()) return Fail(what, st);
  if (auto st = WriteFileAtomically(prefix + ".json", doc.dump(1) + "\n"); !st.ok()) {
    return Fail(what, st);
  }
  std::vector<PlotPanel> panels = {{"Energy Score ES(H_t) (policy OOD)", es_series, options.tau_p,
                                    "tau_P = " + Num(options.tau_p), scores->policy_onsets},
                                   {"Advantage A_t = f(o_{t-K}, o_t, c)", adv_series, options.tau_a,
                                    "tau_A = " + Num(options.tau_a), scores->advantage_onsets}};
  if (auto st = WritePlot(prefix + ".png", a.file + " (" + episode->meta.task + ")", panels);
      !st.ok()) {
    return Fail(what, st);
  }
  if (a.json) {
    nlohmann::json summary = doc;
    summary.erase("per_frame");
    summary["outputs"] = {prefix + ".csv", prefix + ".json", prefix + ".png"};
    std::cout << summary.dump(2) << "\n";
    return kExitOk;
  }
  auto list = [](const std::vector<size_t>& v) {
    std::string s;
    for (size_t f : v) s += (s.empty() ? "" : ", ") + std::to_string(f);
    return s.empty() ? std::string("none") : s;
  };
  std::printf("%s: %zu frames, median ES %s, median A %s\n", a.file.c_str(), episode->size(),
              doc["median_energy_score"].dump().c_str(), doc["median_advantage"].dump().c_str());
  std::printf("policy OOD trigger (ES > %.4g) would fire at frames: %s\n", options.tau_p,
              list(scores->policy_onsets).c_str());
  std::printf("advantage trigger (A < %.4g, from %s) would fire at frames: %s\n", options.tau_a,
              tau_a_source.c_str(), list(scores->advantage_onsets).c_str());
  std::printf("wrote %s.csv, %s.json, %s.png\n", prefix.c_str(), prefix.c_str(), prefix.c_str());
  return kExitOk;
}

}  // namespace

void AddScoreEpisodeCommand(CLI::App& score, Commands& out) {
  auto a = std::make_shared<EpisodeArgs>();
  auto* episode = score.add_subcommand(
      "episode",
      "replay a recorded episode through both detectors, to tune thresholds. Per frame t:\n"
      "ES of the human chunk (a_t..a_{t+T-1}) against N policy samples at o_t (while t+T <= L),\n"
      "A_t = f(o_{t-K}, o_t, c) (t >= K) and f(o_0, o_t, c). Writes PREFIX.csv, PREFIX.json and\n"
      "PREFIX.png (both traces with their thresholds and trigger onsets) and prints where the\n"
      "triggers would fire. tau_A defaults to the advantage model's calibration kappa_0/2 for\n"
      "the episode's task. CSV numbers are written exactly (shortest round-trip form).");
  episode->add_option("file", a->file, "episode_<id>.hdf5")->required();
  episode->add_option("--policy", a->policy, "reference policy model")->required();
  episode->add_option("--advantage", a->advantage, "reference advantage model")->required();
  episode->add_option("--tau-p", a->tau_p, "policy OOD threshold (default 1.2)");
  episode->add_option("--tau-a", a->tau_a, "advantage threshold (default: model calibration)");
  episode->add_option("--out,-o", a->out, "output prefix (default: <file stem>_score)");
  episode->add_option("--samples", a->samples, "N policy samples per frame")->capture_default_str();
  episode->add_option("--horizon-k", a->horizon_k,
                      "K (default: the advantage model's calibration K, else 50)");
  episode->add_option("--seed", a->seed, "sampling seed")->capture_default_str();
  episode->add_option("--weights", a->weights, "chunk distance weights lp,lR,lg")
      ->capture_default_str();
  episode->add_flag("--json", a->json, "print the summary as JSON");
  episode->add_flag("--with-samples", a->with_samples,
                    "also store each frame's N policy chunks in PREFIX.json (to re-check ES)");
  out.push_back({episode, [a] { return Run(*a); }});
}

}  // namespace hilumi::cli
