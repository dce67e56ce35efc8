#include "hilumi/sim/world.h"

#include <gtest/gtest.h>

#include <cmath>
#include <map>
#include <numbers>
#include <string>

#include "hilumi/sim/episodes.h"
#include "hilumi/sim/renderer.h"
#include "hilumi/sim/scripted_operator.h"

namespace hilumi::sim {
namespace {

dataset::PoseVector PoseAt(const Eigen::Vector3d& p, double yaw, double open) {
  const Eigen::Quaterniond q(Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()));
  return {float(p.x()), float(p.y()), float(p.z()), float(q.w()),
          float(q.x()), float(q.y()), float(q.z()), float(open)};
}

// Drives the gripper to `p` with opening `open`, in as many steps as the limits need.
void MoveTo(World& w, const Eigen::Vector3d& p, double yaw, double open) {
  for (int i = 0; i < 60; ++i) ASSERT_TRUE(w.Step(PoseAt(p, yaw, open)).ok());
}

TEST(World, SameSeedSameScene) {
  World a, b;
  a.Reset(42, {});
  b.Reset(42, {});
  EXPECT_EQ(a.state().blocks[0].center, b.state().blocks[0].center);
  EXPECT_EQ(a.state().gripper_position, b.state().gripper_position);
  b.Reset(43, {});
  EXPECT_NE(a.state().blocks[0].center, b.state().blocks[0].center);
}

TEST(World, PerturbedStartsLeaveTheBaseRegion) {
  for (uint64_t seed = 0; seed < 50; ++seed) {
    World w;
    w.Reset(seed, Situations{.perturbed_start = true});
    EXPECT_GT(w.state().blocks[0].center.y(), 0.1) << seed;
    w.Reset(seed, {});
    EXPECT_LT(w.state().blocks[0].center.y(), 0.07) << seed;
  }
}

TEST(World, HandPickAndStackCompletesBothSubtasks) {
  World w;
  w.Reset(7, {});
  const Block red = w.state().blocks[0];
  const Block blue = w.state().blocks[1];
  MoveTo(w, red.center + Eigen::Vector3d(0, 0, 0.06), red.yaw, 1.0);
  MoveTo(w, red.center, red.yaw, 1.0);
  EXPECT_EQ(w.CurrentSubtask(), Subtask::kPick);
  MoveTo(w, red.center, red.yaw, 0.0);
  ASSERT_EQ(w.state().held, 0);
  MoveTo(w, red.center + Eigen::Vector3d(0, 0, 0.08), red.yaw, 0.0);
  EXPECT_TRUE(w.state().pick_done);
  EXPECT_EQ(w.CurrentSubtask(), Subtask::kStack);
  EXPECT_DOUBLE_EQ(w.ProgressScore(), 0.5);
  const Eigen::Vector3d above_blue(blue.center.x(), blue.center.y(), 0.10);
  MoveTo(w, above_blue, blue.yaw, 0.0);
  MoveTo(w, {blue.center.x(), blue.center.y(), kTargetSize + kCubeSize / 2}, blue.yaw, 0.0);
  MoveTo(w, {blue.center.x(), blue.center.y(), kTargetSize + kCubeSize / 2}, blue.yaw, 1.0);
  EXPECT_TRUE(w.Success());
  EXPECT_EQ(w.CurrentSubtask(), Subtask::kDone);
  EXPECT_DOUBLE_EQ(w.ProgressScore(), 1.0);
}

TEST(World, MisalignedGripperDoesNotGrasp) {
  World w;
  w.Reset(7, {});
  const Block red = w.state().blocks[0];
  const double off = red.yaw + std::numbers::pi / 4;  // 45 degrees off every face
  MoveTo(w, red.center + Eigen::Vector3d(0, 0, 0.06), off, 1.0);
  MoveTo(w, red.center, off, 1.0);
  MoveTo(w, red.center, off, 0.0);
  EXPECT_EQ(w.state().held, -1);
}

TEST(World, ReleasedAwayFromTargetFallsToTable) {
  World w;
  w.Reset(7, {});
  const Block red = w.state().blocks[0];
  MoveTo(w, red.center + Eigen::Vector3d(0, 0, 0.06), red.yaw, 1.0);
  MoveTo(w, red.center, red.yaw, 1.0);
  MoveTo(w, red.center, red.yaw, 0.0);
  MoveTo(w, red.center + Eigen::Vector3d(0, 0.05, 0.10), red.yaw, 0.0);
  MoveTo(w, red.center + Eigen::Vector3d(0, 0.05, 0.10), red.yaw, 1.0);
  EXPECT_EQ(w.state().held, -1);
  EXPECT_NEAR(w.state().blocks[0].center.z(), kCubeSize / 2, 1e-12);
  EXPECT_FALSE(w.Success());
  EXPECT_DOUBLE_EQ(w.ProgressScore(), 0.5);  // the pick stays done
}

TEST(World, StepIsLimitedPerFrame) {
  World w;
  w.Reset(1, {});
  const Eigen::Vector3d start = w.state().gripper_position;
  ASSERT_TRUE(w.Step(PoseAt(start + Eigen::Vector3d(0.2, 0, 0), 0, 1)).ok());
  EXPECT_NEAR((w.state().gripper_position - start).norm(), World::kMaxStepM, 1e-9);
}

TEST(World, RejectsBadCommands) {
  World w;
  w.Reset(1, {});
  dataset::PoseVector bad = PoseAt({0, 0, 0.1}, 0, 1);
  bad[3] = 0.5f;
  EXPECT_FALSE(w.Step(bad).ok());
  bad = PoseAt({0, 0, 0.1}, 0, 1);
  bad[0] = std::numeric_limits<float>::quiet_NaN();
  EXPECT_FALSE(w.Step(bad).ok());
}

TEST(World, GripperCommandOutsideTheUnitIntervalIsRefusedNotClamped) {
  World w;
  w.Reset(1, {});
  auto st = w.Step(PoseAt({0, 0, 0.1}, 0, 7));
  ASSERT_FALSE(st.ok());
  EXPECT_NE(st.message().find("gripper is 7"), std::string::npos) << st.message();
  EXPECT_EQ(w.state().frame, 0);
}

TEST(Situations, ParsesNamesAndRejectsUnknown) {
  EXPECT_FALSE(ParseSituations("base")->any());
  auto s = ParseSituations("distractor,drop");
  ASSERT_TRUE(s.ok());
  EXPECT_TRUE(s->distractor && s->drop && !s->perturbed_start);
  EXPECT_EQ(SituationsName(*ParseSituations("ood")), "perturbed,distractor,drop");
  EXPECT_FALSE(ParseSituations("lava").ok());
}

// 30,000 scenes at ood_share 0.4: each scene is base or has exactly one situation; the
// counts are within 4 standard deviations of 0.6 base and 0.4 / 3 per situation; the same
// seed gives the same draw.
TEST(Situations, AFleetSceneIsBaseOrOffBaseInExactlyOneWay) {
  constexpr int kScenes = 30000;
  std::map<std::string, int> count;
  for (uint64_t i = 0; i < kScenes; ++i) {
    const uint64_t seed = EpisodeSeed(9, i, SeedSalt::kEval);
    const Situations s = DrawSceneSituations(seed, 0.4);
    ASSERT_LE(int{s.perturbed_start} + int{s.distractor} + int{s.drop}, 1);
    ++count[SituationsName(s)];
    ASSERT_EQ(SituationsName(DrawSceneSituations(seed, 0.4)), SituationsName(s));
  }
  const auto near = [](int n, double p) {
    return std::abs(n - kScenes * p) <= 4 * std::sqrt(kScenes * p * (1 - p));
  };
  EXPECT_TRUE(near(count["base"], 0.6)) << count["base"];
  for (const char* name : {"perturbed", "distractor", "drop"}) {
    EXPECT_TRUE(near(count[name], 0.4 / 3)) << name << " " << count[name];
  }
  EXPECT_EQ(count.size(), 4u);
  for (uint64_t i = 0; i < 100; ++i) {
    EXPECT_FALSE(DrawSceneSituations(i, 0.0).any());
    EXPECT_TRUE(DrawSceneSituations(i, 1.0).any());
  }
}

TEST(Renderer, ViewsAre224AndSeeTheCubes) {
  World w;
  w.Reset(3, {});
  Renderer r;
  const cv::Mat third = r.RenderThird(w.state());
  const cv::Mat wrist = r.RenderWrist(w.state());
  ASSERT_EQ(third.size(), cv::Size(224, 224));
  ASSERT_EQ(wrist.size(), cv::Size(224, 224));
  // Red pixels (B, G low, R high) exist in the third-person view.
  int red = 0;
  for (int y = 0; y < third.rows; ++y) {
    for (int x = 0; x < third.cols; ++x) {
      const auto px = third.at<cv::Vec3b>(y, x);
      red += px[2] > 120 && px[1] < 80 && px[0] < 80;
    }
  }
  EXPECT_GT(red, 30);
}

TEST(Renderer, WristViewFollowsTheGripper) {
  World w;
  w.Reset(3, {});
  Renderer r;
  const cv::Mat before = r.RenderWrist(w.state());
  const Eigen::Vector3d p = w.state().gripper_position + Eigen::Vector3d(0.02, 0, 0);
  ASSERT_TRUE(w.Step(PoseAt(p, 0.1, 1.0)).ok());
  const cv::Mat after = r.RenderWrist(w.state());
  EXPECT_GT(cv::norm(before, after, cv::NORM_L1), 1000.0);
}

}  // namespace
}  // namespace hilumi::sim
