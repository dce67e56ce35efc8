#include "hilumi/math/advantage.h"

#include <gtest/gtest.h>

#include <cmath>
#include <vector>

namespace hilumi::math {
namespace {

TEST(TopFractionCutoffTest, ThirtyPercentOfTenIsTheThirdLargest) {
  std::vector<double> s = {0.1, 0.9, 0.5, 0.3, 0.7, 0.2, 0.8, 0.4, 0.6, 0.0};
  EXPECT_DOUBLE_EQ(*TopFractionCutoff(s, 0.3), 0.7);
}

TEST(TopFractionCutoffTest, RoundsUpFractionalCounts) {
  // eta * n = 0.3 * 5 = 1.5 -> k = 2 -> second largest.
  std::vector<double> s = {5, 4, 3, 2, 1};
  EXPECT_DOUBLE_EQ(*TopFractionCutoff(s, 0.3), 4);
}

TEST(TopFractionCutoffTest, AtLeastOneScoreIsSelected) {
  std::vector<double> s = {1, 2, 3};
  EXPECT_DOUBLE_EQ(*TopFractionCutoff(s, 0.01), 3);
  EXPECT_DOUBLE_EQ(*TopFractionCutoff(s, 1.0), 1);
}

TEST(TopFractionCutoffTest, RejectsBadEtaEmptyAndNan) {
  std::vector<double> s = {1, 2};
  EXPECT_FALSE(TopFractionCutoff(s, 0.0).ok());
  EXPECT_FALSE(TopFractionCutoff(s, 1.5).ok());
  EXPECT_FALSE(TopFractionCutoff(std::vector<double>{}, 0.3).ok());
  EXPECT_FALSE(TopFractionCutoff(std::vector<double>{1, NAN}, 0.3).ok());
}

TEST(AdvantageThresholdTest, IsHalfOfKappaAndTriggerIsStrict) {
  EXPECT_DOUBLE_EQ(AdvantageThreshold(0.4), 0.2);
  EXPECT_TRUE(AdvantageTriggered(0.19, 0.2));
  EXPECT_FALSE(AdvantageTriggered(0.2, 0.2));
}

TEST(LabelBaseEpisodesTest, TopFractionPositiveAndUnscoredInheritLast) {
  // K = 2. Episode 0: L = 5, 3 scores. Episode 1: L = 4, 2 scores. Pooled 5
  // scores {0.1,0.5,0.9,0.3,0.7}; eta = 0.4 -> k = 2 -> kappa = 0.7.
  std::vector<BaseEpisodeScores> eps = {{5, {0.1, 0.5, 0.9}}, {4, {0.3, 0.7}}};
  auto labels = LabelBaseEpisodes(eps, 2, 0.4, UnscoredFrames::kInheritLast);
  ASSERT_TRUE(labels.ok()) << labels.status().ToString();
  EXPECT_DOUBLE_EQ(labels->kappa, 0.7);
  using L = AcbcLabel;
  EXPECT_EQ(labels->labels[0],
            (std::vector<L>{L::kNegative, L::kNegative, L::kPositive, L::kPositive, L::kPositive}));
  EXPECT_EQ(labels->labels[1],
            (std::vector<L>{L::kNegative, L::kPositive, L::kPositive, L::kPositive}));
  EXPECT_EQ(labels->positives, 6u);
  EXPECT_EQ(labels->negatives, 3u);
  EXPECT_EQ(labels->dropped, 0u);
}

TEST(LabelBaseEpisodesTest, DropPolicyLeavesTailUnlabelled) {
  std::vector<BaseEpisodeScores> eps = {{4, {0.2, 0.8}}};
  auto labels = LabelBaseEpisodes(eps, 2, 0.5, UnscoredFrames::kDrop);
  ASSERT_TRUE(labels.ok());
  using L = AcbcLabel;
  EXPECT_EQ(labels->labels[0],
            (std::vector<L>{L::kNegative, L::kPositive, L::kDropped, L::kDropped}));
  EXPECT_EQ(labels->dropped, 2u);
}

TEST(LabelBaseEpisodesTest, TiesWithKappaAreAllPositive) {
  std::vector<BaseEpisodeScores> eps = {{5, {0.5, 0.5, 0.5, 0.5}}};
  auto labels = LabelBaseEpisodes(eps, 1, 0.3);
  ASSERT_TRUE(labels.ok());
  EXPECT_EQ(labels->positives, 5u);
}

TEST(LabelBaseEpisodesTest, RejectsWrongScoreCountAndTooShortEpisodes) {
  std::vector<BaseEpisodeScores> wrong = {{5, {0.1}}};
  auto r = LabelBaseEpisodes(wrong, 2);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("episodes[0]"), std::string::npos);
  std::vector<BaseEpisodeScores> short_ep = {{5, {0.1, 0.2, 0.3}}, {2, {}}};
  EXPECT_FALSE(LabelBaseEpisodes(short_ep, 2).ok());
  EXPECT_TRUE(LabelBaseEpisodes(short_ep, 2, 0.3, UnscoredFrames::kDrop).ok());
}

TEST(TagPromptTest, AppendsTag) {
  EXPECT_EQ(TagPrompt("stack the cube", true), "stack the cube Advantage: positive");
  EXPECT_EQ(TagPrompt("stack the cube", false), "stack the cube Advantage: negative");
}

}  // namespace
}  // namespace hilumi::math
