#include "hilumi/stations/detectors.h"

#include <gtest/gtest.h>

namespace hilumi::stations {
namespace {

math::Action Pose(double x) {
  math::Action a;
  a.position = Eigen::Vector3d(x, 0.1, 0.2);
  a.gripper = 0.5;
  return a;
}

math::Chunk Shifted(const math::Chunk& c, double dx) {
  math::Chunk out = c;
  for (math::Action& a : out) a.position.x() += dx;
  return out;
}

PolicyDetector::Options Small() {
  PolicyDetector::Options o;
  o.stride = 5;
  o.chunk_length = 3;
  o.samples = 2;
  o.tau_p = 0.05;
  return o;
}

TEST(PolicyDetector, TheHumanChunkOfAProbeAtTIsThePosesOfFramesTPlus1ToTPlusT) {
  PolicyDetector d(Small());
  EXPECT_FALSE(d.Open(3));  // not on the stride
  ASSERT_TRUE(d.Open(5));
  // Poses of frames 5..9; H_5 must be frames 6, 7, 8.
  for (uint64_t t = 5; t <= 9; ++t) d.OnPose(t, Pose(0.01 * t));
  const math::Chunk human = {Pose(0.06), Pose(0.07), Pose(0.08)};
  const std::vector<math::Chunk> samples = {Shifted(human, 0.02), Shifted(human, -0.03)};
  d.OnSamples(5, samples);
  const auto verdicts = d.TakeVerdicts();
  ASSERT_EQ(verdicts.size(), 1u);
  auto want = math::EnergyScore(samples, human);
  ASSERT_TRUE(want.ok());
  EXPECT_EQ(verdicts[0].frame, 5u);
  EXPECT_DOUBLE_EQ(verdicts[0].energy_score, want->energy_score);
  EXPECT_EQ(verdicts[0].triggered, want->energy_score > 0.05);
  EXPECT_EQ(d.open(), 0u);
}

TEST(PolicyDetector, SamplesThatComeFirstWaitForTheHumanChunk) {
  PolicyDetector d(Small());
  ASSERT_TRUE(d.Open(0));
  d.OnPose(0, Pose(0));
  const math::Chunk human = {Pose(0.5), Pose(0.5), Pose(0.5)};
  d.OnSamples(0, std::vector<math::Chunk>{human, human});
  d.OnPose(1, Pose(0.5));
  d.OnPose(2, Pose(0.5));
  EXPECT_TRUE(d.TakeVerdicts().empty());  // H_0 needs frame 3 too
  d.OnPose(3, Pose(0.5));
  const auto v = d.TakeVerdicts();
  ASSERT_EQ(v.size(), 1u);
  EXPECT_DOUBLE_EQ(v[0].energy_score, 0.0);  // every sample equals the human chunk
  EXPECT_FALSE(v[0].triggered);
}

TEST(PolicyDetector, FailedOrMisshapenRepliesDropTheProbeAndAreCounted) {
  PolicyDetector d(Small());
  ASSERT_TRUE(d.Open(0));
  d.OnSamples(0, UnavailableError("no server"));
  EXPECT_EQ(d.failed(), 1u);
  EXPECT_EQ(d.open(), 0u);
  ASSERT_TRUE(d.Open(5));
  d.OnSamples(5, std::vector<math::Chunk>{{Pose(0)}});  // one chunk of one action
  EXPECT_EQ(d.bad_replies(), 1u);
  EXPECT_EQ(d.open(), 0u);
}

TEST(PolicyDetector, AtMostMaxOpenProbesAndResetDropsThem) {
  PolicyDetector::Options o = Small();
  o.max_open = 2;
  PolicyDetector d(o);
  EXPECT_TRUE(d.Open(0));
  EXPECT_TRUE(d.Open(5));
  EXPECT_FALSE(d.Open(10));
  d.Reset();
  EXPECT_EQ(d.open(), 0u);
  d.OnSamples(0, std::vector<math::Chunk>{});  // a late reply for a dropped probe: ignored
  EXPECT_EQ(d.bad_replies(), 0u);
}

TEST(PolicyDetector, AProbeThatMissedAPoseIsDroppedSoProbesNeverPileUp) {
  PolicyDetector::Options o = Small();
  o.max_open = 2;
  PolicyDetector d(o);
  ASSERT_TRUE(d.Open(0));
  d.OnPose(1, Pose(0.01));
  // Frames 2..9 never reach the detector (the station was recording), then poses resume.
  d.OnPose(10, Pose(0.1));
  EXPECT_EQ(d.open(), 0u);
  EXPECT_EQ(d.gaps(), 1u);
  // Over many such gaps the detector keeps opening probes.
  for (uint64_t t = 10; t < 200; t += 10) {
    EXPECT_TRUE(d.Open(t)) << t;
    d.OnPose(t + 1, Pose(0));
    d.OnPose(t + 9, Pose(0));  // skips t+2..t+8
  }
  EXPECT_LE(d.open(), 1u);
}

TEST(AdvantageDetector, AsksAtStrideMultiplesFromKWithTheObservationKFramesBack) {
  AdvantageDetector d({/*stride=*/10, /*horizon_k=*/25, /*tau_a=*/0.1});
  std::vector<std::pair<uint64_t, uint64_t>> asked;  // (t, frame of o_{t-K})
  size_t most_kept = 0;
  for (uint64_t t = 0; t < 100; ++t) {
    auto o = std::make_shared<msg::Observation>();
    o->id().frame(t);
    auto earlier = d.Offer(t, o);
    if (earlier) asked.emplace_back(t, earlier->id().frame());
    most_kept = std::max(most_kept, d.kept());
  }
  const std::vector<std::pair<uint64_t, uint64_t>> want = {{30, 5},  {40, 15}, {50, 25}, {60, 35},
                                                           {70, 45}, {80, 55}, {90, 65}};
  EXPECT_EQ(asked, want);
  EXPECT_LE(most_kept, 25u / 10u + 1u);
  EXPECT_TRUE(d.Triggered(0.05));
  EXPECT_FALSE(d.Triggered(0.1));
}

}  // namespace
}  // namespace hilumi::stations
