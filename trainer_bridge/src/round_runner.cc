#include "hilumi/trainer_bridge/round_runner.h"

#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <optional>

#include "hilumi/base/file_util.h"
#include "hilumi/base/json.h"
#include "hilumi/base/sha256.h"
#include "hilumi/models/advantage_model.h"
#include "hilumi/models/calibration.h"
#include "hilumi/models/reference_policy.h"
#include "hilumi/trainer_bridge/command.h"
#include "hilumi/trainer_bridge/round_data.h"

namespace hilumi::trainer_bridge {

namespace fs = std::filesystem;
using models::EpisodeData;

namespace {

std::string Prefix(const BridgeConfig& c) {
  if (!c.version_prefix.empty()) return c.version_prefix;
  std::string out;
  for (char ch : c.task) {
    const bool word = std::isalnum(static_cast<unsigned char>(ch)) != 0;
    if (word) {
      out += static_cast<char>(std::tolower(static_cast<unsigned char>(ch)));
    } else if (!out.empty() && out.back() != '-') {
      out += '-';
    }
  }
  while (!out.empty() && out.back() == '-') out.pop_back();
  return out.empty() ? "task" : out;
}

std::string RegistryDir(const BridgeConfig& c, uint32_t round) {
  std::string p = Prefix(c);
  for (char& ch : p) {
    if (ch == '/') ch = '_';
  }
  return (fs::absolute(c.registry) / p / ("r" + std::to_string(round))).lexically_normal().string();
}

std::string Now() {
  const auto t = std::chrono::system_clock::to_time_t(std::chrono::system_clock::now());
  char buf[32];
  std::tm tm{};
  gmtime_r(&t, &tm);
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

double Seconds(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - since).count();
}

// The state of one round's run, kept in <work>/rounds/<r>/state.json.
class RoundState {
 public:
  static Result<RoundState> Open(const BridgeConfig& c, uint32_t round) {
    RoundState s;
    s.dir_ = (fs::absolute(c.work_dir) / "rounds" / std::to_string(round)).lexically_normal();
    std::error_code ec;
    fs::create_directories(s.dir_, ec);
    if (ec) return UnavailableError("cannot create " + s.dir_.string() + ": " + ec.message());
    s.path_ = (s.dir_ / "state.json").string();
    s.state_ = {{"schema", "hilumi.bridge_round"},
                {"schema_version", 1},
                {"round", round},
                {"task", c.task},
                {"steps", nlohmann::json::object()}};
    if (fs::exists(s.path_, ec)) {
      HILUMI_ASSIGN_OR_RETURN(std::string text, ReadFileBytes(s.path_, 64u << 20));
      HILUMI_ASSIGN_OR_RETURN(nlohmann::json j, ParseJson(text, s.path_));
      if (!j.is_object() || j.value("schema", "") != "hilumi.bridge_round" ||
          !j.contains("steps") || !j["steps"].is_object()) {
        return DataLossError(s.path_ +
                             ": not a bridge round state; move it away to redo the round");
      }
      if (j.value("task", "") != c.task) {
        return FailedPreconditionError(s.path_ + " is of task '" + j.value("task", "") +
                                       "', the bridge trains '" + c.task + "'");
      }
      s.state_ = std::move(j);
    }
    return s;
  }

  // A recorded step whose files all still hash as recorded.
  bool Done(const std::string& step) const {
    const auto& steps = state_["steps"];
    if (!steps.contains(step)) return false;
    const auto& files = steps[step].value("files", nlohmann::json::object());
    for (const auto& [path, sha] : files.items()) {
      auto got = Sha256File(path);
      if (!got.ok() || *got != sha.get<std::string>()) return false;
    }
    return true;
  }
  const nlohmann::json& Step(const std::string& step) const { return state_["steps"][step]; }

  // Records the run's inputs; a different record from an earlier run forgets every step.
  // Returns whether the steps were forgotten.
  Result<bool> SetInputs(const nlohmann::json& inputs) {
    const bool changed =
        state_.contains("inputs") && state_["inputs"] != inputs && !state_["steps"].empty();
    if (changed) state_["steps"] = nlohmann::json::object();
    if (!state_.contains("inputs") || state_["inputs"] != inputs) {
      state_["inputs"] = inputs;
      HILUMI_RETURN_IF_ERROR(WriteFileAtomically(path_, state_.dump(2) + "\n"));
    }
    return changed;
  }

  // Records `step` with `record` (its "files": {path: sha256} are checked on resume) and
  // forgets every later step, whose inputs this one just made again.
  Status Record(const std::string& step, nlohmann::json record) {
    record["finished"] = Now();
    bool later = false;
    for (const std::string& s : RoundSteps()) {
      if (later) state_["steps"].erase(s);
      if (s == step) later = true;
    }
    state_["steps"][step] = std::move(record);
    return WriteFileAtomically(path_, state_.dump(2) + "\n");
  }

