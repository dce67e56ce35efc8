// `hilumi train-reference advantage|policy`: train the built-in reference models.
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>

#include "command.h"
#include "hilumi/math/advantage.h"
#include "hilumi/models/advantage_model.h"
#include "hilumi/models/calibration.h"
#include "hilumi/models/reference_policy.h"
#include "hilumi/models/training_data.h"
#include "progress.h"

namespace hilumi::cli {
namespace {

struct CommonArgs {
  std::vector<std::string> data;
  std::vector<std::string> history;
  std::string out;
  std::string init;
  uint64_t seed = 1;
  double alpha = math::kDefaultAlpha;
  bool force = false;
  bool json = false;
};

struct Loaded {
  std::vector<models::DatasetData> fresh, history;
  std::vector<const models::EpisodeData*> Pointers(bool history_set) const {
    std::vector<const models::EpisodeData*> out;
    for (const auto& d : history_set ? history : fresh) {
      for (const auto& e : d.episodes) out.push_back(&e);
    }
    return out;
  }
  nlohmann::json Provenance() const {
    nlohmann::json j = {{"data", nlohmann::json::array()}, {"history", nlohmann::json::array()}};
    for (const auto& d : fresh) j["data"].push_back(models::Provenance(d));
    for (const auto& d : history) j["history"].push_back(models::Provenance(d));
    return j;
  }
};

Result<Loaded> LoadAll(const CommonArgs& a, const std::string& what) {
  if (!a.force && std::filesystem::exists(a.out)) {
    return AlreadyExistsError("--out " + a.out + " exists; pass --force to replace it");
  }
  Loaded loaded;
  for (bool hist : {false, true}) {
    for (const std::string& dir : hist ? a.history : a.data) {
      std::optional<Progress> progress;  // created once the manifest's frame count is known
      auto data = models::LoadDataset(dir, [&](size_t done, size_t total) {
        if (!progress) progress.emplace(what + ": features of " + dir, total, "frames");
        progress->Update(done);
      });
      if (!data.ok()) return data.status();
      if (progress) progress->Finish(std::to_string(data->frames()) + " frames");
      (hist ? loaded.history : loaded.fresh).push_back(std::move(*data));
    }
  }
  return loaded;
}

void AddCommon(CLI::App* app, CommonArgs& a) {
  app->add_option("--data", a.data, "new dataset directories (the round's D^A_r or D^P_r, or D_0)")
      ->required();
  app->add_option("--history", a.history, "earlier rounds' dataset directories (U_{j<r})");
  app->add_option("--out,-o", a.out, "model file to write")->required();
  app->add_option("--init", a.init, "previous round's model to continue from");
  app->add_option("--seed", a.seed, "training seed")->capture_default_str();
  app->add_option("--alpha", a.alpha, "Mix weight of the new data")->capture_default_str();
  app->add_flag("--force", a.force, "replace an existing --out file");
  app->add_flag("--json", a.json, "print the summary as JSON");
}

struct AdvantageArgs {
  CommonArgs common;
  models::AdvantageTrainOptions options;
};

std::string CalibrationLines(const models::AdvantageCalibration& c, bool carried) {
  std::string out;
  char line[256];
  for (const models::TaskCalibration& t : c.tasks) {
    std::snprintf(line, sizeof line,
                  "tau_A calibration%s, task '%s': %zu K=%zu pairs of %zu base episodes, "
                  "kappa_0 %.4f, tau_A = kappa_0/2 = %.4f\n",
                  carried ? " (carried from --init)" : "", t.task.c_str(), t.pairs, c.horizon_k,
                  t.episodes, t.kappa, t.tau_a);
    out += line;
  }
  return out;
}

int RunAdvantage(AdvantageArgs& a, bool calibration_flags_given) {
  const std::string what = "train-reference advantage";
  a.options.seed = a.common.seed;
  a.options.alpha = a.common.alpha;
  if (auto st = models::ValidateAdvantageTrainOptions(a.options); !st.ok()) return Fail(what, st);
  std::optional<models::AdvantageModel> init;
  if (!a.common.init.empty()) {
    auto m = models::AdvantageModel::Load(a.common.init);
    if (!m.ok()) return Fail(what, m.status().WithContext("--init"));
    init = std::move(*m);
    const auto& carried = init->calibration();
    if (calibration_flags_given && carried &&
        (carried->horizon_k != a.options.calibration_horizon_k ||
         carried->eta != a.options.calibration_eta)) {
      return Fail(what, InvalidArgumentError(
                            "--horizon-k/--eta set the round-0 calibration; with --init the "
                            "calibration of f_psi0 is carried over (K = " +
                            std::to_string(carried->horizon_k) +
                            ", eta = " + std::to_string(carried->eta) + ")"));
    }
  }
  auto loaded = LoadAll(a.common, what);
  if (!loaded.ok()) return Fail(what, loaded.status());
  Progress progress(what, a.options.steps, "steps");
  auto model =
      models::AdvantageModel::Train(loaded->Pointers(false), loaded->Pointers(true), a.options,
                                    init ? &*init : nullptr, [&](size_t step, double loss) {
                                      char note[48];
                                      std::snprintf(note, sizeof note, "loss %.5f", loss);
                                      progress.Update(step, note);
                                    });
  if (!model.ok()) return Fail(what, model.status());
  progress.Finish();
  nlohmann::json header = loaded->Provenance();
  header["init_sha256"] = init ? init->sha256() : "";
  header["options"] = {{"steps", a.options.steps},
                       {"batch", a.options.batch},
                       {"learning_rate", a.options.learning_rate},
                       {"hidden", a.options.hidden},
                       {"alpha", a.options.alpha},
                       {"seed", a.options.seed}};
  if (auto st = model->Save(a.common.out, header); !st.ok()) return Fail(what, st);
  const models::AdvantageCalibration& calibration = *model->calibration();
  nlohmann::json summary = {{"out", a.common.out},
                            {"sha256", model->sha256()},
                            {"final_loss", model->final_loss()},
                            {"mean_base_length", model->mean_base_length()},
                            {"calibration", calibration.ToJson()},
                            {"calibration_carried_from_init", init.has_value()}};
  if (a.common.json) {
    std::cout << summary.dump(2) << "\n";
  } else {
    std::printf("wrote advantage model %s (sha256 %.12s), final loss %.5f, Lbar_0 %.1f\n",
                a.common.out.c_str(), model->sha256().c_str(), model->final_loss(),
                model->mean_base_length());
    std::printf("%s", CalibrationLines(calibration, init.has_value()).c_str());
  }
  return kExitOk;
}

struct PolicyArgs {
  CommonArgs common;
  models::PolicyTrainOptions options;
  std::string advantage;
};

int RunPolicy(PolicyArgs& a) {
  a.options.seed = a.common.seed;
  a.options.alpha = a.common.alpha;
  if (a.options.plain_bc == !a.advantage.empty()) {
    return Fail("train-reference policy",
                InvalidArgumentError("give exactly one of --advantage MODEL (ACBC) or --plain-bc"));
  }
  std::optional<models::AdvantageModel> labeler;
  if (!a.advantage.empty()) {
    auto m = models::AdvantageModel::Load(a.advantage);
    if (!m.ok()) return Fail("train-reference policy", m.status().WithContext("--advantage"));
    labeler = std::move(*m);
  }
  std::optional<models::ReferencePolicy> init;
  if (!a.common.init.empty()) {
    auto m = models::ReferencePolicy::Load(a.common.init);
    if (!m.ok()) return Fail("train-reference policy", m.status().WithContext("--init"));
    init = std::move(*m);
  }
  auto loaded = LoadAll(a.common, "train-reference policy");
  if (!loaded.ok()) return Fail("train-reference policy", loaded.status());
  auto policy = models::ReferencePolicy::Train(loaded->Pointers(false), loaded->Pointers(true),
                                               labeler ? &*labeler : nullptr, a.options,
                                               init ? &*init : nullptr);
  if (!policy.ok()) return Fail("train-reference policy", policy.status());
  nlohmann::json header = loaded->Provenance();
  header["init_sha256"] = init ? init->sha256() : "";
  header["advantage_sha256"] = labeler ? labeler->sha256() : "";
  header["options"] = {
      {"chunk_length", a.options.chunk_length},
      {"horizon_k", a.options.horizon_k},
      {"eta", a.options.eta},
      {"alpha", a.options.alpha},
      {"plain_bc", a.options.plain_bc},
      {"neighbours", a.options.neighbours},
      {"other_label_weight", a.options.other_label_weight},
      {"local_neighbours", a.options.local_neighbours},
      {"local_ridge", a.options.local_ridge},
      {"block_weights",
       {a.options.colour_weight, a.options.thumbnail_weight, a.options.proprio_weight}},
      {"seed", a.options.seed}};
  if (auto st = policy->Save(a.common.out, header); !st.ok()) {
    return Fail("train-reference policy", st);
  }
  const auto& s = policy->label_stats();
  nlohmann::json summary = {{"out", a.common.out},
                            {"sha256", policy->sha256()},
                            {"index_size", policy->index_size()},
                            {"kappa_by_task", s.kappa_by_task},
                            {"positives", s.positives},
                            {"negatives", s.negatives},
                            {"segment_samples", s.segment_samples},
                            {"incomplete_chunks", s.incomplete_chunks}};
  if (a.common.json) {
    std::cout << summary.dump(2) << "\n";
  } else {
    std::printf(
        "wrote policy %s (sha256 %.12s): %zu samples indexed; base labels: %zu positive, "
        "%zu negative; %zu policy-segment samples; %zu frames without a whole chunk after "
        "them left out\n",
        a.common.out.c_str(), policy->sha256().c_str(), policy->index_size(), s.positives,
        s.negatives, s.segment_samples, s.incomplete_chunks);
    for (const auto& [task, kappa] : s.kappa_by_task) {
      std::printf("kappa_r of task '%s': %.4f\n", task.c_str(), kappa);
    }
  }
  return kExitOk;
}

}  // namespace

void AddTrainCommands(CLI::App& root, Commands& out) {
  auto* train = root.add_subcommand("train-reference",
                                    "train the built-in CPU reference models (advantage, policy)");
  train->require_subcommand(1);

  auto adv = std::make_shared<AdvantageArgs>();
  auto* a = train->add_subcommand(
      "advantage",
      "train f_psi(o_u, o_v, c) with the MSE loss on pairs u != v of the same episode, target\n"
      "z_v - z_u (base: t/(L-1); advantage segments: t/(L-1) * L/Lbar_0), episodes drawn by\n"
      "Mix(new, history). A model trained without --init is f_psi0: it is calibrated per task\n"
      "on the K-apart pairs of the base episodes it was trained on (kappa_0 = top-eta cutoff,\n"
      "tau_A = kappa_0/2); a model trained with --init carries that model's calibration.\n"
      "Both print it and store it in the model file.");
  AddCommon(a, adv->common);
  a->add_option("--steps", adv->options.steps, "Adam steps")->capture_default_str();
  a->add_option("--batch", adv->options.batch, "pairs per step")->capture_default_str();
  a->add_option("--lr", adv->options.learning_rate, "peak learning rate (cosine decay)")
      ->capture_default_str();
  a->add_option("--hidden", adv->options.hidden, "hidden units per layer (new models only)")
      ->capture_default_str();
  auto* k_option = a->add_option("--horizon-k", adv->options.calibration_horizon_k,
                                 "K of the calibration pairs (round 0; carried with --init)")
                       ->capture_default_str();
  auto* eta_option = a->add_option("--eta", adv->options.calibration_eta,
                                   "top fraction for kappa_0 (round 0; carried with --init)")
                         ->capture_default_str();
  out.push_back({a, [adv, k_option, eta_option] {
                   return RunAdvantage(*adv, k_option->count() > 0 || eta_option->count() > 0);
                 }});

  auto pol = std::make_shared<PolicyArgs>();
  auto* p = train->add_subcommand(
      "policy",
      "index the kNN reference policy on Mix(new, history) with ACBC labels: base samples are\n"
      "positive iff f(o_t, o_{t+K}, c) >= kappa_r (top eta of the same task's base scores),\n"
      "policy segments always positive.\n"
      "--plain-bc labels everything positive (the SFT baseline).");
  AddCommon(p, pol->common);
  p->add_option("--advantage", pol->advantage, "advantage model that labels base samples");
  p->add_flag("--plain-bc", pol->options.plain_bc, "no advantage labels (SFT baseline)");
  p->add_option("--chunk-length", pol->options.chunk_length, "T")->capture_default_str();
  p->add_option("--horizon-k", pol->options.horizon_k, "K")->capture_default_str();
  p->add_option("--eta", pol->options.eta, "top fraction labelled positive")->capture_default_str();
  p->add_option("--neighbours", pol->options.neighbours, "k nearest samples")
      ->capture_default_str();
  p->add_option("--local-neighbours", pol->options.local_neighbours,
                "L nearest samples whose ridge fit of chunk on features moves each drawn chunk "
                "to the query (0 = chunks as recorded, else 2..1024)")
      ->capture_default_str();
  p->add_option("--local-ridge", pol->options.local_ridge,
                "ridge of that fit, times the weighted spread of the L samples' features")
      ->capture_default_str();
  p->add_option("--other-label-weight", pol->options.other_label_weight,
                "kernel weight of neighbours with the other ACBC label (0 = hard conditioning)")
      ->capture_default_str();
  p->add_option("--colour-weight", pol->options.colour_weight,
                "distance weight of the colour-moment features")
      ->capture_default_str();
  p->add_option("--thumbnail-weight", pol->options.thumbnail_weight,
                "distance weight of the grey thumbnails")
      ->capture_default_str();
  p->add_option("--proprio-weight", pol->options.proprio_weight,
                "distance weight of pose + gripper")
      ->capture_default_str();
  p->add_option("--max-index", pol->options.max_index, "samples drawn when mixing history")
      ->capture_default_str();
  out.push_back({p, [pol] { return RunPolicy(*pol); }});
}

}  // namespace hilumi::cli
