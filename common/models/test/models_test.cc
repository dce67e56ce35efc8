// The reference models learn from simulator data and survive a save/load.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <functional>
#include <numeric>

#include "hilumi/models/advantage_model.h"
#include "hilumi/models/calibration.h"
#include "hilumi/models/features.h"
#include "hilumi/models/model_file.h"
#include "hilumi/models/reference_policy.h"
#include "hilumi/sim/episodes.h"
#include "hilumi/testing/temp_dir.h"

namespace hilumi::models {
namespace {

std::vector<EpisodeData> Demos(uint64_t seed, size_t count, sim::Situations situations = {}) {
  std::vector<EpisodeData> out;
  sim::DemoOptions options;
  options.situations = situations;
  for (size_t i = 0; i < count; ++i) {
    auto e = sim::RecordDemonstration(sim::EpisodeSeed(seed, i, sim::SeedSalt::kDemos), options,
                                      "e" + std::to_string(i));
    EXPECT_TRUE(e.ok());
    out.push_back(*ComputeEpisodeData(*e, "mem"));
  }
  return out;
}

std::vector<const EpisodeData*> Ptrs(const std::vector<EpisodeData>& v) {
  std::vector<const EpisodeData*> out;
  for (const auto& e : v) out.push_back(&e);
  return out;
}

std::string TempPath(const std::string& name) {
  return hilumi::testing::TempPath("models_test_" + name);
}

// Shared, trained once: 8 demos, a short advantage run.
struct Trained {
  std::vector<EpisodeData> train = Demos(1, 8);
  std::vector<EpisodeData> held_out = Demos(2, 3);
  AdvantageModel advantage = [&] {
    AdvantageTrainOptions o;
    o.steps = 800;
    return *AdvantageModel::Train(Ptrs(train), {}, o, nullptr, nullptr);
  }();
};
const Trained& Shared() {
  static const Trained* t = new Trained();
  return *t;
}

TEST(AdvantageModel, PredictsProgressOnHeldOutEpisodes) {
  const Trained& t = Shared();
  // f(o_0, o_t) should rise with t / (L - 1): check the sign agreement of pair differences.
  size_t agree = 0, total = 0;
  for (const EpisodeData& e : t.held_out) {
    const Eigen::VectorXd f0 = e.features.row(0).transpose();
    std::vector<double> pred;
    for (size_t i = 0; i < e.size(); i += 5) {
      pred.push_back(
          t.advantage.Predict(f0, e.features.row(Eigen::Index(i)).transpose(), e.meta.task));
    }
    for (size_t a = 0; a < pred.size(); ++a) {
      for (size_t b = a + 3; b < pred.size(); ++b, ++total) agree += pred[b] > pred[a];
    }
  }
  EXPECT_GT(static_cast<double>(agree) / total, 0.8);
}

TEST(AdvantageModel, SaveLoadGivesIdenticalPredictions) {
  AdvantageModel m = Shared().advantage;
  const std::string path = TempPath("adv.hlm");
  ASSERT_TRUE(m.Save(path, {{"note", "test"}}).ok());
  auto back = AdvantageModel::Load(path);
  ASSERT_TRUE(back.ok()) << back.status().ToString();
  const EpisodeData& e = Shared().held_out[0];
  const Eigen::VectorXd u = e.features.row(3).transpose(), v = e.features.row(60).transpose();
  EXPECT_EQ(back->Predict(u, v, e.meta.task), m.Predict(u, v, e.meta.task));
  EXPECT_EQ(back->mean_base_length(), m.mean_base_length());
}

TEST(AdvantageModel, ContinuingTrainingStartsFromThePreviousWeights) {
  const Trained& t = Shared();
  AdvantageTrainOptions o;
  o.steps = 1;
  o.learning_rate = 1e-9;
  auto next = AdvantageModel::Train(Ptrs(t.train), {}, o, &t.advantage, nullptr);
  ASSERT_TRUE(next.ok());
  const EpisodeData& e = t.held_out[1];
  const Eigen::VectorXd u = e.features.row(0).transpose(), v = e.features.row(40).transpose();
  EXPECT_NEAR(next->Predict(u, v, e.meta.task), t.advantage.Predict(u, v, e.meta.task), 1e-6);
}

TEST(AdvantageModel, PolicySegmentsAreRefused) {
  std::vector<EpisodeData> eps = {Shared().train[0]};
  eps[0].meta.stream = dataset::EpisodeStream::kPolicy;
  auto m = AdvantageModel::Train(Ptrs(eps), {}, {}, nullptr, nullptr);
  ASSERT_FALSE(m.ok());
  EXPECT_NE(m.status().message().find("policy segment"), std::string::npos);
}

TEST(AdvantageModel, SegmentsWithoutBaseOrInitNeedLbar) {
  std::vector<EpisodeData> eps = {Shared().train[0]};
  eps[0].meta.stream = dataset::EpisodeStream::kAdvantage;
  auto m = AdvantageModel::Train(Ptrs(eps), {}, {}, nullptr, nullptr);
  ASSERT_FALSE(m.ok());
  EXPECT_NE(m.status().message().find("Lbar_0"), std::string::npos);
}

TEST(ReferencePolicy, DrawsNChunksOfTNearTheCurrentPose) {
  const Trained& t = Shared();
  PolicyTrainOptions o;
  auto policy = ReferencePolicy::Train(Ptrs(t.train), {}, &t.advantage, o, nullptr);
  ASSERT_TRUE(policy.ok()) << policy.status().ToString();
  const EpisodeData& e = t.held_out[0];
  auto chunks = policy->Sample(e.features.row(10).transpose(), e.qpos[10],
                               e.meta.task + " Advantage: positive", 10, 7);
  ASSERT_TRUE(chunks.ok()) << chunks.status().ToString();
  ASSERT_EQ(chunks->size(), 10u);
  for (const auto& c : *chunks) {
    ASSERT_EQ(c.size(), 20u);
    const double dx = c[0][0] - e.qpos[10][0], dy = c[0][1] - e.qpos[10][1];
    EXPECT_LT(std::hypot(dx, dy), 0.03);  // first action is one step away
  }
  // Same seed, same draw; labels split roughly by eta.
  EXPECT_EQ(
      chunks->front(),
      policy->Sample(e.features.row(10).transpose(), e.qpos[10], e.meta.task, 10, 7)->front());
  const LabelStats& s = policy->label_stats();
  EXPECT_NEAR(static_cast<double>(s.positives) / (s.positives + s.negatives), 0.3, 0.1);
}

TEST(ReferencePolicy, SaveLoadSamplesTheSame) {
  const Trained& t = Shared();
  PolicyTrainOptions o;
  o.plain_bc = true;
  auto policy = ReferencePolicy::Train(Ptrs(t.train), {}, nullptr, o, nullptr);
  ASSERT_TRUE(policy.ok());
  const std::string path = TempPath("pol.hlm");
  ASSERT_TRUE(policy->Save(path, {}).ok());
  auto back = ReferencePolicy::Load(path);
  ASSERT_TRUE(back.ok()) << back.status().ToString();
  const EpisodeData& e = t.held_out[2];
  EXPECT_EQ(*back->Sample(e.features.row(5).transpose(), e.qpos[5], e.meta.task, 4, 3),
            *policy->Sample(e.features.row(5).transpose(), e.qpos[5], e.meta.task, 4, 3));
  // An advantage loader refuses a policy file.
  auto wrong = AdvantageModel::Load(path);
  ASSERT_FALSE(wrong.ok());
  EXPECT_NE(wrong.status().message().find("expected an advantage model"), std::string::npos);
}

// The first `frames` frames of `e`, as a segment of `stream` (triggered, ended at the end of
// its subtask unless `truncated`) or, for kBase, as a demonstration cut there.
EpisodeData Cut(const EpisodeData& e, size_t frames, dataset::EpisodeStream stream,
                bool truncated = true) {
  EpisodeData c = e;
  c.meta.stream = stream;
  c.meta.truncated = truncated;
  if (stream != dataset::EpisodeStream::kBase) c.meta.trigger.kind = "policy_ood";
  c.features.conservativeResize(static_cast<Eigen::Index>(frames), Eigen::NoChange);
  c.qpos.resize(frames);
  c.action.resize(frames);
  return c;
}

// Counts only: how many frames are indexed and how many are reported left out.
TEST(ReferencePolicy, FramesWithoutAWholeChunkAfterThemAreLeftOutUnlessTheDemoEndsDone) {
  const Trained& t = Shared();
  PolicyTrainOptions o;
  o.plain_bc = true;
  o.chunk_length = 20;
  size_t base_frames = 0;
  for (const auto& e : t.train) {
    ASSERT_FALSE(e.meta.truncated);
    ASSERT_EQ(e.meta.trigger.kind, "none");
    base_frames += e.size();
  }
  // Whole base demonstrations: every frame is indexed.
  auto whole = ReferencePolicy::Train(Ptrs(t.train), {}, nullptr, o, nullptr);
  ASSERT_TRUE(whole.ok()) << whole.status().ToString();
  EXPECT_EQ(whole->index_size(), base_frames);
  EXPECT_EQ(whole->label_stats().incomplete_chunks, 0u);
  // A whole demonstration stored as policy data (the demo's SFT arm) keeps every frame too;
  // a 25-frame truncated policy segment keeps 25 - 19 = 6, a 12-frame one none, a 40-frame
  // segment that ended at its subtask (not truncated, but not the task's end) 21, and a base
  // demonstration cut at 30 frames 11.
  EpisodeData sft = t.held_out[0];
  sft.meta.stream = dataset::EpisodeStream::kPolicy;
  std::vector<EpisodeData> fresh = {
      sft, Cut(t.held_out[0], 25, dataset::EpisodeStream::kPolicy),
      Cut(t.held_out[1], 12, dataset::EpisodeStream::kPolicy),
      Cut(t.held_out[1], 40, dataset::EpisodeStream::kPolicy, /*truncated=*/false),
      Cut(t.held_out[2], 30, dataset::EpisodeStream::kBase)};
  auto mixed = ReferencePolicy::Train(Ptrs(fresh), Ptrs(t.train), nullptr, o, nullptr);
  ASSERT_TRUE(mixed.ok()) << mixed.status().ToString();
  EXPECT_EQ(mixed->index_size(), base_frames + sft.size() + 6 + 21 + 11);
  EXPECT_EQ(mixed->label_stats().incomplete_chunks, 19u + 12 + 19 + 19);
  EXPECT_EQ(mixed->label_stats().segment_samples, sft.size() + 6 + 21);
  // The count survives a save and load.
  const std::string path = TempPath("cut.hlm");
  ASSERT_TRUE(mixed->Save(path, {}).ok());
  auto back = ReferencePolicy::Load(path);
  ASSERT_TRUE(back.ok()) << back.status().ToString();
  EXPECT_EQ(back->label_stats().incomplete_chunks, mixed->label_stats().incomplete_chunks);
  // New data too short for any chunk: the history alone, capped at max_index; nothing at
  // all: refused.
  std::vector<EpisodeData> tiny = {Cut(t.held_out[1], 12, dataset::EpisodeStream::kPolicy)};
  auto history_only = ReferencePolicy::Train(Ptrs(tiny), Ptrs(t.train), nullptr, o, nullptr);
  ASSERT_TRUE(history_only.ok()) << history_only.status().ToString();
  EXPECT_EQ(history_only->index_size(), base_frames);
  PolicyTrainOptions capped = o;
  capped.max_index = 100;
  auto small = ReferencePolicy::Train(Ptrs(tiny), Ptrs(t.train), nullptr, capped, nullptr);
  ASSERT_TRUE(small.ok()) << small.status().ToString();
  EXPECT_EQ(small->index_size(), 100u);
  auto none = ReferencePolicy::Train(Ptrs(tiny), {}, nullptr, o, nullptr);
  ASSERT_FALSE(none.ok());
  EXPECT_NE(none.status().message().find("shorter than a chunk"), std::string::npos);
  PolicyTrainOptions bad_alpha = o;
  bad_alpha.alpha = 1.5;
  EXPECT_FALSE(ReferencePolicy::Train(Ptrs(tiny), Ptrs(t.train), nullptr, bad_alpha, nullptr).ok());
}

// A segment's action tail (the human's next poses, recorded without frames) completes the
// chunks of its last frames: they are indexed, and the chunk drawn for the last frame is the
// actions the full demonstration has after that frame.
TEST(ReferencePolicy, AnActionTailGivesASegmentsLastFramesTheirWholeChunks) {
  const Trained& t = Shared();
  PolicyTrainOptions o;
  o.plain_bc = true;
  o.chunk_length = 20;
  o.neighbours = 1;
  o.local_neighbours = 0;
  const EpisodeData& demo = t.held_out[0];
  ASSERT_GE(demo.size(), 25u + 19u);
  EpisodeData seg = Cut(demo, 25, dataset::EpisodeStream::kPolicy);
  seg.action_tail.assign(demo.action.begin() + 25, demo.action.begin() + 25 + 19);
  EpisodeData short_tail = Cut(demo, 25, dataset::EpisodeStream::kPolicy);
  short_tail.action_tail.assign(demo.action.begin() + 25, demo.action.begin() + 25 + 10);
  const std::vector<EpisodeData> with_tail = {seg}, with_short_tail = {short_tail};
  auto whole = ReferencePolicy::Train(Ptrs(with_tail), {}, nullptr, o, nullptr);
  ASSERT_TRUE(whole.ok()) << whole.status().ToString();
  EXPECT_EQ(whole->index_size(), 25u);
  EXPECT_EQ(whole->label_stats().incomplete_chunks, 0u);
  auto partial = ReferencePolicy::Train(Ptrs(with_short_tail), {}, nullptr, o, nullptr);
  ASSERT_TRUE(partial.ok()) << partial.status().ToString();
  EXPECT_EQ(partial->index_size(), 25u + 10 - 20 + 1);
  EXPECT_EQ(partial->label_stats().incomplete_chunks, 25u - 16);

  const Eigen::VectorXd features = seg.features.row(24).transpose();
  auto chunks = whole->Sample(features, seg.qpos[24], seg.meta.task, 3, 5);
  ASSERT_TRUE(chunks.ok()) << chunks.status().ToString();
  for (const auto& chunk : *chunks) {
    ASSERT_EQ(chunk.size(), 20u);
    for (size_t k = 0; k < 20; ++k) {
      for (int i = 0; i < dataset::kPoseSize; ++i) {
        EXPECT_NEAR(chunk[k][i], demo.action[24 + k][i], 1e-4) << "step " << k << " value " << i;
      }
    }
  }
}

TEST(ReferencePolicy, AcbcWithoutLabelerIsRefused) {
  EXPECT_FALSE(ReferencePolicy::Train(Ptrs(Shared().train), {}, nullptr, {}, nullptr).ok());
}

TEST(ReferencePolicy, UnknownInstructionIsAnError) {
  PolicyTrainOptions o;
  o.plain_bc = true;
  auto policy = ReferencePolicy::Train(Ptrs(Shared().train), {}, nullptr, o, nullptr);
  const EpisodeData& e = Shared().held_out[0];
  auto c = policy->Sample(e.features.row(0).transpose(), e.qpos[0], "fold the towel", 2, 1);
  ASSERT_FALSE(c.ok());
  EXPECT_NE(c.status().message().find("fold the towel"), std::string::npos);
}

TEST(SplitPrompt, UndoesTagPrompt) {
  EXPECT_EQ(SplitPrompt("stack it Advantage: negative").instruction, "stack it");
  EXPECT_FALSE(SplitPrompt("stack it Advantage: negative").positive);
  EXPECT_TRUE(SplitPrompt("stack it").positive);
}

}  // namespace
}  // namespace hilumi::models