  std::string File(const std::string& name) const { return (dir_ / name).string(); }
  const nlohmann::json& json() const { return state_; }

 private:
  fs::path dir_;
  std::string path_;
  nlohmann::json state_;
};

Result<nlohmann::json> Files(std::initializer_list<std::string> paths) {
  nlohmann::json j = nlohmann::json::object();
  for (const std::string& p : paths) {
    HILUMI_ASSIGN_OR_RETURN(std::string sha, Sha256File(p));
    j[p] = sha;
  }
  return j;
}

Status WriteJson(const std::string& path, const nlohmann::json& j) {
  return WriteFileAtomically(path, j.dump(1) + "\n");
}

Result<nlohmann::json> ReadJson(const std::string& path) {
  HILUMI_ASSIGN_OR_RETURN(std::string text, ReadFileBytes(path, 256u << 20));
  return ParseJson(text, path);
}

// Per-frame labels as text, one '1' (positive) or '0' per frame, keyed by episode file.
nlohmann::json LabelsJson(const models::BaseLabelsByTask& l) {
  nlohmann::json eps = nlohmann::json::object();
  for (const auto& [e, labels] : l.labels) {
    std::string bits;
    for (math::AcbcLabel b : labels) bits += b == math::AcbcLabel::kPositive ? '1' : '0';
    eps[e->file] = bits;
  }
  return {{"kappa_by_task", l.kappa_by_task},
          {"positives", l.positives},
          {"negatives", l.negatives},
          {"episodes", eps}};
}

Result<models::BaseLabelsByTask> LabelsFromJson(const nlohmann::json& j, const RoundData& data) {
  models::BaseLabelsByTask l;
  l.kappa_by_task = j.at("kappa_by_task").get<std::map<std::string, double>>();
  l.positives = j.at("positives").get<size_t>();
  l.negatives = j.at("negatives").get<size_t>();
  const auto& eps = j.at("episodes");
  for (const EpisodeData* e : data.base) {
    if (!eps.contains(e->file)) return DataLossError("labels.json has no labels for " + e->file);
    const std::string bits = eps[e->file].get<std::string>();
    if (bits.size() != e->size()) return DataLossError("labels.json: wrong length for " + e->file);
    std::vector<math::AcbcLabel> v;
    for (char b : bits)
      v.push_back(b == '1' ? math::AcbcLabel::kPositive : math::AcbcLabel::kNegative);
    l.labels[e] = std::move(v);
  }
  return l;
}

// An external trainer's base scores: {"episodes": [{"file", "scores": [A_0 ..]}]}.
Result<std::map<std::string, std::vector<double>>> ReadScores(const std::string& path) {
  HILUMI_ASSIGN_OR_RETURN(nlohmann::json j, ReadJson(path));
  if (!j.is_object() || !j.contains("episodes") || !j["episodes"].is_array()) {
    return InvalidArgumentError(path + ": expected {\"episodes\": [{\"file\", \"scores\"}]}");
  }
  std::map<std::string, std::vector<double>> out;
  for (const auto& e : j["episodes"]) {
    if (!e.is_object() || !e.contains("file") || !e["file"].is_string() || !e.contains("scores") ||
        !e["scores"].is_array()) {
      return InvalidArgumentError(path + ": an entry without file and scores");
    }
    std::vector<double> s;
    for (const auto& x : e["scores"]) {
      if (!x.is_number() || !std::isfinite(x.get<double>())) {
        return InvalidArgumentError(path + ": " + e["file"].get<std::string>() +
                                    " has a score that is not a finite number");
      }
      s.push_back(x.get<double>());
    }
    out[fs::absolute(e["file"].get<std::string>()).lexically_normal().string()] = std::move(s);
  }
  return out;
}

class Runner {
 public:
  Runner(const BridgeConfig& c, uint32_t round, const RunHooks& hooks)
      : c_(c), round_(round), hooks_(hooks) {}

