// Rounds run by the trainer bridge: round 0 bootstrap, a collected round, resume after a
// crash, an external (command) trainer, and the configuration's refusals.
#include "hilumi/trainer_bridge/round_runner.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <string>
#include <string_view>

#include "hilumi/base/file_util.h"
#include "hilumi/base/json.h"
#include "hilumi/base/sha256.h"
#include "hilumi/dataset/hdf5_episode.h"
#include "hilumi/dataset/manifest.h"
#include "hilumi/models/advantage_model.h"
#include "hilumi/models/reference_policy.h"
#include "hilumi/sim/episodes.h"
#include "hilumi/sim/world.h"
#include "hilumi/testing/temp_dir.h"
#include "hilumi/trainer_bridge/config.h"

namespace hilumi::trainer_bridge {
namespace {

namespace fs = std::filesystem;

void WriteBase(const std::string& dir, size_t count, uint64_t seed) {
  fs::create_directories(dir);
  sim::DemoOptions o;
  for (size_t i = 0; i < count; ++i) {
    char id[32];
    std::snprintf(id, sizeof id, "%06zu", i);
    auto e = sim::RecordDemonstration(sim::EpisodeSeed(seed, i, sim::SeedSalt::kDemos), o, id);
    ASSERT_TRUE(e.ok()) << e.status().ToString();
    ASSERT_TRUE(dataset::WriteEpisodeFile(dir + "/" + dataset::EpisodeFileName(id), *e).ok());
  }
  ASSERT_TRUE(dataset::IndexDataset(dir, fs::path(dir).filename().string()).ok());
}

void WriteSegments(const std::string& dir, dataset::EpisodeStream stream, int64_t round,
                   size_t count) {
  fs::create_directories(dir);
  sim::DemoOptions o;
  o.situations.perturbed_start = true;
  for (size_t i = 0; i < count; ++i) {
    sim::SegmentSpec spec;
    spec.stream = stream;
    spec.round = round;
    spec.start_frame = 10 + static_cast<int64_t>(i) * 7;
    spec.trigger = {"manual", NAN, NAN, spec.start_frame};
    char id[48];
    std::snprintf(id, sizeof id, "r%lld-%s-%03zu", static_cast<long long>(round),
                  std::string(dataset::EpisodeStreamName(stream)).c_str(), i);
    auto e = sim::RecordSegment(sim::EpisodeSeed(round * 100 + 5, i, sim::SeedSalt::kDemos), o,
                                spec, id);
    ASSERT_TRUE(e.ok()) << e.status().ToString();
    ASSERT_TRUE(dataset::WriteEpisodeFile(dir + "/" + dataset::EpisodeFileName(id), *e).ok());
  }
}

// What the coordinator leaves when round 1 is ready (docs/coordinator.md): round.json and
// each stream's cumulative union with its manifest.
void WriteRound(const std::string& data, uint32_t round) {
  const std::string base = data + "/rounds/" + std::to_string(round);
  for (auto [s, name] : {std::pair{dataset::EpisodeStream::kAdvantage, "advantage"},
                         std::pair{dataset::EpisodeStream::kPolicy, "policy"}}) {
    const std::string dir = base + "/union/" + name;
    for (uint32_t r = 1; r <= round; ++r) WriteSegments(dir, s, r, 3);
    ASSERT_TRUE(dataset::IndexDataset(dir, "union").ok());
  }
  nlohmann::json j = {
      {"schema", "hilumi.round"},
      {"schema_version", 1},
      {"round", round},
      {"task", sim::kTaskPrompt},
      {"union",
       {{"advantage", {{"dir", "rounds/" + std::to_string(round) + "/union/advantage"}}},
        {"policy", {{"dir", "rounds/" + std::to_string(round) + "/union/policy"}}}}}};
  ASSERT_TRUE(WriteFileAtomically(base + "/round.json", j.dump(2)).ok());
}

class RoundRunnerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = hilumi::testing::FreshTempDir("bridge-rounds");
    WriteBase(dir_ + "/D0", 6, 1);
    WriteBase(dir_ + "/heldout", 2, 9);
    WriteRound(dir_ + "/data", 1);
    c_.task = sim::kTaskPrompt;
    c_.base_data = dir_ + "/D0";
    c_.heldout_data = dir_ + "/heldout";
    c_.coordinator_data = dir_ + "/data";
    c_.work_dir = dir_ + "/work";
    c_.registry = dir_ + "/models";
    c_.version_prefix = "stack";
    c_.advantage.steps = 200;
  }
  std::string dir_;
  BridgeConfig c_;
};

