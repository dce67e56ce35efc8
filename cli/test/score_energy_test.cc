#include "score_energy.h"

#include <gtest/gtest.h>

namespace hilumi::cli {
namespace {

using nlohmann::json;

json Identity(double x) { return json::array({x, 0, 0, 1, 0, 0, 0, 0}); }

TEST(ScoreEnergyTest, ComputesHandWorkedCase) {
  // Same as the math test: samples at x = 0 and 1, human at 2 -> ES = 1/sqrt(2).
  json in = {{"human", {Identity(2)}}, {"samples", {{Identity(0)}, {Identity(1)}}}};
  auto out = ScoreEnergy(in, 0.5, {});
  ASSERT_TRUE(out.ok()) << out.status().ToString();
  EXPECT_NEAR((*out)["energy_score"].get<double>(), 0.7071067811865476, 1e-15);
  EXPECT_TRUE((*out)["triggered"].get<bool>());
  EXPECT_EQ((*out)["n_samples"].get<int>(), 2);
}

TEST(ScoreEnergyTest, ErrorsNameTheField) {
  json missing = {{"human", {Identity(0)}}};
  EXPECT_NE(ScoreEnergy(missing, 1.2, {}).status().message().find("\"samples\""),
            std::string::npos);
  json bad_number = {{"human", {Identity(0)}},
                     {"samples", {{Identity(0)}, {json::array({0, 0, "x", 1, 0, 0, 0, 0})}}}};
  EXPECT_NE(ScoreEnergy(bad_number, 1.2, {}).status().message().find("samples[1][0][2]"),
            std::string::npos);
  json short_action = {{"human", {json::array({0, 0, 0})}}, {"samples", json::array()}};
  EXPECT_NE(ScoreEnergy(short_action, 1.2, {}).status().message().find("human[0]"),
            std::string::npos);
  json bad_quat = {{"human", {json::array({0, 0, 0, 2, 0, 0, 0, 0})}},
                   {"samples", {{Identity(0)}, {Identity(1)}}}};
  EXPECT_NE(ScoreEnergy(bad_quat, 1.2, {}).status().message().find("norm"), std::string::npos);
  json one_sample = {{"human", {Identity(0)}}, {"samples", {{Identity(0)}}}};
  EXPECT_NE(ScoreEnergy(one_sample, 1.2, {}).status().message().find("N >= 2"), std::string::npos);
}

TEST(ParseWeightsTest, ParsesThreeNumbersAndRejectsOthers) {
  auto w = ParseWeights("1,0.5,0");
  ASSERT_TRUE(w.ok());
  EXPECT_DOUBLE_EQ(w->position, 1.0);
  EXPECT_DOUBLE_EQ(w->rotation, 0.5);
  EXPECT_FALSE(ParseWeights("1,2").ok());
  EXPECT_FALSE(ParseWeights("1,2,3,4").ok());
  EXPECT_FALSE(ParseWeights("1,x,3").ok());
  EXPECT_FALSE(ParseWeights("-1,0,0").ok());
  // Above kMaxWeight a sound action could overflow the Energy Score.
  EXPECT_TRUE(ParseWeights("1e6,1e6,1e6").ok());
  const auto huge = ParseWeights("1,1e308,1");
  ASSERT_FALSE(huge.ok());
  EXPECT_NE(huge.status().message().find("lambda_R is 1e+308, expected a value in [0, 1e+06]"),
            std::string::npos)
      << huge.status().message();
}

}  // namespace
}  // namespace hilumi::cli