  Result<RoundResult> Run() {
    HILUMI_ASSIGN_OR_RETURN(RoundState st, RoundState::Open(c_, round_));
    state_.emplace(std::move(st));
    if (round_ > 0) {
      // theta_{r-1}, psi_{r-1}: the newest registered round below r (a round the admin
      // aborted has no models; its data is not in the unions either).
      auto prev = NewestRegistered(c_, round_);
      if (!prev.ok()) {
        return prev.status().WithContext("round " + std::to_string(round_) +
                                         " continues from the newest registered round");
      }
      previous_round_ = prev->round;
      previous_.policy = prev->policy;
      previous_.advantage = prev->advantage;
      previous_.state_tau_a =
          prev->state["advantage"].value("tau_a_by_task", nlohmann::json::object());
      previous_.state_tau_p =
          prev->state["policy"].value("tau_p_by_task", nlohmann::json::object());
    }
    HILUMI_ASSIGN_OR_RETURN(const nlohmann::json inputs, Inputs());
    HILUMI_ASSIGN_OR_RETURN(const bool changed, state_->SetInputs(inputs));
    if (changed) {
      Say("inputs changed since the recorded run (configuration, data or parent models): "
          "starting the round over");
    }
    RoundResult result;
    result.round = round_;
    bool redo = false;  // once one step runs again, every later one does
    for (const std::string& step : RoundSteps()) {
      if (hooks_.cancel != nullptr && hooks_.cancel->load()) {
        return UnavailableError("round " + std::to_string(round_) + " stopped before step " + step +
                                "; it resumes at the next run");
      }
      if (!redo && state_->Done(step)) {
        result.steps_skipped.push_back(step);
        continue;
      }
      redo = true;
      Say(step + ": started");
      const auto t0 = std::chrono::steady_clock::now();
      HILUMI_ASSIGN_OR_RETURN(nlohmann::json record, RunStep(step));
      record["seconds"] = Seconds(t0);
      HILUMI_RETURN_IF_ERROR(state_->Record(step, std::move(record)));
      result.steps_run.push_back(step);
      if (hooks_.after_step) HILUMI_RETURN_IF_ERROR(hooks_.after_step(step));
    }
    HILUMI_ASSIGN_OR_RETURN(RoundResult registered, ReadRegistered(c_, round_));
    registered.steps_run = std::move(result.steps_run);
    registered.steps_skipped = std::move(result.steps_skipped);
    registered.state = state_->json();
    return registered;
  }

 private:
  void Say(const std::string& line) {
    if (hooks_.progress) hooks_.progress("round " + std::to_string(round_) + " " + line);
  }

  // What the steps' results depend on besides their own files (see the header).
  Result<nlohmann::json> Inputs() const {
    auto sha_or_empty = [](const std::string& path) -> std::string {
      if (path.empty() || !fs::exists(path)) return "";
      auto sha = Sha256File(path);
      return sha.ok() ? *sha : "";
    };
    nlohmann::json j = {
        {"task", c_.task},
        {"alpha", c_.alpha},
        {"eta", c_.eta},
        {"horizon_k", c_.horizon_k},
        {"seed", c_.seed},
        {"plain_bc", c_.plain_bc},
        {"tags", {c_.positive_tag, c_.negative_tag}},
        {"tau_p", {c_.fixed_tau_p, c_.tau_p_quantile}},
        {"kind", c_.kind == TrainerKind::kCommand ? "command" : "reference"},
        {"advantage",
         {c_.advantage.steps, c_.advantage.batch, c_.advantage.learning_rate,
          c_.advantage.weight_decay, c_.advantage.hidden}},
        {"policy",
         {c_.policy.chunk_length, c_.policy.max_index, c_.policy.neighbours,
          c_.policy.other_label_weight, c_.policy.colour_weight, c_.policy.thumbnail_weight,
          c_.policy.proprio_weight, c_.policy.local_neighbours, c_.policy.local_ridge}},
        {"command",
         {c_.command.advantage, c_.command.policy, c_.command.policy_lr, c_.command.advantage_lr,
          c_.command.warmup_steps, c_.command.batch, c_.command.weight_decay, c_.command.steps}},
        {"base_manifest", sha_or_empty(c_.base_data + "/manifest.json")},
        {"heldout_manifest",
         c_.heldout_data.empty() ? "" : sha_or_empty(c_.heldout_data + "/manifest.json")},
        {"round_json", round_ == 0 ? ""
                                   : sha_or_empty((fs::path(c_.coordinator_data) / "rounds" /
                                                   std::to_string(round_) / "round.json")
                                                      .string())},
        {"parent", {previous_.policy.sha256, previous_.advantage.sha256}}};
    return j;
  }

  Status EnsureData() {
    if (data_) return Status::Ok();
    auto d = LoadRoundData(round_, c_.base_data, c_.coordinator_data, c_.task,
                           [&](const std::string& what, size_t done, size_t total) {
                             if (done == total) {
                               Say("data: " + what + ": " + std::to_string(total) + " frames");
                             }
                           });
    if (!d.ok()) return d.status();
    data_ = std::make_unique<RoundData>(std::move(*d));
    return Status::Ok();
  }

  Result<nlohmann::json> RunStep(const std::string& step) {
    if (step == "data") return StepData();
    if (step == "advantage") return StepAdvantage();
    if (step == "labels") return StepLabels();
    if (step == "acbc") return StepAcbc();
    if (step == "policy") return StepPolicy();
    if (step == "tau_p") return StepTauP();
    return StepRegister();
  }

