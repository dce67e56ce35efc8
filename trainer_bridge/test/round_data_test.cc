// Mix manifests, progress targets, ACBC labels and prompts of the trainer bridge.
#include "hilumi/trainer_bridge/round_data.h"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>

#include "hilumi/math/advantage.h"
#include "hilumi/math/mix.h"
#include "hilumi/models/calibration.h"
#include "hilumi/testing/temp_dir.h"

namespace hilumi::trainer_bridge {
namespace {

using models::EpisodeData;

EpisodeData Episode(const std::string& file, size_t frames, dataset::EpisodeStream stream,
                    const std::string& task = "stack", int64_t round = 0) {
  EpisodeData e;
  e.file = file;
  e.meta.episode_id = std::filesystem::path(file).stem().string();
  e.meta.task = task;
  e.meta.stream = stream;
  e.meta.round = round;
  e.qpos.resize(frames);
  e.action.resize(frames);
  return e;
}

TEST(MixManifest, ProbabilitiesFollowAlphaAndFrameCountsAndTargetsFollowTheFormulas) {
  const EpisodeData b1 = Episode("/d/b1.hdf5", 100, dataset::EpisodeStream::kBase);
  const EpisodeData b2 = Episode("/d/b2.hdf5", 140, dataset::EpisodeStream::kBase);
  const EpisodeData s1 = Episode("/d/s1.hdf5", 30, dataset::EpisodeStream::kAdvantage, "stack", 1);
  const EpisodeData s2 = Episode("/d/s2.hdf5", 10, dataset::EpisodeStream::kAdvantage, "stack", 1);
  auto m = MixManifest({&s1, &s2}, {&b1, &b2}, 0.5, 120.0);
  ASSERT_TRUE(m.ok()) << m.status().ToString();
  const auto& fresh = (*m)["new"]["episodes"];
  const auto& hist = (*m)["history"]["episodes"];
  EXPECT_DOUBLE_EQ(fresh[0]["probability"].get<double>(), 0.5 * 30 / 40);
  EXPECT_DOUBLE_EQ(fresh[1]["probability"].get<double>(), 0.5 * 10 / 40);
  EXPECT_DOUBLE_EQ(hist[0]["probability"].get<double>(), 0.5 * 100 / 240);
  EXPECT_DOUBLE_EQ(hist[1]["probability"].get<double>(), 0.5 * 140 / 240);
  // Base: z_t = t/(L-1); segment: z_t = t/(L-1) * L/Lbar_0.
  const auto zb = hist[0]["progress"].get<std::vector<double>>();
  ASSERT_EQ(zb.size(), 100u);
  EXPECT_DOUBLE_EQ(zb[0], 0.0);
  EXPECT_DOUBLE_EQ(zb[99], 1.0);
  EXPECT_DOUBLE_EQ(zb[33], 33.0 / 99.0);
  const auto zs = fresh[0]["progress"].get<std::vector<double>>();
  ASSERT_EQ(zs.size(), 30u);
  EXPECT_NEAR(zs[29], 30.0 / 120.0, 1e-12);
  EXPECT_NEAR(zs[10], 10.0 / 29.0 * 30.0 / 120.0, 1e-12);
}

TEST(MixManifest, WithoutHistoryEveryDrawIsNewAndAnEmptyNewSetIsRefused) {
  const EpisodeData b1 = Episode("/d/b1.hdf5", 50, dataset::EpisodeStream::kBase);
  auto m = MixManifest({&b1}, {}, 0.5, 0.0);
  ASSERT_TRUE(m.ok());
  EXPECT_DOUBLE_EQ((*m)["alpha"].get<double>(), 1.0);
  EXPECT_DOUBLE_EQ((*m)["new"]["episodes"][0]["probability"].get<double>(), 1.0);
  EXPECT_FALSE((*m)["new"]["episodes"][0].contains("progress"));  // policy manifest
  EXPECT_FALSE(MixManifest({}, {&b1}, 0.5, 0.0).ok());
  EXPECT_FALSE(MixManifest({&b1}, {}, 1.5, 0.0).ok());
}

// The manifest's probabilities are what the reference trainers draw: math::MixSampler picks
// the set (alpha) and a frame uniformly inside it (AdvantageModel::Train, ReferencePolicy's
// index). 200,000 such draws, mapped to their episodes, against the manifest: a chi-square
// test (6 episodes, 5 degrees of freedom) and the share of new draws within 5 standard
// deviations of alpha.
TEST(MixManifest, TheReferenceTrainersDrawsMatchTheManifestStatistically) {
  std::vector<EpisodeData> eps;
  eps.push_back(Episode("/d/n1.hdf5", 20, dataset::EpisodeStream::kPolicy, "stack", 2));
  eps.push_back(Episode("/d/n2.hdf5", 60, dataset::EpisodeStream::kPolicy, "stack", 2));
  eps.push_back(Episode("/d/h1.hdf5", 120, dataset::EpisodeStream::kBase));
  eps.push_back(Episode("/d/h2.hdf5", 130, dataset::EpisodeStream::kBase));
  eps.push_back(Episode("/d/h3.hdf5", 40, dataset::EpisodeStream::kPolicy, "stack", 1));
  eps.push_back(Episode("/d/h4.hdf5", 10, dataset::EpisodeStream::kPolicy, "stack", 1));
  const double alpha = 0.3;
  auto m = MixManifest({&eps[0], &eps[1]}, {&eps[2], &eps[3], &eps[4], &eps[5]}, alpha, 0.0);
  ASSERT_TRUE(m.ok());
  std::vector<double> p;
  for (const char* set : {"new", "history"}) {
    for (const auto& e : (*m)[set]["episodes"]) p.push_back(e["probability"].get<double>());
  }
  ASSERT_EQ(p.size(), 6u);
  auto mix = math::MixSampler::Create(80, 300, alpha, 7);  // frames of the new / old set
  ASSERT_TRUE(mix.ok());
  const std::vector<size_t> new_len = {20, 60}, old_len = {120, 130, 40, 10};
  auto episode_of = [](const std::vector<size_t>& lengths, size_t frame) {
    size_t i = 0;
    while (frame >= lengths[i]) frame -= lengths[i++];
    return i;
  };
  const size_t n = 200000;
  std::vector<double> count(6, 0.0);
  for (size_t i = 0; i < n; ++i) {
    const math::MixDraw d = mix->Draw();
    count[d.source == math::MixSource::kNew ? episode_of(new_len, d.index)
                                            : 2 + episode_of(old_len, d.index)] += 1;
  }
  double chi2 = 0;
  for (size_t i = 0; i < 6; ++i) {
    const double e = p[i] * n;
    chi2 += (count[i] - e) * (count[i] - e) / e;
  }
  EXPECT_LT(chi2, 20.5) << "chi-square " << chi2 << " with 5 dof (p < 0.001 above 20.5)";
  const double fresh = (count[0] + count[1]) / n;
  EXPECT_NEAR(fresh, alpha, 5 * std::sqrt(alpha * (1 - alpha) / n));
}

TEST(LabelBaseByTask, EachTaskGetsItsOwnKappaAndUnscoredFramesInheritTheLastLabel) {
  const size_t k = 3;
  const EpisodeData a1 = Episode("/d/a1.hdf5", 8, dataset::EpisodeStream::kBase, "a");
  const EpisodeData a2 = Episode("/d/a2.hdf5", 8, dataset::EpisodeStream::kBase, "a");
  const EpisodeData b1 = Episode("/d/b1.hdf5", 6, dataset::EpisodeStream::kBase, "b");
  // Task a scores 0..9 (10 scores), task b 100..102: one pooled cutoff would label all of b
  // positive and only the top of a.
  std::map<std::string, std::vector<double>> scores = {{"/d/a1.hdf5", {0, 1, 2, 3, 4}},
                                                       {"/d/a2.hdf5", {5, 6, 7, 8, 9}},
                                                       {"/d/b1.hdf5", {100, 101, 102}}};
  auto l = models::LabelBaseByTask(
      {&a1, &a2, &b1},
      [&](const EpisodeData& e) -> Result<std::vector<double>> { return scores.at(e.file); }, k,
      0.3);
  ASSERT_TRUE(l.ok()) << l.status().ToString();
  // eta = 0.3: a has 10 scores, k = 3, kappa = 7; b has 3, k = ceil(0.9) = 1, kappa = 102.
  EXPECT_DOUBLE_EQ(l->kappa_by_task.at("a"), 7.0);
  EXPECT_DOUBLE_EQ(l->kappa_by_task.at("b"), 102.0);
  const auto& la2 = l->labels.at(&a2);
  ASSERT_EQ(la2.size(), 8u);
  EXPECT_EQ(la2[1], math::AcbcLabel::kNegative);                                      // 6 < 7
  EXPECT_EQ(la2[2], math::AcbcLabel::kPositive);                                      // 7 >= 7
  for (size_t t = 5; t < 8; ++t) EXPECT_EQ(la2[t], math::AcbcLabel::kPositive) << t;  // inherit 9
  const auto& la1 = l->labels.at(&a1);
  for (size_t t = 0; t < 8; ++t) EXPECT_EQ(la1[t], math::AcbcLabel::kNegative) << t;
  const auto& lb = l->labels.at(&b1);
  EXPECT_EQ(lb[0], math::AcbcLabel::kNegative);
  EXPECT_EQ(lb[2], math::AcbcLabel::kPositive);
  EXPECT_EQ(lb[5], math::AcbcLabel::kPositive);
  // A scores list of the wrong length is refused, naming the file.
  scores["/d/b1.hdf5"] = {1, 2};
  auto bad = models::LabelBaseByTask(
      {&b1}, [&](const EpisodeData& e) -> Result<std::vector<double>> { return scores.at(e.file); },
      k, 0.3);
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("/d/b1.hdf5"), std::string::npos);
}

TEST(AcbcExport, PromptsCarryTheLabelTagPerFrameAndPolicySegmentsArePositive) {
  const std::string dir = testing::FreshTempDir("acbc-export");
  std::filesystem::create_directories(dir + "/src");
  for (const char* name : {"episode_b1.hdf5", "episode_p1.hdf5"}) {
    std::ofstream(dir + "/src/" + name) << name;  // the export links files; it does not read them
  }
  RoundData data;
  data.round = 1;
  data.datasets.resize(1);
  auto& eps = data.datasets[0].episodes;
  eps.push_back(Episode(dir + "/src/episode_b1.hdf5", 6, dataset::EpisodeStream::kBase, "stack"));
  eps.push_back(
      Episode(dir + "/src/episode_p1.hdf5", 4, dataset::EpisodeStream::kPolicy, "stack", 1));
  data.base = {&eps[0]};
  data.policy_new = {&eps[1]};
  data.policy_history = {&eps[0]};
  models::BaseLabelsByTask labels;
  labels.kappa_by_task["stack"] = 0.4;
  using L = math::AcbcLabel;
  labels.labels[&eps[0]] = {L::kNegative, L::kNegative, L::kPositive,
                            L::kPositive, L::kNegative, L::kNegative};
  AcbcExportOptions o{"[good]", "[bad]", 0.5, false};
  auto out = WriteAcbcExport(dir + "/acbc", data, labels, o);
  ASSERT_TRUE(out.ok()) << out.status().ToString();
  ASSERT_EQ((*out)["episodes"].size(), 2u);
  const auto& seg = (*out)["episodes"][0];
  EXPECT_EQ(seg["set"], "new");
  ASSERT_EQ(seg["prompts"].size(), 1u);
  EXPECT_EQ(seg["prompts"][0]["prompt"], "stack [good]");
  EXPECT_EQ(seg["prompts"][0]["to"], 4);
  const auto& base = (*out)["episodes"][1]["prompts"];
  ASSERT_EQ(base.size(), 3u);
  EXPECT_EQ(base[0], (nlohmann::json{{"from", 0}, {"to", 2}, {"prompt", "stack [bad]"}}));
  EXPECT_EQ(base[1], (nlohmann::json{{"from", 2}, {"to", 4}, {"prompt", "stack [good]"}}));
  EXPECT_EQ(base[2], (nlohmann::json{{"from", 4}, {"to", 6}, {"prompt", "stack [bad]"}}));
  EXPECT_EQ((*out)["positive_frames"], 6);  // 4 of the segment + 2 of the base episode
  EXPECT_TRUE(std::filesystem::equivalent(dir + "/acbc/episodes/episode_b1.hdf5",
                                          dir + "/src/episode_b1.hdf5"));
  EXPECT_TRUE(std::filesystem::exists(dir + "/acbc/acbc.json"));
  // Plain BC (the SFT baseline): every frame positive.
  o.plain_bc = true;
  auto plain = WriteAcbcExport(dir + "/plain", data, labels, o);
  ASSERT_TRUE(plain.ok());
  EXPECT_EQ((*plain)["positive_frames"], 10);
  // The default tags are math::TagPrompt's.
  EXPECT_EQ(PromptWithTag("stack", math::kPositiveTag), math::TagPrompt("stack", true));
  EXPECT_EQ(PromptWithTag("stack", math::kNegativeTag), math::TagPrompt("stack", false));
}

}  // namespace
}  // namespace hilumi::trainer_bridge