TEST_F(RoundRunnerTest, RoundZeroCalibratesPerTaskAndRoundOneContinuesFromIt) {
  auto r0 = RunRound(c_, 0, {});
  ASSERT_TRUE(r0.ok()) << r0.status().ToString();
  EXPECT_EQ(r0->steps_run, RoundSteps());
  EXPECT_EQ(r0->policy.version, "stack/r0/policy");
  EXPECT_EQ(r0->advantage.version, "stack/r0/advantage");
  // Registered files hash as announced, and tau_A = kappa_0 / 2 of the model's calibration.
  EXPECT_EQ(*Sha256File(r0->policy.uri), r0->policy.sha256);
  EXPECT_EQ(*Sha256File(r0->advantage.uri), r0->advantage.sha256);
  auto f0 = models::AdvantageModel::Load(r0->advantage.uri);
  ASSERT_TRUE(f0.ok());
  const auto* cal = f0->calibration()->Find(sim::kTaskPrompt);
  ASSERT_NE(cal, nullptr);
  EXPECT_DOUBLE_EQ(r0->advantage.tau_a, cal->kappa / 2);
  EXPECT_GT(r0->policy.tau_p, 0.0);                              // from the held-out base data
  EXPECT_EQ(r0->state["steps"]["data"]["policy_frames"][1], 0);  // round 0: no history

  auto r1 = RunRound(c_, 1, {});
  ASSERT_TRUE(r1.ok()) << r1.status().ToString();
  auto lineage = ReadRegistered(c_, 1);
  ASSERT_TRUE(lineage.ok());
  EXPECT_EQ(lineage->state["policy"]["parent_version"], "stack/r0/policy");
  EXPECT_EQ(lineage->state["advantage"]["parent_sha256"], r0->advantage.sha256);
  EXPECT_DOUBLE_EQ(r1->advantage.tau_a, r0->advantage.tau_a);  // carried from f_psi0
  EXPECT_DOUBLE_EQ(r1->policy.tau_p, r0->policy.tau_p);
  // The round's data: 3 new segments per stream, D_0 as history.
  const auto& data = r1->state["steps"]["data"];
  EXPECT_GT(data["advantage_frames"][0].get<size_t>(), 0u);
  EXPECT_EQ(data["policy_frames"][1], r0->state["steps"]["data"]["policy_frames"][0]);
  // The ACBC export lists D^P_1 (positive) and D_0 (labelled) with per-frame prompts.
  auto acbc = ReadFileBytes(c_.work_dir + "/rounds/1/acbc/acbc.json", 1 << 26);
  ASSERT_TRUE(acbc.ok());
  auto j = ParseJson(*acbc, "acbc.json");
  ASSERT_TRUE(j.ok());
  EXPECT_EQ((*j)["episodes"].size(), 3u + 6u);
  size_t negatives = 0;
  for (const auto& e : (*j)["episodes"]) {
    EXPECT_TRUE(fs::exists(c_.work_dir + "/rounds/1/acbc/" + e["file"].get<std::string>()));
    for (const auto& run : e["prompts"]) {
      const std::string p = run["prompt"];
      if (e["stream"] == "policy") {
        EXPECT_EQ(p, math::TagPrompt(sim::kTaskPrompt, true));
      }
      negatives += p == math::TagPrompt(sim::kTaskPrompt, false);
    }
  }
  EXPECT_GT(negatives, 0u);  // some base frames fall below kappa_1
  // The registered policy's index was labelled with the labels step's kappa_1.
  auto pol = models::ReferencePolicy::Load(r1->policy.uri);
  ASSERT_TRUE(pol.ok());
  EXPECT_EQ(pol->label_stats().kappa_by_task.at(sim::kTaskPrompt),
            r1->state["steps"]["labels"]["kappa_by_task"][sim::kTaskPrompt].get<double>());
}