  std::string Init(bool policy) const {
    if (round_ == 0) return "";
    return policy ? previous_.policy.uri : previous_.advantage.uri;
  }

  std::map<std::string, std::string> Values(bool policy) const {
    const CommandTrainer& t = c_.command;
    char lr[32];
    std::snprintf(lr, sizeof lr, "%.10g", policy ? t.policy_lr : t.advantage_lr);
    char wd[32];
    std::snprintf(wd, sizeof wd, "%.10g", t.weight_decay);
    return {{"round", std::to_string(round_)},
            {"task", c_.task},
            {"work", state_->File("")},
            {"base_data", fs::absolute(c_.base_data).string()},
            {"advantage_manifest", state_->File("advantage_mix.json")},
            {"policy_manifest", state_->File("policy_mix.json")},
            {"acbc_dir", state_->File("acbc")},
            {"acbc_manifest", state_->File("acbc/acbc.json")},
            {"init", Init(policy)},
            {"out", state_->File(policy ? "policy.model" : "advantage.model")},
            {"scores_out", state_->File("base_scores.json")},
            {"steps", std::to_string(t.steps)},
            {"batch", std::to_string(t.batch)},
            {"lr", lr},
            {"warmup_steps", std::to_string(t.warmup_steps)},
            {"weight_decay", wd},
            {"alpha", std::to_string(c_.alpha)},
            {"eta", std::to_string(c_.eta)},
            {"horizon_k", std::to_string(c_.horizon_k)},
            {"seed", std::to_string(c_.seed + round_)}};
  }

  Result<nlohmann::json> RunExternal(bool policy) {
    const std::string& tmpl = policy ? c_.command.policy : c_.command.advantage;
    HILUMI_ASSIGN_OR_RETURN(std::string cmd, ExpandTemplate(tmpl, Values(policy)));
    const std::string log = state_->File(policy ? "policy.log" : "advantage.log");
    Say(std::string(policy ? "policy" : "advantage") + ": running the trainer command, log " + log);
    HILUMI_ASSIGN_OR_RETURN(CommandOutcome o,
                            RunCommand(cmd, log, c_.command.time_limit_s, hooks_.cancel));
    return nlohmann::json{{"command", cmd}, {"log", log}, {"command_seconds", o.seconds}};
  }

  Result<nlohmann::json> StepData() {
    HILUMI_RETURN_IF_ERROR(EnsureData());
    HILUMI_ASSIGN_OR_RETURN(const double lbar, MeanBaseLength(data_->base));
    HILUMI_ASSIGN_OR_RETURN(
        nlohmann::json adv,
        MixManifest(data_->advantage_new, data_->advantage_history, c_.alpha, lbar));
    HILUMI_ASSIGN_OR_RETURN(nlohmann::json pol,
                            MixManifest(data_->policy_new, data_->policy_history, c_.alpha, 0.0));
    adv["round"] = pol["round"] = round_;
    adv["task"] = pol["task"] = c_.task;
    HILUMI_RETURN_IF_ERROR(WriteJson(state_->File("advantage_mix.json"), adv));
    HILUMI_RETURN_IF_ERROR(WriteJson(state_->File("policy_mix.json"), pol));
    HILUMI_ASSIGN_OR_RETURN(nlohmann::json files, Files({state_->File("advantage_mix.json"),
                                                         state_->File("policy_mix.json")}));
    Say("data: D^A new " + std::to_string(adv["new"]["frames"].get<size_t>()) +
        " frames, history " + std::to_string(adv["history"]["frames"].get<size_t>()) +
        "; D^P new " + std::to_string(pol["new"]["frames"].get<size_t>()) + ", history " +
        std::to_string(pol["history"]["frames"].get<size_t>()));
    return nlohmann::json{{"files", files},
                          {"mean_base_length", lbar},
                          {"advantage_frames", {adv["new"]["frames"], adv["history"]["frames"]}},
                          {"policy_frames", {pol["new"]["frames"], pol["history"]["frames"]}}};
  }