namespace hilumi::models {
namespace {

TEST(ReferencePolicy, OtherLabelWeightOutsideUnitIntervalIsRefused) {
  PolicyTrainOptions o;
  o.plain_bc = true;
  o.other_label_weight = 2.0;
  auto p = ReferencePolicy::Train(Ptrs(Shared().train), {}, nullptr, o, nullptr);
  ASSERT_FALSE(p.ok());
  EXPECT_NE(p.status().message().find("other-label weight"), std::string::npos);
}

// Eleven one-frame whole demonstrations at the origin whose feature 0 is u in {-1, -0.8, ..,
// 1} and whose action moves x by 0.1 u + `curve` u^2 and turns the hand by `turn` u rad about
// z; feature 1 is v = sin(7 i), noise that tells nothing.
std::vector<EpisodeData> LineDemos(double curve = 0.0, double turn = 0.0) {
  std::vector<EpisodeData> out;
  for (int i = 0; i <= 10; ++i) {
    EpisodeData e;
    e.meta.task = "reach";
    e.file = "line" + std::to_string(i);
    e.features = Matrix::Zero(1, kFeatureSize);
    const double u = -1.0 + 0.2 * i;
    e.features(0, 0) = u;
    e.features(0, 1) = std::sin(7.0 * i);
    dataset::PoseVector q = {0, 0, 0, 1, 0, 0, 0, 1};
    dataset::PoseVector a = q;
    a[0] = static_cast<float>(0.1 * u + curve * u * u);
    a[3] = static_cast<float>(std::cos(turn * u / 2));
    a[6] = static_cast<float>(std::sin(turn * u / 2));
    e.qpos = {q};
    e.action = {a};
    out.push_back(std::move(e));
  }
  return out;
}

constexpr dataset::PoseVector kOrigin = {0, 0, 0, 1, 0, 0, 0, 1};

// A query at u = 0.33 with the noise of demonstration 7 (u = 0.4), its nearest sample.
Eigen::VectorXd LineQuery(double u = 0.33) {
  Eigen::VectorXd query = Eigen::VectorXd::Zero(kFeatureSize);
  query[0] = u;
  query[1] = std::sin(7.0 * 7);
  return query;
}

// Options drawing from the nearest sample only (k = 1), so a draw is that sample's chunk.
PolicyTrainOptions LineOptions(size_t local_neighbours, double ridge) {
  PolicyTrainOptions o;
  o.plain_bc = true;
  o.chunk_length = 3;
  o.neighbours = 1;
  o.local_neighbours = local_neighbours;
  o.local_ridge = ridge;
  return o;
}

TEST(ReferencePolicy, TheLocalCorrectionMovesADrawnChunkOntoTheLineThroughItsNeighbours) {
  const std::vector<EpisodeData> demos = LineDemos();
  auto off = ReferencePolicy::Train(Ptrs(demos), {}, nullptr, LineOptions(0, 1.0), nullptr);
  auto on = ReferencePolicy::Train(Ptrs(demos), {}, nullptr, LineOptions(11, 1e-3), nullptr);
  ASSERT_TRUE(off.ok()) << off.status().ToString();
  ASSERT_TRUE(on.ok()) << on.status().ToString();
  const auto recorded = *off->Sample(LineQuery(), kOrigin, "reach", 2, 1);
  const auto corrected = *on->Sample(LineQuery(), kOrigin, "reach", 2, 1);
  for (size_t step = 0; step < 3; ++step) {
    // Off: demonstration 7's chunk (x = 0.1 * 0.4). On: the line's value at the query
    // (0.1 * 0.33), up to the small ridge's shrinkage. Every other coordinate is the same in
    // all samples, so the fit has no slope for it and it stays as recorded.
    EXPECT_NEAR(recorded[0][step][0], 0.04, 1e-6);
    EXPECT_NEAR(corrected[0][step][0], 0.033, 5e-4);
    for (int c = 1; c < dataset::kPoseSize; ++c) {
      EXPECT_NEAR(corrected[0][step][c], kOrigin[c], 1e-6) << "coordinate " << c;
    }
  }
}

// The fit worked out again here in its primal form, (Xc^T Xc + lambda I)^-1 Xc^T Yc on the two
// features that vary, from the documented rule: standardised features, the L nearest, kernel
// exp(-(d - d_min) / median d) on squared distances d, weighted centring, lambda = ridge *
// trace / L.
double PrimalCorrectedX(const std::vector<EpisodeData>& demos, const Eigen::VectorXd& query,
                        size_t l, double ridge) {
  const Eigen::Index n = static_cast<Eigen::Index>(demos.size());
  Eigen::MatrixXd f(n, 2);
  Eigen::VectorXd y(n);
  for (Eigen::Index i = 0; i < n; ++i) {
    f.row(i) << demos[i].features(0, 0), demos[i].features(0, 1);
    y[i] = demos[i].action[0][0];
  }
  const Eigen::RowVectorXd mean = f.colwise().mean();
  const Eigen::RowVectorXd sd =
      ((f.rowwise() - mean).array().square().colwise().sum() / static_cast<double>(n)).sqrt();
  const Eigen::RowVectorXd q = (query.head<2>().transpose() - mean).array() / sd.array();
  std::vector<std::pair<double, Eigen::Index>> by_distance;
  for (Eigen::Index i = 0; i < n; ++i) {
    const Eigen::RowVectorXd z = (f.row(i) - mean).array() / sd.array();
    by_distance.emplace_back((z - q).squaredNorm(), i);
  }
  std::sort(by_distance.begin(), by_distance.end());
  const double h = by_distance[l / 2].first;
  Eigen::MatrixXd x(l, 2);
  Eigen::VectorXd w(l), yl(l);
  for (size_t j = 0; j < l; ++j) {
    const Eigen::Index i = by_distance[j].second;
    x.row(static_cast<Eigen::Index>(j)) = (f.row(i) - mean).array() / sd.array() - q.array();
    w[static_cast<Eigen::Index>(j)] = std::exp(-(by_distance[j].first - by_distance[0].first) / h);
    yl[static_cast<Eigen::Index>(j)] = y[i];
  }
  const Eigen::RowVectorXd xm = (w.transpose() * x) / w.sum();
  const double ym = w.dot(yl) / w.sum();
  const Eigen::MatrixXd xc = w.cwiseSqrt().asDiagonal() * (x.rowwise() - xm);
  const Eigen::VectorXd yc = w.cwiseSqrt().asDiagonal() * (yl.array() - ym).matrix();
  const double lambda = ridge * xc.squaredNorm() / static_cast<double>(l);
  const Eigen::Vector2d slope = (xc.transpose() * xc + lambda * Eigen::Matrix2d::Identity())
                                    .ldlt()
                                    .solve(xc.transpose() * yc);
  const Eigen::Index nearest = by_distance[0].second;
  return y[nearest] - x.row(0).dot(slope);  // moved from the nearest sample to the query
}

TEST(ReferencePolicy, TheLocalCorrectionIsTheKernelWeightedRidgeFitOfTheLNearest) {
  // Curved data, so that which samples are used and how they are weighted changes the slope.
  const std::vector<EpisodeData> demos = LineDemos(/*curve=*/0.08);
  for (const auto& [l, ridge] :
       std::vector<std::pair<size_t, double>>{{11, 1e-3}, {6, 0.1}, {6, 10.0}, {4, 0.5}}) {
    auto p = ReferencePolicy::Train(Ptrs(demos), {}, nullptr, LineOptions(l, ridge), nullptr);
    ASSERT_TRUE(p.ok()) << p.status().ToString();
    const double expected = PrimalCorrectedX(demos, LineQuery(), l, ridge);
    EXPECT_NEAR((*p->Sample(LineQuery(), kOrigin, "reach", 1, 1))[0][0][0], expected, 1e-6)
        << "L " << l << ", ridge " << ridge;
  }
  // A stronger ridge leaves the drawn chunk nearer to as recorded (0.1 * 0.4 + 0.08 * 0.16 at
  // demonstration 7).
  const double recorded = 0.1 * 0.4 + 0.08 * 0.16;
  auto x_at = [&](double ridge) {
    auto p = ReferencePolicy::Train(Ptrs(demos), {}, nullptr, LineOptions(6, ridge), nullptr);
    return static_cast<double>((*p->Sample(LineQuery(), kOrigin, "reach", 1, 1))[0][0][0]);
  };
  EXPECT_LT(std::abs(x_at(10.0) - recorded), std::abs(x_at(0.1) - recorded));
}

TEST(ReferencePolicy, TheLocalCorrectionSurvivesSaveLoadAndOlderFilesLoadWithItOff) {
  const std::vector<EpisodeData> demos = LineDemos();
  auto on = ReferencePolicy::Train(Ptrs(demos), {}, nullptr, LineOptions(11, 1e-3), nullptr);
  ASSERT_TRUE(on.ok());
  const std::string path = TempPath("local.hlm");
  ASSERT_TRUE(on->Save(path, {}).ok());
  auto back = ReferencePolicy::Load(path);
  ASSERT_TRUE(back.ok()) << back.status().ToString();
  EXPECT_EQ(*back->Sample(LineQuery(), kOrigin, "reach", 2, 1),
            *on->Sample(LineQuery(), kOrigin, "reach", 2, 1));
  // A file in which a setting is out of range does not load.
  auto file = ReadModelFile(path, "policy");
  ASSERT_TRUE(file.ok());
  for (const auto& [key, value] : std::vector<std::pair<std::string, nlohmann::json>>{
           {"local_neighbours", 1}, {"local_neighbours", 5000}, {"local_ridge", 0.0}}) {
    ModelFile bad = *file;
    bad.header[key] = value;
    const std::string bad_path = TempPath("local_bad.hlm");
    ASSERT_TRUE(WriteModelFile(bad_path, bad).ok());
    auto refused = ReferencePolicy::Load(bad_path);
    ASSERT_FALSE(refused.ok()) << key << " " << value;
    EXPECT_NE(refused.status().message().find("bad header"), std::string::npos);
  }
  // The same file without the two settings, as a version-1 policy file holds them (the file
  // itself is written as version 2 here).
  file = ReadModelFile(path, "policy");
  ASSERT_TRUE(file.ok());
  file->header.erase("local_neighbours");
  file->header.erase("local_ridge");
  ASSERT_TRUE(WriteModelFile(path, *file).ok());
  auto older = ReferencePolicy::Load(path);
  ASSERT_TRUE(older.ok()) << older.status().ToString();
  auto off = ReferencePolicy::Train(Ptrs(demos), {}, nullptr, LineOptions(0, 1.0), nullptr);
  ASSERT_TRUE(off.ok());
  EXPECT_EQ(*older->Sample(LineQuery(), kOrigin, "reach", 2, 1),
            *off->Sample(LineQuery(), kOrigin, "reach", 2, 1));
}

TEST(ReferencePolicy, WithoutSpreadInItsNeighboursFeaturesAChunkIsKeptAsRecorded) {
  // All samples at one point in feature space (their chunks differ): no slope to fit, even
  // though rounding in the weighted means leaves a spread of about 1e-13.
  std::vector<EpisodeData> same = LineDemos();
  for (auto& e : same) e.features.setZero();
  auto on = ReferencePolicy::Train(Ptrs(same), {}, nullptr, LineOptions(11, 1e-3), nullptr);
  auto off = ReferencePolicy::Train(Ptrs(same), {}, nullptr, LineOptions(0, 1.0), nullptr);
  ASSERT_TRUE(on.ok());
  ASSERT_TRUE(off.ok());
  EXPECT_EQ(*on->Sample(LineQuery(), kOrigin, "reach", 3, 5),
            *off->Sample(LineQuery(), kOrigin, "reach", 3, 5));
}

TEST(ReferencePolicy, FarFromItsNeighboursAMovedChunkStaysWithinOneRangeOfTheirs) {
  // The line x = 0.1 u holds x in [-0.1, 0.1]; queried at u = 40 the fit would move x to about
  // 4, and the chunk stops at 0.1 + 0.2. Near the samples nothing is cut (0.033 at u = 0.33).
  const std::vector<EpisodeData> demos = LineDemos();
  auto on = ReferencePolicy::Train(Ptrs(demos), {}, nullptr, LineOptions(11, 1e-3), nullptr);
  ASSERT_TRUE(on.ok());
  const auto far = *on->Sample(LineQuery(40.0), kOrigin, "reach", 1, 1);
  for (const auto& pose : far[0]) EXPECT_NEAR(pose[0], 0.3, 1e-6);
  EXPECT_NEAR((*on->Sample(LineQuery(), kOrigin, "reach", 1, 1))[0][0][0], 0.033, 5e-4);
  // A turning hand: near the samples the rotation is corrected too (demonstration 7 turned
  // 0.8 * 0.4 rad; the query sits at 0.8 * 0.33).
  const std::vector<EpisodeData> turning = LineDemos(0.0, /*turn=*/0.8);
  auto turn = ReferencePolicy::Train(Ptrs(turning), {}, nullptr, LineOptions(11, 1e-3), nullptr);
  ASSERT_TRUE(turn.ok());
  const auto near = *turn->Sample(LineQuery(), kOrigin, "reach", 1, 1);
  EXPECT_NEAR(2 * std::atan2(near[0][0][6], near[0][0][3]), 0.8 * 0.33, 0.01);
}

TEST(ReferencePolicy, LocalCorrectionSettingsOutOfRangeAreRefused) {
  const std::vector<EpisodeData> demos = LineDemos();
  for (const auto& [l, ridge] : std::vector<std::pair<size_t, double>>{
           {11, 0.0}, {11, -1.0}, {11, INFINITY}, {11, NAN}, {1, 1.0}, {1025, 1.0}}) {
    auto p = ReferencePolicy::Train(Ptrs(demos), {}, nullptr, LineOptions(l, ridge), nullptr);
    ASSERT_FALSE(p.ok()) << "L " << l << ", ridge " << ridge;
    EXPECT_NE(p.status().message().find("local"), std::string::npos) << p.status().message();
  }
  EXPECT_TRUE(
      ReferencePolicy::Train(Ptrs(demos), {}, nullptr, LineOptions(1024, 1.0), nullptr).ok());
}

TEST(ReferencePolicy, AdvantageSegmentsAreRefused) {
  std::vector<EpisodeData> eps = {Shared().train[0]};
  eps[0].meta.stream = dataset::EpisodeStream::kAdvantage;
  PolicyTrainOptions o;
  o.plain_bc = true;
  auto p = ReferencePolicy::Train(Ptrs(eps), {}, nullptr, o, nullptr);
  ASSERT_FALSE(p.ok());
  EXPECT_NE(p.status().message().find("advantage segment"), std::string::npos);
}

}  // namespace
}  // namespace hilumi::models

