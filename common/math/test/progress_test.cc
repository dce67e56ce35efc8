#include "hilumi/math/progress.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <map>
#include <tuple>
#include <vector>

namespace hilumi::math {
namespace {

TEST(ProgressTest, BaseTargetsRunFromZeroToOne) {
  auto z = BaseProgressTargets(5);
  ASSERT_TRUE(z.ok());
  EXPECT_EQ(*z, (std::vector<double>{0.0, 0.25, 0.5, 0.75, 1.0}));
}

TEST(ProgressTest, SegmentTargetsSpanLengthOverMeanBaseLength) {
  // L = 11, Lbar0 = 44: z_t = t/10 * 11/44 = t/40, ending at 0.25 = 11/44.
  auto z = SegmentProgressTargets(11, 44.0);
  ASSERT_TRUE(z.ok());
  EXPECT_DOUBLE_EQ(z->front(), 0.0);
  EXPECT_DOUBLE_EQ((*z)[4], 0.1);
  EXPECT_DOUBLE_EQ(z->back(), 0.25);
}

TEST(ProgressTest, MeanBaseLength) {
  std::vector<size_t> lengths = {100, 200, 300};
  EXPECT_DOUBLE_EQ(*MeanBaseLength(lengths), 200.0);
}

TEST(ProgressTest, RejectsDegenerateInputs) {
  EXPECT_FALSE(BaseProgressTargets(1).ok());
  EXPECT_FALSE(BaseProgressTargets(0).ok());
  EXPECT_FALSE(SegmentProgressTargets(1, 10.0).ok());
  EXPECT_FALSE(SegmentProgressTargets(10, 0.0).ok());
  EXPECT_FALSE(MeanBaseLength(std::vector<size_t>{}).ok());
  auto bad = MeanBaseLength(std::vector<size_t>{10, 1});
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("base lengths[1]"), std::string::npos);
}

TEST(ProgressPairSamplerTest, DrawsDistinctFramesWithSignedTargets) {
  auto sampler = ProgressPairSampler::Create({*BaseProgressTargets(4)}, 42);
  ASSERT_TRUE(sampler.ok());
  std::map<std::pair<size_t, size_t>, int> counts;
  for (int i = 0; i < 12000; ++i) {
    ProgressPair p = sampler->Draw();
    ASSERT_NE(p.u, p.v);
    EXPECT_DOUBLE_EQ(p.target, (static_cast<double>(p.v) - static_cast<double>(p.u)) / 3.0);
    ++counts[{p.u, p.v}];
  }
  // 12 ordered pairs, each ~1000 times when uniform.
  EXPECT_EQ(counts.size(), 12u);
  for (const auto& [pair, n] : counts) {
    EXPECT_GT(n, 850);
    EXPECT_LT(n, 1150);
  }
}

TEST(ProgressPairSamplerTest, PicksEpisodesInProportionToTheirLength) {
  // Episodes of 2 and 6 frames: 2/8 and 6/8 of the draws; within each, uniform ordered pairs.
  auto sampler =
      ProgressPairSampler::Create({*BaseProgressTargets(2), *SegmentProgressTargets(6, 12.0)}, 7);
  ASSERT_TRUE(sampler.ok());
  EXPECT_EQ(sampler->frames(), 8u);
  std::map<std::pair<size_t, size_t>, int> second;
  int first = 0;
  const int draws = 40000;
  for (int i = 0; i < draws; ++i) {
    const ProgressPair p = sampler->Draw();
    ASSERT_NE(p.u, p.v);
    if (p.episode == 0) {
      ++first;
      EXPECT_DOUBLE_EQ(p.target, p.v == 1 ? 1.0 : -1.0);
    } else {
      ASSERT_EQ(p.episode, 1u);
      ASSERT_LT(std::max(p.u, p.v), 6u);
      // z_t = t / 5 * 6 / 12 = t / 10.
      EXPECT_NEAR(p.target, (static_cast<double>(p.v) - static_cast<double>(p.u)) / 10.0, 1e-15);
      ++second[{p.u, p.v}];
    }
  }
  EXPECT_NEAR(static_cast<double>(first) / draws, 0.25, 0.01);
  EXPECT_EQ(second.size(), 30u);  // 6 x 5 ordered pairs, each about 1000 times
  for (const auto& [pair, n] : second) {
    EXPECT_GT(n, 850);
    EXPECT_LT(n, 1150);
  }
}

TEST(ProgressPairSamplerTest, SameSeedSameDraws) {
  auto a = ProgressPairSampler::Create({*BaseProgressTargets(9), *BaseProgressTargets(4)}, 3);
  auto b = ProgressPairSampler::Create({*BaseProgressTargets(9), *BaseProgressTargets(4)}, 3);
  for (int i = 0; i < 100; ++i) {
    const ProgressPair x = a->Draw(), y = b->Draw();
    EXPECT_EQ(std::tie(x.episode, x.u, x.v), std::tie(y.episode, y.u, y.v));
  }
}

TEST(ProgressPairSamplerTest, NeedsEpisodesOfTwoFrames) {
  EXPECT_FALSE(ProgressPairSampler::Create({{0.0}}, 1).ok());
  EXPECT_FALSE(ProgressPairSampler::Create({}, 1).ok());
  auto bad = ProgressPairSampler::Create({{0.0, 1.0}, {0.0}}, 1);
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("episode 1"), std::string::npos);
}

}  // namespace
}  // namespace hilumi::math