  Result<nlohmann::json> StepAdvantage() {
    if (c_.kind == TrainerKind::kCommand) {
      HILUMI_ASSIGN_OR_RETURN(nlohmann::json rec, RunExternal(false));
      const std::string out = state_->File("advantage.model");
      const std::string scores = state_->File("base_scores.json");
      for (const std::string& f : {out, scores}) {
        if (!fs::exists(f)) {
          return FailedPreconditionError("the advantage trainer command exited 0 but wrote no " +
                                         f + "; log " + rec["log"].get<std::string>());
        }
      }
      HILUMI_ASSIGN_OR_RETURN(rec["files"], Files({out, scores}));
      rec["model"] = out;
      return rec;
    }
    HILUMI_RETURN_IF_ERROR(EnsureData());
    std::optional<models::AdvantageModel> init;
    if (round_ > 0) {
      HILUMI_ASSIGN_OR_RETURN(models::AdvantageModel m, models::AdvantageModel::Load(Init(false)));
      init = std::move(m);
    }
    models::AdvantageTrainOptions o = c_.advantage;
    o.alpha = c_.alpha;
    o.seed = c_.seed + round_;
    o.calibration_horizon_k = c_.horizon_k;
    o.calibration_eta = c_.eta;
    std::vector<double> losses;
    auto model = models::AdvantageModel::Train(
        data_->advantage_new, data_->advantage_history, o, init ? &*init : nullptr,
        [&](size_t step, double loss) {
          losses.push_back(loss);
          if (step % 1000 == 0 || step == o.steps) {
            char line[96];
            std::snprintf(line, sizeof line, "advantage: step %zu/%zu, loss %.5f", step, o.steps,
                          loss);
            Say(line);
          }
        });
    if (!model.ok()) return model.status().WithContext("advantage training");
    const std::string out = state_->File("advantage.hlm");
    nlohmann::json header = {{"round", round_},
                             {"task", c_.task},
                             {"init_sha256", init ? init->sha256() : ""},
                             {"advantage_mix", state_->File("advantage_mix.json")}};
    HILUMI_RETURN_IF_ERROR(model->Save(out, header));
    HILUMI_ASSIGN_OR_RETURN(nlohmann::json files, Files({out}));
    return nlohmann::json{{"files", files},
                          {"model", out},
                          {"final_loss", model->final_loss()},
                          {"losses", losses},
                          {"calibration", model->calibration()->ToJson()}};
  }

  Result<nlohmann::json> StepLabels() {
    HILUMI_RETURN_IF_ERROR(EnsureData());
    models::BaseLabelsByTask labels;
    if (!c_.plain_bc) {
      std::function<Result<std::vector<double>>(const EpisodeData&)> scores;
      std::optional<models::AdvantageModel> f;
      std::map<std::string, std::vector<double>> external;
      if (c_.kind == TrainerKind::kCommand) {
        HILUMI_ASSIGN_OR_RETURN(external, ReadScores(state_->File("base_scores.json")));
        scores = [&](const EpisodeData& e) -> Result<std::vector<double>> {
          const auto it = external.find(fs::absolute(e.file).lexically_normal().string());
          if (it == external.end()) {
            return InvalidArgumentError(state_->File("base_scores.json") + " has no scores for " +
                                        e.file);
          }
          return it->second;
        };
      } else {
        HILUMI_ASSIGN_OR_RETURN(models::AdvantageModel m,
                                models::AdvantageModel::Load(state_->Step("advantage")["model"]));
        f = std::move(m);
        scores = [&](const EpisodeData& e) -> Result<std::vector<double>> {
          return models::KApartAdvantages(*f, e, c_.horizon_k);
        };
      }
      HILUMI_ASSIGN_OR_RETURN(labels,
                              models::LabelBaseByTask(data_->base, scores, c_.horizon_k, c_.eta));
    }
    // tau_A belongs to f_psi0 and D_0 (SPEC.md): round 0 sets it, later rounds carry it.
    nlohmann::json tau_a = nlohmann::json::object();
    if (round_ == 0) {
      for (const auto& [task, kappa] : labels.kappa_by_task) tau_a[task] = kappa / 2.0;
      if (c_.kind == TrainerKind::kReference && !c_.plain_bc) {
        // The reference model calibrated itself on the same pairs: the two must agree.
        const auto cal =
            models::AdvantageCalibration::FromJson(state_->Step("advantage")["calibration"]);
        if (!cal.ok()) return cal.status();
        for (const auto& t : cal->tasks) {
          if (std::abs(t.tau_a - tau_a.value(t.task, 0.0)) > 1e-9) {
            return InternalError("tau_A of task '" + t.task + "': the model's calibration says " +
                                 std::to_string(t.tau_a) + ", the bridge's labels " +
                                 std::to_string(tau_a.value(t.task, 0.0)));
          }
        }
      }
    } else {
      tau_a = previous_.state_tau_a;
    }
    const std::string path = state_->File("labels.json");
    HILUMI_RETURN_IF_ERROR(WriteJson(path, LabelsJson(labels)));
    HILUMI_ASSIGN_OR_RETURN(nlohmann::json files, Files({path}));
    for (const auto& [task, kappa] : labels.kappa_by_task) {
      char line[200];
      std::snprintf(line, sizeof line,
                    "labels: kappa_%u of '%s' = %.4f (%zu positive, %zu negative)", round_,
                    task.c_str(), kappa, labels.positives, labels.negatives);
      Say(line);
    }
    return nlohmann::json{{"files", files},
                          {"kappa_by_task", labels.kappa_by_task},
                          {"tau_a_by_task", tau_a},
                          {"positives", labels.positives},
                          {"negatives", labels.negatives}};
  }