TEST_F(RoundRunnerTest, ARunStoppedAfterAStepResumesWithoutRedoingFinishedSteps) {
  ASSERT_TRUE(RunRound(c_, 0, {}).ok());
  RunHooks crash;
  crash.after_step = [](const std::string& step) {
    return step == "labels" ? UnavailableError("stand-in crash after labels") : Status::Ok();
  };
  auto stopped = RunRound(c_, 1, crash);
  ASSERT_FALSE(stopped.ok());
  const std::string adv = c_.work_dir + "/rounds/1/advantage.hlm";
  const auto written = fs::last_write_time(adv);
  const std::string sha = *Sha256File(adv);
  auto resumed = RunRound(c_, 1, {});
  ASSERT_TRUE(resumed.ok()) << resumed.status().ToString();
  EXPECT_EQ(resumed->steps_skipped, (std::vector<std::string>{"data", "advantage", "labels"}));
  EXPECT_EQ(resumed->steps_run, (std::vector<std::string>{"acbc", "policy", "tau_p", "register"}));
  EXPECT_EQ(fs::last_write_time(adv), written);  // psi_1 was not trained again
  EXPECT_EQ(*Sha256File(adv), sha);
  // A finished round is not run again; a step whose file changed is, with all after it.
  auto again = RunRound(c_, 1, {});
  ASSERT_TRUE(again.ok());
  EXPECT_TRUE(again->steps_run.empty());
  std::ofstream(c_.work_dir + "/rounds/1/labels.json", std::ios::app) << " ";
  auto redone = RunRound(c_, 1, {});
  ASSERT_TRUE(redone.ok()) << redone.status().ToString();
  EXPECT_EQ(redone->steps_run,
            (std::vector<std::string>{"labels", "acbc", "policy", "tau_p", "register"}));
  // Changed inputs start the round over: here a training setting of the configuration.
  c_.eta = 0.5;
  auto changed = RunRound(c_, 1, {});
  ASSERT_TRUE(changed.ok()) << changed.status().ToString();
  EXPECT_EQ(changed->steps_run, RoundSteps());
  EXPECT_TRUE(changed->steps_skipped.empty());
  // A cancel stops the run before its next step.
  std::atomic<bool> cancel{true};
  RunHooks stop;
  stop.cancel = &cancel;
  c_.eta = 0.4;
  auto cancelled = RunRound(c_, 1, stop);
  ASSERT_FALSE(cancelled.ok());
  EXPECT_NE(cancelled.status().message().find("stopped before step data"), std::string::npos);
}

TEST_F(RoundRunnerTest, RoundOneNeedsRoundZeroRegistered) {
  auto r = RunRound(c_, 1, {});
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kNotFound);
  EXPECT_NE(r.status().message().find("newest registered round"), std::string::npos);
}

// An external trainer: python stands in for openpi's scripts. The advantage command writes
// a model file and the base scores (here the frame index, so kappa is known); the policy
// command checks it was handed the ACBC manifest and the SPEC hyperparameters.
TEST_F(RoundRunnerTest, ACommandTrainerGetsItsInputsAndItsScoresSetTheLabels) {
  c_.kind = TrainerKind::kCommand;
  c_.positive_tag = "<adv=1>";
  c_.negative_tag = "<adv=0>";
  c_.heldout_data.clear();
  c_.fixed_tau_p = 0.2;
  const std::string script = dir_ + "/trainer.py";
  std::ofstream(script) << R"PY(
import json, sys
kind, manifest, out = sys.argv[1], sys.argv[2], sys.argv[3]
m = json.load(open(manifest))
if kind == "advantage":
    K = int(sys.argv[5])
    eps = []
    for s in ("new", "history"):
        for e in m[s]["episodes"]:
            if e["stream"] == "base":
                eps.append({"file": e["file"], "scores": [float(t) for t in range(e["frames"] - K)]})
    json.dump({"episodes": eps}, open(sys.argv[4], "w"))
    open(out, "w").write("advantage model of round %d" % m["round"])
else:
    assert m["schema"] == "hilumi.acbc" and m["positive_tag"] == "<adv=1>", m["positive_tag"]
    assert sys.argv[4:] == ["1e-05", "5000", "128", "500", "1e-10"], sys.argv[4:]
    open(out, "w").write("policy model")
)PY";
  c_.command.advantage = "/usr/bin/python3 " + script +
                         " advantage {advantage_manifest} {out} {scores_out} {horizon_k}";
  c_.command.policy = "/usr/bin/python3 " + script +
                      " policy {acbc_manifest} {out} {lr} {steps} {batch} {warmup_steps} "
                      "{weight_decay}";
  auto r0 = RunRound(c_, 0, {});
  ASSERT_TRUE(r0.ok()) << r0.status().ToString();
  // Scores 0..L-K-1 per episode: kappa_0 is the top-30 % cutoff of the pooled indices,
  // computed here from the episode lengths (k = ceil(0.3 n), the k-th largest).
  std::vector<double> pooled;
  auto d0 = dataset::ReadManifest(dir_ + "/D0");
  ASSERT_TRUE(d0.ok());
  for (const auto& e : d0->episodes) {
    for (size_t t = 0; t + c_.horizon_k < e.frames; ++t) pooled.push_back(static_cast<double>(t));
  }
  std::sort(pooled.rbegin(), pooled.rend());
  const size_t k = static_cast<size_t>(std::ceil(0.3 * static_cast<double>(pooled.size()) - 1e-9));
  const double kappa = r0->state["steps"]["labels"]["kappa_by_task"][sim::kTaskPrompt];
  EXPECT_DOUBLE_EQ(kappa, pooled[k - 1]);
  EXPECT_DOUBLE_EQ(r0->advantage.tau_a, kappa / 2);
  EXPECT_DOUBLE_EQ(r0->policy.tau_p, 0.2);
  EXPECT_EQ(*ReadFileBytes(r0->advantage.uri, 100), "advantage model of round 0");
  auto acbc = ReadFileBytes(c_.work_dir + "/rounds/0/acbc/acbc.json", 1 << 26);
  ASSERT_TRUE(acbc.ok());
  EXPECT_NE(acbc->find(std::string(sim::kTaskPrompt) + " <adv=0>"), std::string::npos);
  EXPECT_TRUE(fs::exists(c_.work_dir + "/rounds/0/policy.log"));

  // A trainer that fails: the round stops with its log named, nothing is registered.
  c_.command.policy = "echo 'policy trainer: out of memory' >&2; exit 1";
  auto r1 = RunRound(c_, 1, {});
  ASSERT_FALSE(r1.ok());
  EXPECT_NE(r1.status().message().find("out of memory"), std::string::npos);
  EXPECT_EQ(ReadRegistered(c_, 1).status().code(), StatusCode::kNotFound);
}