namespace hilumi::models {
namespace {

// Recomputes the K-apart predictions with explicit Predict() calls.
std::vector<double> ByHand(const AdvantageModel& f, const EpisodeData& e, size_t k) {
  std::vector<double> out;
  for (size_t t = 0; t + k < e.size(); ++t) {
    out.push_back(f.Predict(e.features.row(Eigen::Index(t)).transpose(),
                            e.features.row(Eigen::Index(t + k)).transpose(), e.meta.task));
  }
  return out;
}

// kappa_0 recomputed independently: sort descending, take the ceil(eta * n)-th.
double TopEtaByHand(std::vector<double> v, double eta) {
  std::sort(v.begin(), v.end(), std::greater<double>());
  const size_t k = static_cast<size_t>(std::ceil(eta * static_cast<double>(v.size()) - 1e-9));
  return v[std::max<size_t>(k, 1) - 1];
}

// The shared demos, with the second half relabelled as another task.
std::vector<EpisodeData> TwoTasks() {
  std::vector<EpisodeData> eps = Shared().train;
  for (size_t i = eps.size() / 2; i < eps.size(); ++i) eps[i].meta.task = "wipe the table";
  return eps;
}

TEST(KApartAdvantages, AreThePredictionsOfEveryKApartPair) {
  const EpisodeData& e = Shared().held_out[0];
  const auto a = KApartAdvantages(Shared().advantage, e, 50);
  EXPECT_EQ(a.size(), e.size() - 50);
  EXPECT_EQ(a, ByHand(Shared().advantage, e, 50));
  EXPECT_TRUE(KApartAdvantages(Shared().advantage, e, e.size()).empty());
}

TEST(Calibration, RoundZeroModelIsCalibratedPerTaskOnItsBaseEpisodes) {
  const std::vector<EpisodeData> eps = TwoTasks();
  AdvantageTrainOptions o;
  o.steps = 200;
  auto m = AdvantageModel::Train(Ptrs(eps), {}, o, nullptr, nullptr);
  ASSERT_TRUE(m.ok()) << m.status().ToString();
  ASSERT_TRUE(m->calibration().has_value());
  const AdvantageCalibration& c = *m->calibration();
  EXPECT_EQ(c.horizon_k, 50u);
  EXPECT_EQ(c.eta, 0.3);
  ASSERT_EQ(c.tasks.size(), 2u);
  for (const TaskCalibration& t : c.tasks) {
    std::vector<double> pooled;
    size_t episodes = 0;
    for (const EpisodeData& e : eps) {
      if (e.meta.task != t.task) continue;
      ++episodes;
      const auto a = ByHand(*m, e, 50);
      pooled.insert(pooled.end(), a.begin(), a.end());
    }
    EXPECT_EQ(t.episodes, episodes) << t.task;
    EXPECT_EQ(t.pairs, pooled.size()) << t.task;
    EXPECT_EQ(t.kappa, TopEtaByHand(pooled, 0.3)) << t.task;
    EXPECT_EQ(t.tau_a, t.kappa / 2) << t.task;
  }
  EXPECT_NE(c.tasks[0].kappa, c.tasks[1].kappa);
}

// A model trained with --init (any later round) used to get no calibration at all.
TEST(Calibration, IsCarriedToModelsTrainedFromInitAndSurvivesSaveLoad) {
  AdvantageModel base = Shared().advantage;
  const std::string path = TempPath("calibrated0.hlm");
  ASSERT_TRUE(base.Save(path, {}).ok());
  auto psi0 = AdvantageModel::Load(path);
  ASSERT_TRUE(psi0.ok()) << psi0.status().ToString();
  ASSERT_TRUE(psi0->calibration().has_value());
  EXPECT_EQ(psi0->calibration()->ToJson(), base.calibration()->ToJson());
  // Round 1: advantage segments only, continuing from psi_0.
  std::vector<EpisodeData> segments = {Shared().held_out[0], Shared().held_out[1]};
  for (auto& e : segments) e.meta.stream = dataset::EpisodeStream::kAdvantage;
  AdvantageTrainOptions o;
  o.steps = 20;
  auto psi1 = AdvantageModel::Train(Ptrs(segments), Ptrs(Shared().train), o, &*psi0, nullptr);
  ASSERT_TRUE(psi1.ok()) << psi1.status().ToString();
  ASSERT_TRUE(psi1->calibration().has_value());
  EXPECT_EQ(psi1->calibration()->tasks[0].tau_a, psi0->calibration()->tasks[0].tau_a);
  EXPECT_EQ(psi1->calibration()->source_sha256, psi0->sha256());
  // Round 2 from round 1 still points at psi_0.
  auto psi2 = AdvantageModel::Train(Ptrs(segments), {}, o, &*psi1, nullptr);
  ASSERT_TRUE(psi2.ok());
  EXPECT_EQ(psi2->calibration()->source_sha256, psi0->sha256());
}

TEST(Calibration, ModelFileWithAMalformedCalibrationDoesNotLoad) {
  AdvantageModel m = Shared().advantage;
  const std::string path = TempPath("badcalibration.hlm");
  ASSERT_TRUE(m.Save(path, {}).ok());
  auto file = ReadModelFile(path, "advantage");
  ASSERT_TRUE(file.ok());
  file->header["calibration"]["tasks"][0]["tau_a"] = "low";
  ASSERT_TRUE(WriteModelFile(path, *file).ok());
  auto back = AdvantageModel::Load(path);
  ASSERT_FALSE(back.ok());
  EXPECT_NE(back.status().message().find("calibration: tasks[0].tau_a: expected a finite number"),
            std::string::npos)
      << back.status().message();
}

TEST(Calibration, FromJsonRefusesDuplicateTasksAndNonsense) {
  AdvantageCalibration c = *Shared().advantage.calibration();
  nlohmann::json j = c.ToJson();
  EXPECT_TRUE(AdvantageCalibration::FromJson(j).ok());
  j["tasks"].push_back(j["tasks"][0]);
  EXPECT_FALSE(AdvantageCalibration::FromJson(j).ok());
  EXPECT_FALSE(AdvantageCalibration::FromJson(nlohmann::json::array()).ok());
  nlohmann::json no_tasks = c.ToJson();
  no_tasks["tasks"] = nlohmann::json::array();
  EXPECT_FALSE(AdvantageCalibration::FromJson(no_tasks).ok());
}

TEST(Calibration, TaskWithNoEpisodeLongerThanKIsAnError) {
  auto c = CalibrateAdvantage(Shared().advantage, Ptrs(Shared().train), 100000, 0.3);
  ASSERT_FALSE(c.ok());
  EXPECT_NE(c.status().message().find("no base episode longer than K = 100000"), std::string::npos)
      << c.status().message();
}

// kappa_r used to be one cutoff over the base scores of all tasks pooled.
TEST(ReferencePolicy, KappaIsTheCutoffOfEachTasksOwnBaseScores) {
  const std::vector<EpisodeData> eps = TwoTasks();
  PolicyTrainOptions o;
  auto policy = ReferencePolicy::Train(Ptrs(eps), {}, &Shared().advantage, o, nullptr);
  ASSERT_TRUE(policy.ok()) << policy.status().ToString();
  const auto& kappas = policy->label_stats().kappa_by_task;
  ASSERT_EQ(kappas.size(), 2u);
  for (const auto& [task, kappa] : kappas) {
    std::vector<double> pooled;
    for (const EpisodeData& e : eps) {
      if (e.meta.task != task) continue;
      const auto a = ByHand(Shared().advantage, e, 50);
      pooled.insert(pooled.end(), a.begin(), a.end());
    }
    EXPECT_EQ(kappa, TopEtaByHand(pooled, 0.3)) << task;
  }
}

}  // namespace
}  // namespace hilumi::models