  Result<nlohmann::json> StepAcbc() {
    HILUMI_RETURN_IF_ERROR(EnsureData());
    HILUMI_ASSIGN_OR_RETURN(nlohmann::json lj, ReadJson(state_->File("labels.json")));
    HILUMI_ASSIGN_OR_RETURN(models::BaseLabelsByTask labels, LabelsFromJson(lj, *data_));
    AcbcExportOptions o{c_.positive_tag, c_.negative_tag, c_.alpha, c_.plain_bc};
    HILUMI_ASSIGN_OR_RETURN(nlohmann::json acbc,
                            WriteAcbcExport(state_->File("acbc"), *data_, labels, o));
    HILUMI_ASSIGN_OR_RETURN(nlohmann::json files, Files({state_->File("acbc/acbc.json")}));
    Say("acbc: " + std::to_string(acbc["episodes"].size()) + " episodes, " +
        std::to_string(acbc["frames"].get<size_t>()) + " frames, " +
        std::to_string(acbc["positive_frames"].get<size_t>()) + " with the positive tag");
    return nlohmann::json{{"files", files},
                          {"episodes", acbc["episodes"].size()},
                          {"frames", acbc["frames"]},
                          {"positive_frames", acbc["positive_frames"]}};
  }

  Result<nlohmann::json> StepPolicy() {
    if (c_.kind == TrainerKind::kCommand) {
      HILUMI_ASSIGN_OR_RETURN(nlohmann::json rec, RunExternal(true));
      const std::string out = state_->File("policy.model");
      if (!fs::exists(out)) {
        return FailedPreconditionError("the policy trainer command exited 0 but wrote no " + out +
                                       "; log " + rec["log"].get<std::string>());
      }
      HILUMI_ASSIGN_OR_RETURN(rec["files"], Files({out}));
      rec["model"] = out;
      return rec;
    }
    HILUMI_RETURN_IF_ERROR(EnsureData());
    std::optional<models::AdvantageModel> labeler;
    if (!c_.plain_bc) {
      HILUMI_ASSIGN_OR_RETURN(models::AdvantageModel m,
                              models::AdvantageModel::Load(state_->Step("advantage")["model"]));
      labeler = std::move(m);
    }
    std::optional<models::ReferencePolicy> init;
    if (round_ > 0) {
      HILUMI_ASSIGN_OR_RETURN(models::ReferencePolicy m, models::ReferencePolicy::Load(Init(true)));
      init = std::move(m);
    }
    models::PolicyTrainOptions o = c_.policy;
    o.alpha = c_.alpha;
    o.eta = c_.eta;
    o.horizon_k = c_.horizon_k;
    o.plain_bc = c_.plain_bc;
    o.seed = c_.seed + round_;
    auto policy =
        models::ReferencePolicy::Train(data_->policy_new, data_->policy_history,
                                       labeler ? &*labeler : nullptr, o, init ? &*init : nullptr);
    if (!policy.ok()) return policy.status().WithContext("policy training");
    // The index labels base frames with the same function as the labels step: same kappa_r.
    const auto& kappa = state_->Step("labels")["kappa_by_task"];
    for (const auto& [task, k] : policy->label_stats().kappa_by_task) {
      if (!kappa.contains(task) || std::abs(kappa[task].get<double>() - k) > 1e-12) {
        return InternalError("kappa_r of task '" + task + "' differs between the labels step and " +
                             "the policy's index");
      }
    }
    const std::string out = state_->File("policy.hlm");
    nlohmann::json header = {{"round", round_},
                             {"task", c_.task},
                             {"init_sha256", init ? init->sha256() : ""},
                             {"advantage_sha256", labeler ? labeler->sha256() : ""},
                             {"acbc", state_->File("acbc/acbc.json")}};
    HILUMI_RETURN_IF_ERROR(policy->Save(out, header));
    HILUMI_ASSIGN_OR_RETURN(nlohmann::json files, Files({out}));
    const size_t left_out = policy->label_stats().incomplete_chunks;
    Say("policy: " + std::to_string(policy->index_size()) + " samples indexed, " +
        std::to_string(left_out) +
        " frames left out (no whole chunk of T actions after them before their episode ends)");
    return nlohmann::json{{"files", files},
                          {"model", out},
                          {"index_size", policy->index_size()},
                          {"incomplete_chunks", left_out}};
  }

