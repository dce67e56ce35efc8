#include "hilumi/sim/episodes.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>

#include "hilumi/sim/scripted_operator.h"
#include "hilumi/sim/world.h"

namespace hilumi::sim {
namespace {

TEST(Demonstrations, ScriptedOperatorCompletesBaseScenes) {
  DemoOptions options;
  for (uint64_t i = 0; i < 10; ++i) {
    auto e =
        RecordDemonstration(EpisodeSeed(1, i, SeedSalt::kDemos), options, "d" + std::to_string(i));
    ASSERT_TRUE(e.ok()) << e.status().ToString();
    EXPECT_FALSE(e->meta.truncated) << "scene " << i << " took " << e->size() << " frames";
    EXPECT_GT(e->size(), 60u);  // longer than the advantage horizon K = 50
    EXPECT_LT(e->size(), 400u);
  }
}

TEST(Demonstrations, ActionIsTheNextPose) {
  auto e = RecordDemonstration(5, {}, "a");
  ASSERT_TRUE(e.ok());
  for (size_t t = 0; t + 1 < e->size(); ++t) EXPECT_EQ(e->action[t], e->qpos[t + 1]);
  EXPECT_EQ(e->action.back(), e->qpos.back());
}

TEST(Demonstrations, SameSeedSameEpisode) {
  auto a = RecordDemonstration(9, {}, "x");
  auto b = RecordDemonstration(9, {}, "x");
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_EQ(a->qpos, b->qpos);
  EXPECT_EQ(a->third, b->third);
  auto c = RecordDemonstration(10, {}, "x");
  EXPECT_NE(a->qpos, c->qpos);
}

// The demonstration of scene S is what ScriptedOperator seeded with S does there, whatever
// seed the options carry; so two scenes' hands lean differently. Scene seeds as `sim demos`
// and `hilumi demo` draw them (EpisodeSeed).
TEST(Demonstrations, TheOperatorOfASceneIsSeededByTheScene) {
  const uint64_t scene = EpisodeSeed(1, 0, SeedSalt::kDemos);
  DemoOptions options;
  options.operator_options.seed = 12345;  // not used
  auto e = RecordDemonstration(scene, options, "x");
  ASSERT_TRUE(e.ok());
  World world;
  world.Reset(scene, {});
  ScriptedOperator human({options.operator_options.noise, options.operator_options.skill, scene});
  for (size_t t = 0; t + 1 < e->size() && t < 40; ++t) {
    ASSERT_TRUE(world.Step(human.NextAction(world.state())).ok());
    ASSERT_EQ(world.Pose(), e->action[t]) << "frame " << t;
  }
  auto other = RecordDemonstration(EpisodeSeed(1, 1, SeedSalt::kDemos), options, "y");
  ASSERT_TRUE(other.ok());
  // How far the hand leans from upright (independent of its yaw), frames 0..29: identical in
  // every scene when one seed served all scenes; with per-scene seeds the roll part differs.
  auto lean = [](const dataset::PoseVector& p) {
    const Eigen::Vector3d z =
        Eigen::Quaterniond(p[3], p[4], p[5], p[6]).normalized().toRotationMatrix().col(2);
    return std::hypot(z.x(), z.y());
  };
  double most = 0;
  for (size_t t = 0; t < 30; ++t) {
    most = std::max(most, std::abs(lean(e->qpos[t]) - lean(other->qpos[t])));
  }
  EXPECT_GT(most, 1e-3);
}

TEST(Demonstrations, OperatorRecoversFromADrop) {
  DemoOptions options;
  options.situations.drop = true;
  int recovered = 0;
  for (uint64_t i = 0; i < 5; ++i) {
    auto e = RecordDemonstration(100 + i, options, "drop");
    ASSERT_TRUE(e.ok());
    recovered += e->meta.truncated ? 0 : 1;
  }
  EXPECT_EQ(recovered, 5);
}

TEST(Demonstrations, RejectsBadOperatorOptions) {
  DemoOptions options;
  options.operator_options.noise = 1.5;
  EXPECT_FALSE(RecordDemonstration(1, options, "x").ok());
}

TEST(ClosedLoop, PolicyThatHoldsStillMakesNoProgress) {
  EvalOptions options;
  options.episodes = 2;
  options.execute_steps = 1;
  ChunkPolicy policy = [](const SimObservation& obs) -> Result<std::vector<dataset::PoseVector>> {
    return std::vector<dataset::PoseVector>(1, obs.qpos);
  };
  options.max_frames = 30;
  auto report = EvaluatePolicy(policy, options);
  ASSERT_TRUE(report.ok());
  EXPECT_EQ(report->episodes.size(), 2u);
  EXPECT_DOUBLE_EQ(report->success_rate, 0.0);
  EXPECT_DOUBLE_EQ(report->mean_progress, 0.0);
}

TEST(ClosedLoop, ShortChunkIsAnError) {
  EvalOptions options;
  options.episodes = 1;
  ChunkPolicy policy = [](const SimObservation& obs) -> Result<std::vector<dataset::PoseVector>> {
    return std::vector<dataset::PoseVector>(3, obs.qpos);
  };
  EXPECT_FALSE(EvaluatePolicy(policy, options).ok());
}

}  // namespace
}  // namespace hilumi::sim

namespace hilumi::sim {
namespace {

TEST(Segments, RecordFromTheTriggerUntilTheSubtaskIsDone) {
  SegmentSpec spec;
  spec.start_frame = 10;  // during the pick subtask
  spec.stream = dataset::EpisodeStream::kAdvantage;
  spec.round = 2;
  spec.trigger = {"advantage", 0.05, 0.2, 10};
  auto seg = RecordSegment(3, {}, spec, "seg");
  ASSERT_TRUE(seg.ok()) << seg.status().ToString();
  EXPECT_EQ(seg->frame_id.front(), 10);
  EXPECT_FALSE(seg->meta.truncated);
  EXPECT_EQ(seg->meta.stream, dataset::EpisodeStream::kAdvantage);
  EXPECT_EQ(seg->meta.round, 2);
  EXPECT_EQ(seg->meta.trigger.kind, "advantage");
  // Shorter than the whole demonstration: it stops when the cube is lifted.
  auto full = RecordDemonstration(3, {}, "full");
  EXPECT_LT(seg->size() + 10, full->size());
}

TEST(Segments, BaseStreamIsRefused) {
  SegmentSpec spec;
  spec.stream = dataset::EpisodeStream::kBase;
  EXPECT_FALSE(RecordSegment(3, {}, spec, "x").ok());
}

TEST(Segments, TriggerAfterTheTaskEndedIsAnError) {
  SegmentSpec spec;
  spec.start_frame = 5000;
  EXPECT_EQ(RecordSegment(3, {}, spec, "x").status().code(), StatusCode::kFailedPrecondition);
}

}  // namespace
}  // namespace hilumi::sim

namespace hilumi::sim {
namespace {

TEST(Segments, TriggerJustBeforeTaskCompletionStillRecords) {
  auto done_at = TaskCompletionFrame(8, {});
  ASSERT_TRUE(done_at.ok());
  SegmentSpec spec;
  spec.start_frame = *done_at - 1;
  auto seg = RecordSegment(8, {}, spec, "late");
  ASSERT_TRUE(seg.ok()) << seg.status().ToString();
  EXPECT_EQ(seg->frame_id.front(), *done_at - 1);
  spec.start_frame = *done_at;
  EXPECT_FALSE(RecordSegment(8, {}, spec, "too-late").ok());
}

}  // namespace
}  // namespace hilumi::sim
