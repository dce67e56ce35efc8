#include "hilumi/math/progress.h"

#include <gtest/gtest.h>

#include <map>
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
  auto sampler = ProgressPairSampler::Create(*BaseProgressTargets(4), 42);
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

TEST(ProgressPairSamplerTest, NeedsTwoFrames) {
  EXPECT_FALSE(ProgressPairSampler::Create({0.0}, 1).ok());
}

}  // namespace
}  // namespace hilumi::math