  Result<nlohmann::json> StepTauP() {
    nlohmann::json tau_p = nlohmann::json::object();
    std::string how;
    if (round_ > 0) {
      tau_p = previous_.state_tau_p;
      how = "carried from round " + std::to_string(previous_round_);
    } else if (c_.fixed_tau_p > 0) {
      tau_p[c_.task] = c_.fixed_tau_p;
      how = "fixed in the configuration";
    } else if (!c_.heldout_data.empty() && c_.kind == TrainerKind::kReference) {
      auto held = models::LoadDataset(c_.heldout_data);
      if (!held.ok()) return held.status().WithContext("heldout_data");
      HILUMI_ASSIGN_OR_RETURN(models::ReferencePolicy p,
                              models::ReferencePolicy::Load(state_->Step("policy")["model"]));
      std::vector<const EpisodeData*> eps;
      for (const EpisodeData& e : held->episodes) eps.push_back(&e);
      models::PolicyThresholdOptions o;
      o.quantile = c_.tau_p_quantile;
      o.seed = c_.seed;
      HILUMI_ASSIGN_OR_RETURN(auto thresholds, models::CalibratePolicyThreshold(p, eps, o));
      nlohmann::json detail = nlohmann::json::array();
      for (const auto& t : thresholds) {
        tau_p[t.task] = t.tau_p;
        detail.push_back({{"task", t.task},
                          {"episodes", t.episodes},
                          {"frames", t.frames},
                          {"median", t.median},
                          {"max", t.max},
                          {"tau_p", t.tau_p}});
        char line[240];
        std::snprintf(line, sizeof line,
                      "tau_p: '%s': %.4f = the %.2f quantile of ES over %zu frames of %zu held-out "
                      "base episodes (median %.4f)",
                      t.task.c_str(), t.tau_p, c_.tau_p_quantile, t.frames, t.episodes, t.median);
        Say(line);
      }
      char q[32];
      std::snprintf(q, sizeof q, "%g", c_.tau_p_quantile);
      how = std::string("the ") + q + " quantile of ES over held-out base data (" +
            c_.heldout_data + ")";
      return nlohmann::json{{"tau_p_by_task", tau_p}, {"how", how}, {"detail", detail}};
    } else {
      how = "not calibrated (no heldout_data and no training.tau_p)";
    }
    return nlohmann::json{{"tau_p_by_task", tau_p}, {"how", how}};
  }

  Result<nlohmann::json> StepRegister() {
    const std::string dir = RegistryDir(c_, round_);
    std::error_code ec;
    fs::create_directories(dir, ec);
    if (ec) return UnavailableError("cannot create " + dir + ": " + ec.message());
    nlohmann::json lineage = {{"schema", "hilumi.lineage"},
                              {"schema_version", 1},
                              {"round", round_},
                              {"task", c_.task},
                              {"registered", Now()},
                              {"bridge", c_.id},
                              {"backend", c_.backend},
                              {"work", state_->File("")}};
    nlohmann::json files = nlohmann::json::object();
    for (bool policy : {false, true}) {
      const nlohmann::json& step = state_->Step(policy ? "policy" : "advantage");
      const std::string src = step["model"].get<std::string>();
      const std::string ext = fs::path(src).extension().string();
      const std::string dst = dir + "/" + (policy ? "policy" : "advantage") + ext;
      if (!fs::is_regular_file(src)) {
        return FailedPreconditionError(src +
                                       " is not a file: the trainer's {out} must be one "
                                       "file (pack a checkpoint directory, e.g. with tar)");
      }
      // Copied (not read into memory: checkpoints run to gigabytes), checked, then renamed.
      const std::string tmp = dst + ".partial";
      fs::copy_file(src, tmp, fs::copy_options::overwrite_existing, ec);
      if (ec) return UnavailableError("cannot copy " + src + " to " + tmp + ": " + ec.message());
      HILUMI_ASSIGN_OR_RETURN(const std::string sha, Sha256File(tmp));
      if (sha != step["files"][src].get<std::string>()) {
        fs::remove(tmp, ec);
        return DataLossError(src + " changed since it was trained (SHA-256 differs)");
      }
      HILUMI_RETURN_IF_ERROR(CommitFile(tmp, dst));
      files[dst] = sha;
      nlohmann::json m = {
          {"version", VersionId(c_, round_, policy)},
          {"uri", dst},
          {"sha256", sha},
          {"parent_version", round_ == 0 ? "" : VersionId(c_, previous_round_, policy)},
          {"parent_sha256",
           round_ == 0 ? "" : (policy ? previous_.policy.sha256 : previous_.advantage.sha256)}};
      if (policy) {
        m["tau_p_by_task"] = state_->Step("tau_p")["tau_p_by_task"];
        m["tau_p_how"] = state_->Step("tau_p")["how"];
        m["kappa_by_task"] = state_->Step("labels")["kappa_by_task"];
        m["acbc"] = state_->Step("acbc");
        m["plain_bc"] = c_.plain_bc;
      } else {
        m["tau_a_by_task"] = state_->Step("labels")["tau_a_by_task"];
        m["final_loss"] = step.value("final_loss", nlohmann::json());
        m["data"] = state_->Step("data");
      }
      lineage[policy ? "policy" : "advantage"] = std::move(m);
    }
    const std::string path = dir + "/lineage.json";
    HILUMI_RETURN_IF_ERROR(WriteJson(path, lineage));
    files[path] = Sha256Hex(lineage.dump(1) + "\n");
    Say("register: " + VersionId(c_, round_, true) + " and " + VersionId(c_, round_, false) +
        " in " + dir);
    return nlohmann::json{{"files", files}, {"dir", dir}};
  }

