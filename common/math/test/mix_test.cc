#include "hilumi/math/mix.h"

#include <gtest/gtest.h>

#include <vector>

namespace hilumi::math {
namespace {

TEST(MixSamplerTest, DrawsNewWithProbabilityAlphaAndUniformWithinSets) {
  auto mix = MixSampler::Create(4, 100, 0.5, 9);
  ASSERT_TRUE(mix.ok());
  int from_new = 0;
  std::vector<int> new_counts(4, 0);
  const int n = 40000;
  for (int i = 0; i < n; ++i) {
    MixDraw d = mix->Draw();
    if (d.source == MixSource::kNew) {
      ++from_new;
      ASSERT_LT(d.index, 4u);
      ++new_counts[d.index];
    } else {
      ASSERT_LT(d.index, 100u);
    }
  }
  // Binomial(40000, 0.5): sd = 100; allow 5 sd.
  EXPECT_NEAR(from_new, n / 2, 500);
  for (int c : new_counts) EXPECT_NEAR(c, from_new / 4, 400);
}

TEST(MixSamplerTest, SmallNewSetIsOversampledRelativeToItsSize) {
  // The point of Mix: 4 new samples get half the draws against 100 old ones.
  auto mix = MixSampler::Create(4, 100, 0.5, 1);
  int from_new = 0;
  for (int i = 0; i < 1000; ++i) from_new += mix->Draw().source == MixSource::kNew;
  EXPECT_GT(from_new, 400);
}

TEST(MixSamplerTest, AlphaOneNeverDrawsHistoryAndMayHaveNoHistory) {
  auto mix = MixSampler::Create(3, 0, 1.0, 2);
  ASSERT_TRUE(mix.ok());
  for (int i = 0; i < 100; ++i) EXPECT_EQ(mix->Draw().source, MixSource::kNew);
}

TEST(MixSamplerTest, RejectsEmptyChosenSetsAndBadAlpha) {
  EXPECT_FALSE(MixSampler::Create(0, 10, 0.5, 1).ok());
  EXPECT_FALSE(MixSampler::Create(10, 0, 0.5, 1).ok());
  EXPECT_FALSE(MixSampler::Create(10, 10, -0.1, 1).ok());
  EXPECT_FALSE(MixSampler::Create(10, 10, 1.1, 1).ok());
}

TEST(MixSamplerTest, IsDeterministicForASeed) {
  auto a = MixSampler::Create(10, 10, 0.5, 77);
  auto b = MixSampler::Create(10, 10, 0.5, 77);
  for (int i = 0; i < 100; ++i) {
    MixDraw x = a->Draw(), y = b->Draw();
    EXPECT_EQ(x.source, y.source);
    EXPECT_EQ(x.index, y.index);
  }
}

TEST(MixSamplerTest, DrawSourceFollowsAlpha) {
  auto mix = MixSampler::Create(3, 5, 0.25, 11);
  ASSERT_TRUE(mix.ok());
  int from_new = 0;
  for (int i = 0; i < 20000; ++i) from_new += mix->DrawSource() == MixSource::kNew;
  EXPECT_NEAR(from_new / 20000.0, 0.25, 0.015);
}

}  // namespace
}  // namespace hilumi::math