TEST(BridgeWorkDir, IsLockedByOneBridgeAtATime) {
  // Only the work_dir matters to the lock: no D_0 or round data is written for it.
  const std::string dir = hilumi::testing::FreshTempDir("bridge-lock");
  BridgeConfig c;
  c.work_dir = dir + "/work";
  auto first = LockWorkDir(c);
  ASSERT_TRUE(first.ok()) << first.status().ToString();
  EXPECT_TRUE(fs::exists(c.work_dir + "/bridge.lock"));
  auto second = LockWorkDir(c);
  ASSERT_FALSE(second.ok());
  EXPECT_EQ(second.status().code(), StatusCode::kFailedPrecondition);
  EXPECT_NE(second.status().message().find(c.work_dir), std::string::npos);
  EXPECT_NE(second.status().message().find(std::to_string(::getpid())), std::string::npos);
  // Another work_dir is not affected, and the lock is free again once its holder lets go.
  BridgeConfig other = c;
  other.work_dir = dir + "/work-2";
  EXPECT_TRUE(LockWorkDir(other).ok());
  first = InvalidArgumentError("released");
  EXPECT_TRUE(LockWorkDir(c).ok());
}

TEST(BridgeConfig, TheDeployExampleLoadsWithWhatItSays) {
  // deploy/bridge.example.yaml as shipped, but with its token file redirected to a temp file.
  const std::string dir = hilumi::testing::FreshTempDir("bridge-example");
  auto text =
      ReadFileBytes(std::string(HILUMI_SOURCE_DIR) + "/deploy/bridge.example.yaml", 1u << 20);
  ASSERT_TRUE(text.ok()) << text.status().ToString();
  const std::string token_path = "/etc/hilumi/admin-token";
  const size_t at = text->find(token_path);
  ASSERT_NE(at, std::string::npos);
  text->replace(at, token_path.size(), dir + "/token");
  std::ofstream(dir + "/token") << "an-admin-token-of-the-lab\n";
  std::ofstream(dir + "/bridge.yaml") << *text;
  auto c = LoadBridgeConfig(dir + "/bridge.yaml");
  ASSERT_TRUE(c.ok()) << c.status().ToString();
  EXPECT_EQ(c->task, sim::kTaskPrompt);
  EXPECT_EQ(c->id, "trainer-bridge");
  EXPECT_EQ(c->coordinator_id, "coordinator");
  EXPECT_EQ(c->coordinator_data, "/srv/hilumi/data");
  EXPECT_EQ(c->base_data, "/srv/hilumi/D0");
  EXPECT_EQ(c->heldout_data, "/srv/hilumi/D0_heldout");
  EXPECT_EQ(c->work_dir, "/srv/hilumi/bridge");
  EXPECT_EQ(c->registry, "/srv/hilumi/models");
  EXPECT_EQ(c->version_prefix, "stack");
  EXPECT_EQ(c->backend, "reference");
  EXPECT_EQ(c->admin_token, "an-admin-token-of-the-lab");
  EXPECT_EQ(c->kind, TrainerKind::kReference);
  EXPECT_DOUBLE_EQ(c->alpha, 0.5);
  EXPECT_DOUBLE_EQ(c->eta, 0.3);
  EXPECT_EQ(c->horizon_k, 50u);
  EXPECT_EQ(c->advantage.steps, 3000u);
  EXPECT_EQ(c->advantage.batch, 64u);
  EXPECT_DOUBLE_EQ(c->advantage.learning_rate, 0.001);
  EXPECT_EQ(c->seed, 1u);
  EXPECT_DOUBLE_EQ(c->tau_p_quantile, 0.99);
}