  const BridgeConfig& c_;
  const uint32_t round_;
  uint32_t previous_round_ = 0;
  const RunHooks& hooks_;
  std::optional<RoundState> state_;
  std::unique_ptr<RoundData> data_;
  struct Previous {
    RegisteredModel policy, advantage;
    nlohmann::json state_tau_a, state_tau_p;
  };
  Previous previous_;
};

}  // namespace

Result<FileLock> LockWorkDir(const BridgeConfig& config) {
  std::error_code ec;
  fs::create_directories(config.work_dir, ec);
  if (ec) return UnavailableError("cannot create " + config.work_dir + ": " + ec.message());
  auto lock = FileLock::Acquire((fs::path(config.work_dir) / "bridge.lock").string());
  if (!lock.ok() && lock.status().code() == StatusCode::kFailedPrecondition) {
    return FailedPreconditionError("another trainer bridge uses work_dir " + config.work_dir +
                                   " (" + lock.status().message() +
                                   "); stop it, or give this one its own work_dir");
  }
  return lock;
}

std::string VersionId(const BridgeConfig& config, uint32_t round, bool policy) {
  return Prefix(config) + "/r" + std::to_string(round) + (policy ? "/policy" : "/advantage");
}

Result<RoundResult> ReadRegistered(const BridgeConfig& config, uint32_t round) {
  const std::string path = RegistryDir(config, round) + "/lineage.json";
  if (!fs::exists(path)) {
    return NotFoundError("round " + std::to_string(round) + " is not registered (" + path + ")");
  }
  HILUMI_ASSIGN_OR_RETURN(nlohmann::json j, ReadJson(path));
  RoundResult r;
  r.round = round;
  try {
    for (bool policy : {false, true}) {
      const auto& m = j.at(policy ? "policy" : "advantage");
      RegisteredModel& out = policy ? r.policy : r.advantage;
      out.version = m.at("version").get<std::string>();
      out.policy = policy;
      out.round = round;
      out.task = j.at("task").get<std::string>();
      out.uri = m.at("uri").get<std::string>();
      out.sha256 = m.at("sha256").get<std::string>();
      const auto& by_task = m.at(policy ? "tau_p_by_task" : "tau_a_by_task");
      const double v = by_task.value(out.task, 0.0);
      (policy ? out.tau_p : out.tau_a) = v;
    }
  } catch (const nlohmann::json::exception& e) {
    return DataLossError(path + ": " + e.what());
  }
  r.state = j;
  return r;
}

Result<RoundResult> NewestRegistered(const BridgeConfig& config, uint32_t below) {
  const fs::path dir = fs::path(RegistryDir(config, 0)).parent_path();
  std::error_code ec;
  int64_t best = -1;
  for (const auto& entry : fs::directory_iterator(dir, ec)) {
    const std::string name = entry.path().filename().string();
    if (name.size() < 2 || name[0] != 'r' ||
        name.find_first_not_of("0123456789", 1) != std::string::npos || name.size() > 10) {
      continue;
    }
    const int64_t r = std::stoll(name.substr(1));
    if (r < below && r > best && fs::exists(entry.path() / "lineage.json")) best = r;
  }
  if (best < 0) {
    return NotFoundError("no round below " + std::to_string(below) + " is registered in " +
                         dir.string() + " (round 0 is not registered)");
  }
  return ReadRegistered(config, static_cast<uint32_t>(best));
}

Status WithdrawRegistered(const BridgeConfig& config, uint32_t round, const std::string& why) {
  const std::string dir = RegistryDir(config, round);
  HILUMI_RETURN_IF_ERROR(WriteFileAtomically(dir + "/withdrawn.txt", why + "\n"));
  std::error_code ec;
  fs::rename(dir + "/lineage.json", dir + "/lineage.withdrawn.json", ec);
  if (ec) return UnavailableError("cannot withdraw " + dir + ": " + ec.message());
  return Status::Ok();
}

Result<RoundResult> RunRound(const BridgeConfig& config, uint32_t round, const RunHooks& hooks) {
  HILUMI_RETURN_IF_ERROR(ValidateBridgeConfig(config));
  Runner runner(config, round, hooks);
  return runner.Run();
}

}  // namespace hilumi::trainer_bridge
