#include "demo_report.h"

#include <gtest/gtest.h>

#include <cmath>
#include <string>

namespace hilumi::cli {
namespace {

// One round's row of a seed: HIL-UMI's evaluation, SFT's, and the stored frames per site.
nlohmann::json Row(uint32_t round, double hil_tps, double sft_tps, uint32_t site_a_policy) {
  const auto eval = [](double tps) {
    return nlohmann::json{
        {"tps", tps}, {"success", tps / 2}, {"base", {{"tps", tps}}}, {"ood", {{"tps", tps}}}};
  };
  nlohmann::json row = {{"round", round}, {"eval", eval(hil_tps)}};
  if (round > 0) {
    row["sft_eval"] = eval(sft_tps);
    row["advantage_frames"] = 10;
    row["policy_frames"] = 10;
    row["sites"] = {{"a", {{"advantage", 5}, {"policy", site_a_policy}}},
                    {"b", {{"advantage", 5}, {"policy", 10 - site_a_policy}}}};
  }
  return row;
}

nlohmann::json Report() {
  return {{"rounds", 1},         {"budget", 10},
          {"compare_sft", true}, {"eval_episodes", 4},
          {"sites", {"a", "b"}}, {"stations_per_site", 3},
          {"seconds", 1.0},      {"seeds", nlohmann::json::array()}};
}

TEST(DemoReport, TheSummaryIsTheMeanSampleSdAndRangeOverSeedsOfEachArm) {
  nlohmann::json report = Report();
  report["seeds"].push_back({{"seed", 1}, {"rounds", {Row(0, 0.5, 0, 5), Row(1, 0.6, 0.7, 5)}}});
  report["seeds"].push_back({{"seed", 2}, {"rounds", {Row(0, 0.7, 0, 5), Row(1, 0.8, 0.5, 5)}}});
  SummariseDemo(report);
  const auto& r1 = report["summary"]["rounds"][1];
  EXPECT_DOUBLE_EQ(r1["hil_tps"]["mean"].get<double>(), 0.7);
  EXPECT_NEAR(r1["hil_tps"]["sd"].get<double>(), std::sqrt(0.02), 1e-12);  // n - 1 = 1
  EXPECT_DOUBLE_EQ(r1["hil_tps"]["min"].get<double>(), 0.6);
  EXPECT_DOUBLE_EQ(r1["hil_tps"]["max"].get<double>(), 0.8);
  EXPECT_DOUBLE_EQ(r1["sft_tps"]["mean"].get<double>(), 0.6);
  EXPECT_DOUBLE_EQ(r1["sft_success"]["mean"].get<double>(), 0.3);
  EXPECT_EQ(r1["hil_tps"]["seeds"].get<int>(), 2);
  EXPECT_TRUE(r1["budgets_equal"].get<bool>());
  EXPECT_TRUE(report["summary"]["budgets_equal_every_round"].get<bool>());
  // Round 0 is theta_0, the same policy for both arms.
  EXPECT_DOUBLE_EQ(report["summary"]["rounds"][0]["sft_tps"]["mean"].get<double>(), 0.6);
}

TEST(DemoReport, UnequalSiteSharesOrAStreamShortOfBAreReportedAsUnequalBudgets) {
  nlohmann::json report = Report();
  report["seeds"].push_back({{"seed", 1}, {"rounds", {Row(0, 0.5, 0, 5), Row(1, 0.6, 0.7, 5)}}});
  SummariseDemo(report);
  EXPECT_TRUE(report["summary"]["rounds"][1]["budgets_equal"].get<bool>());
  report["seeds"][0]["rounds"][1] = Row(1, 0.6, 0.7, 7);  // site a 7 policy frames, site b 3
  SummariseDemo(report);
  EXPECT_FALSE(report["summary"]["rounds"][1]["budgets_equal"].get<bool>());
  EXPECT_FALSE(report["summary"]["budgets_equal_every_round"].get<bool>());
  report["seeds"][0]["rounds"][1] = Row(1, 0.6, 0.7, 5);
  report["seeds"][0]["rounds"][1]["policy_frames"] = 9;
  SummariseDemo(report);
  EXPECT_FALSE(report["summary"]["rounds"][1]["budgets_equal"].get<bool>());
}

TEST(DemoReport, AnIncompleteReportSaysWhichSeedFailedAndWhy) {
  nlohmann::json report = Report();
  report["seeds"].push_back({{"seed", 1}, {"rounds", {Row(0, 0.5, 0, 5), Row(1, 0.6, 0.7, 5)}}});
  SummariseDemo(report);
  EXPECT_EQ(DemoTable(report).find("INCOMPLETE"), std::string::npos);
  report["incomplete"] = {
      {"failed_seed", 2}, {"seeds_requested", 4}, {"error", "seed 2: round 1 timed out"}};
  const std::string table = DemoTable(report);
  EXPECT_NE(table.find("seeds: 1;"), std::string::npos) << table;
  EXPECT_NE(table.find("INCOMPLETE: seed 2 failed and is not in these figures: seed 2: round 1 "
                       "timed out; seeds 3..4 did not run"),
            std::string::npos)
      << table;
  EXPECT_NE(DemoHtml(report).find("INCOMPLETE: seed 2"), std::string::npos);
}

}  // namespace
}  // namespace hilumi::cli