TEST(BridgeConfig, ReadsRelativePathsAndRefusesWhatCannotWork) {
  const std::string dir = hilumi::testing::FreshTempDir("bridge-config");
  auto write = [&](const std::string& text) {
    std::ofstream(dir + "/bridge.yaml") << text;
    return LoadBridgeConfig(dir + "/bridge.yaml");
  };
  std::ofstream(dir + "/token") << "a-long-admin-token\n";
  auto ok = write(
      "bridge: {task: stack, base_data: D0, work_dir: w, registry: m, admin_token_file: token}\n");
  ASSERT_TRUE(ok.ok()) << ok.status().ToString();
  EXPECT_EQ(ok->base_data, dir + "/D0");
  EXPECT_EQ(ok->admin_token, "a-long-admin-token");
  std::ofstream(dir + "/short-token") << "1234567\n";
  auto short_token = write(
      "bridge: {task: stack, base_data: D0, work_dir: w, registry: m, admin_token_file: "
      "short-token}\n");
  ASSERT_FALSE(short_token.ok());
  EXPECT_NE(short_token.status().message().find("fewer than 8 characters"), std::string::npos);
  auto typo =
      write("bridge: {task: stack, base_data: D0, work_dir: w, registry: m, regsitry: x}\n");
  ASSERT_FALSE(typo.ok());
  EXPECT_NE(typo.status().message().find("regsitry"), std::string::npos);
  auto tags = write(
      "bridge: {task: stack, base_data: D0, work_dir: w, registry: m, tags: {positive: '+'}}\n");
  ASSERT_FALSE(tags.ok());
  EXPECT_NE(tags.status().message().find("reference trainer"), std::string::npos);
  EXPECT_FALSE(write("bridge: {task: stack, base_data: D0, work_dir: w, registry: m}\n"
                     "trainer: {kind: command, command: {advantage: x}}\n")
                   .ok());
  // The policy's local correction: on by default, its two settings read, values out of range
  // refused.
  EXPECT_EQ(ok->policy.local_neighbours, 128u);
  EXPECT_DOUBLE_EQ(ok->policy.local_ridge, 0.1);
  auto local = write(
      "bridge: {task: stack, base_data: D0, work_dir: w, registry: m, admin_token_file: token}\n"
      "trainer: {reference: {local_neighbours: 0, local_ridge: 0.5}}\n");
  ASSERT_TRUE(local.ok()) << local.status().ToString();
  EXPECT_EQ(local->policy.local_neighbours, 0u);
  EXPECT_DOUBLE_EQ(local->policy.local_ridge, 0.5);
  // Each refusal names the key (.inf is refused by the YAML reader, the rest by the check).
  for (const char* bad : {"local_ridge: 0", "local_ridge: -1", "local_ridge: .inf",
                          "local_neighbours: 1", "local_neighbours: 5000"}) {
    auto refused = write(
        "bridge: {task: stack, base_data: D0, work_dir: w, registry: m, admin_token_file: "
        "token}\n"
        "trainer: {reference: {" +
        std::string(bad) + "}}\n");
    ASSERT_FALSE(refused.ok()) << bad;
    const std::string key(bad, std::string_view(bad).find(':'));
    const std::string other = key == "local_ridge" ? "local_neighbours" : "local_ridge";
    EXPECT_NE(refused.status().message().find("trainer.reference." + key), std::string::npos)
        << refused.status().message();
    EXPECT_EQ(refused.status().message().find(other), std::string::npos)
        << refused.status().message();
  }
  EXPECT_FALSE(write("bridge: {base_data: D0, work_dir: w, registry: m}\n").ok());
  EXPECT_FALSE(write("bridge: {task: s, base_data: D0, work_dir: w, registry: m}\n"
                     "training: {alpha: 2}\n")
                   .ok());
}

}  // namespace
}  // namespace hilumi::trainer_bridge
