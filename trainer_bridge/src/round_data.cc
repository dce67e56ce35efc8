#include "hilumi/trainer_bridge/round_data.h"

#include <cmath>
#include <filesystem>

#include "hilumi/base/file_util.h"
#include "hilumi/base/json.h"
#include "hilumi/base/sha256.h"
#include "hilumi/dataset/manifest.h"
#include "hilumi/math/progress.h"

namespace hilumi::trainer_bridge {

namespace fs = std::filesystem;
using models::EpisodeData;

namespace {

Result<models::DatasetData> Load(
    const std::string& dir, const std::string& what,
    const std::function<void(const std::string&, size_t, size_t)>& progress) {
  auto data = models::LoadDataset(dir, [&](size_t done, size_t total) {
    if (progress) progress(what + " (" + dir + ")", done, total);
  });
  if (!data.ok()) return data.status().WithContext(what);
  for (const EpisodeData& e : data->episodes) {
    if (e.size() < 2) {
      return InvalidArgumentError(what + ": " + e.file + " has " + std::to_string(e.size()) +
                                  " frame; an episode needs 2 to have a progress scale");
    }
  }
  return data;
}

}  // namespace

Result<RoundData> LoadRoundData(
    uint32_t round, const std::string& base_data, const std::string& coordinator_data,
    const std::string& task,
    const std::function<void(const std::string&, size_t, size_t)>& progress) {
  RoundData out;
  out.round = round;
  // Reserve so the pointers below stay valid: D_0 and, from round 1, two unions.
  out.datasets.reserve(3);
  HILUMI_ASSIGN_OR_RETURN(models::DatasetData base, Load(base_data, "D_0", progress));
  out.datasets.push_back(std::move(base));
  for (const EpisodeData& e : out.datasets.back().episodes) {
    if (e.meta.stream != dataset::EpisodeStream::kBase) {
      return InvalidArgumentError("D_0 (" + base_data + "): " + e.file +
                                  " is not a base demonstration");
    }
    if (e.meta.task == task) out.base.push_back(&e);
  }
  if (out.base.empty()) {
    return InvalidArgumentError("D_0 (" + base_data + ") holds no base episode of task '" + task +
                                "'");
  }
  if (round == 0) {
    out.advantage_new = out.base;
    out.policy_new = out.base;
    return out;
  }
  const std::string round_file =
      (fs::path(coordinator_data) / "rounds" / std::to_string(round) / "round.json").string();
  HILUMI_ASSIGN_OR_RETURN(std::string text, ReadFileBytes(round_file, 16u << 20));
  HILUMI_ASSIGN_OR_RETURN(nlohmann::json info, ParseJson(text, round_file));
  if (!info.is_object() || info.value("schema", "") != "hilumi.round" || !info.contains("union") ||
      !info["union"].is_object()) {
    return InvalidArgumentError(round_file + ": not a round file with unions");
  }
  if (info.value("task", "") != task) {
    return InvalidArgumentError(round_file + ": round " + std::to_string(round) + " is of task '" +
                                info.value("task", "") + "', this bridge trains '" + task + "'");
  }
  for (const char* stream : {"advantage", "policy"}) {
    const nlohmann::json& u = info["union"][stream];
    if (!u.is_object() || !u.contains("dir") || !u["dir"].is_string()) {
      return InvalidArgumentError(round_file + ": union." + stream + ".dir is missing");
    }
    const std::string dir = (fs::path(coordinator_data) / u["dir"].get<std::string>()).string();
    HILUMI_ASSIGN_OR_RETURN(
        models::DatasetData d,
        Load(dir, std::string("the ") + stream + " union of round " + std::to_string(round),
             progress));
    out.datasets.push_back(std::move(d));
    const bool adv = std::string(stream) == "advantage";
    const dataset::EpisodeStream want =
        adv ? dataset::EpisodeStream::kAdvantage : dataset::EpisodeStream::kPolicy;
    size_t fresh = 0;
    for (const EpisodeData& e : out.datasets.back().episodes) {
      if (e.meta.stream != want || e.meta.task != task || e.meta.round < 1 ||
          e.meta.round > static_cast<int64_t>(round)) {
        return InvalidArgumentError(
            e.file + ": a " + std::string(dataset::EpisodeStreamName(e.meta.stream)) +
            " episode of round " + std::to_string(e.meta.round) + " in the " + stream +
            " union of round " + std::to_string(round));
      }
      const bool is_new = e.meta.round == static_cast<int64_t>(round);
      fresh += is_new;
      auto& set = adv ? (is_new ? out.advantage_new : out.advantage_history)
                      : (is_new ? out.policy_new : out.policy_history);
      set.push_back(&e);
    }
    if (fresh == 0) {
      return InvalidArgumentError("the " + std::string(stream) + " union of round " +
                                  std::to_string(round) + " holds no episode of round " +
                                  std::to_string(round));
    }
  }
  // D^A_0 = D^P_0 = D_0: the base data is history in every later round.
  out.advantage_history.insert(out.advantage_history.begin(), out.base.begin(), out.base.end());
  out.policy_history.insert(out.policy_history.begin(), out.base.begin(), out.base.end());
  return out;
}

Result<double> MeanBaseLength(const std::vector<const EpisodeData*>& base) {
  std::vector<size_t> lengths;
  for (const EpisodeData* e : base) lengths.push_back(e->size());
  return math::MeanBaseLength(lengths);
}

Result<nlohmann::json> MixManifest(const std::vector<const EpisodeData*>& fresh,
                                   const std::vector<const EpisodeData*>& history, double alpha,
                                   double mean_base_length) {
  if (!(alpha >= 0.0 && alpha <= 1.0)) return InvalidArgumentError("alpha must be in [0, 1]");
  if (fresh.empty() && alpha > 0.0) return InvalidArgumentError("Mix: the new set is empty");
  // With no history every draw is new (round 0), whatever alpha says.
  const double a = history.empty() ? 1.0 : alpha;
  nlohmann::json out = {{"schema", "hilumi.mix"}, {"schema_version", 1}, {"alpha", a}};
  for (bool is_new : {true, false}) {
    const auto& set = is_new ? fresh : history;
    size_t frames = 0;
    for (const EpisodeData* e : set) frames += e->size();
    const double weight = is_new ? a : 1.0 - a;
    nlohmann::json episodes = nlohmann::json::array();
    for (const EpisodeData* e : set) {
      nlohmann::json j = {
          {"file", fs::absolute(e->file).lexically_normal().string()},
          {"episode_id", e->meta.episode_id},
          {"stream", std::string(dataset::EpisodeStreamName(e->meta.stream))},
          {"round", e->meta.round},
          {"task", e->meta.task},
          {"frames", e->size()},
          {"probability", frames == 0 ? 0.0 : weight * static_cast<double>(e->size()) / frames}};
      if (mean_base_length > 0) {
        auto z = e->meta.stream == dataset::EpisodeStream::kBase
                     ? math::BaseProgressTargets(e->size())
                     : math::SegmentProgressTargets(e->size(), mean_base_length);
        if (!z.ok()) return z.status().WithContext(e->file);
        j["progress"] = *z;
      }
      episodes.push_back(std::move(j));
    }
    out[is_new ? "new" : "history"] = {{"frames", frames}, {"episodes", std::move(episodes)}};
  }
  if (mean_base_length > 0) out["mean_base_length"] = mean_base_length;
  return out;
}

std::string PromptWithTag(const std::string& instruction, const std::string& tag) {
  return instruction + " " + tag;
}

Result<nlohmann::json> WriteAcbcExport(const std::string& dir, const RoundData& data,
                                       const models::BaseLabelsByTask& labels,
                                       const AcbcExportOptions& options) {
  std::error_code ec;
  fs::create_directories(fs::path(dir) / "episodes", ec);
  if (ec) return UnavailableError("cannot create " + dir + "/episodes: " + ec.message());
  HILUMI_ASSIGN_OR_RETURN(nlohmann::json mix,
                          MixManifest(data.policy_new, data.policy_history, options.alpha, 0.0));
  nlohmann::json out = {{"schema", "hilumi.acbc"},
                        {"schema_version", 1},
                        {"round", data.round},
                        {"alpha", mix["alpha"]},
                        {"positive_tag", options.positive_tag},
                        {"negative_tag", options.negative_tag},
                        {"plain_bc", options.plain_bc},
                        {"kappa_by_task", labels.kappa_by_task},
                        {"episodes", nlohmann::json::array()}};
  size_t frames = 0, positive = 0;
  for (const char* set : {"new", "history"}) {
    const auto& episodes = std::string(set) == "new" ? data.policy_new : data.policy_history;
    for (size_t i = 0; i < episodes.size(); ++i) {
      const EpisodeData* e = episodes[i];
      const std::string name = fs::path(e->file).filename().string();
      const fs::path target = fs::path(dir) / "episodes" / name;
      if (fs::exists(target, ec)) {
        // A second run of this step finds its link in place; any other file of that name is
        // a clash between two sets' episode names, never silently taken for this one.
        if (!fs::equivalent(target, e->file, ec)) {
          HILUMI_ASSIGN_OR_RETURN(const std::string a, Sha256File(target.string()));
          HILUMI_ASSIGN_OR_RETURN(const std::string b, Sha256File(e->file));
          if (a != b) {
            return AlreadyExistsError("ACBC export: " + target.string() +
                                      " is another episode than " + e->file +
                                      " (two policy episodes share a file name)");
          }
        }
      } else {
        fs::create_hard_link(e->file, target, ec);
        if (ec) {
          ec.clear();
          fs::copy_file(e->file, target, ec);
          if (ec) return UnavailableError("cannot link or copy " + e->file + ": " + ec.message());
        }
      }
      nlohmann::json runs = nlohmann::json::array();
      const auto it = labels.labels.find(e);
      std::string current;
      size_t from = 0;
      for (size_t t = 0; t <= e->size(); ++t) {
        std::string prompt;
        if (t < e->size()) {
          bool pos = true;
          if (!options.plain_bc && it != labels.labels.end()) {
            pos = it->second[t] == math::AcbcLabel::kPositive;
          }
          positive += pos;
          prompt = PromptWithTag(e->meta.task, pos ? options.positive_tag : options.negative_tag);
        }
        if (t == e->size() || (t > 0 && prompt != current)) {
          runs.push_back({{"from", from}, {"to", t}, {"prompt", current}});
          from = t;
        }
        current = prompt;
      }
      frames += e->size();
      out["episodes"].push_back(
          {{"file", "episodes/" + name},
           {"source", fs::absolute(e->file).lexically_normal().string()},
           {"set", set},
           {"stream", std::string(dataset::EpisodeStreamName(e->meta.stream))},
           {"round", e->meta.round},
           {"frames", e->size()},
           {"probability", mix[set]["episodes"][i]["probability"]},
           {"prompts", std::move(runs)}});
    }
  }
  out["frames"] = frames;
  out["positive_frames"] = positive;
  HILUMI_RETURN_IF_ERROR(WriteFileAtomically(dir + "/acbc.json", out.dump(1) + "\n"));
  return out;
}

}  // namespace hilumi::trainer_bridge
