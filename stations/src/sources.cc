#include "hilumi/stations/sources.h"

#include <cmath>
#include <random>

#include "hilumi/dataset/hdf5_episode.h"
#include "hilumi/sim/episodes.h"
#include "hilumi/sim/renderer.h"
#include "hilumi/sim/scripted_operator.h"
#include "hilumi/sim/world.h"

namespace hilumi::stations {
namespace {

// Frames the operator stays after the cube is stacked before the scene ends.
constexpr int kFramesAfterSuccess = 10;

class SimSource final : public FrameSource {
 public:
  explicit SimSource(const SimSourceOptions& o) : options_(o) { NewScene(); }

  Result<CapturedFrame> Next() override {
    if (ended_) NewScene();
    CapturedFrame f;
    f.episode_start = first_;
    first_ = false;
    const sim::WorldState& s = world_.state();
    f.wrist = sim::EncodeJpeg(renderer_.RenderWrist(s), options_.jpeg_quality);
    f.third = sim::EncodeJpeg(renderer_.RenderThird(s), options_.jpeg_quality);
    f.pose = world_.Pose();
    const sim::Subtask before = world_.CurrentSubtask();
    HILUMI_RETURN_IF_ERROR(world_.Step(human_->NextAction(s)));
    // The operator marks a subtask done at the frame after which it is complete.
    f.subtask_done = static_cast<int>(world_.CurrentSubtask()) > static_cast<int>(before);
    if (world_.Success()) ++after_success_;
    if (after_success_ >= kFramesAfterSuccess ||
        world_.state().frame >= static_cast<int64_t>(options_.max_episode_frames)) {
      ended_ = true;
    }
    return f;
  }

  std::string Describe() const override {
    return "simulator (seed " + std::to_string(options_.seed) + ", ood share " +
           std::to_string(options_.ood_share) + ")";
  }

 private:
  void NewScene() {
    const uint64_t seed = sim::EpisodeSeed(options_.seed, scene_++, sim::SeedSalt::kEval);
    std::mt19937_64 rng(seed);
    sim::Situations situations;
    if (std::uniform_real_distribution<double>(0, 1)(rng) < options_.ood_share) {
      situations.perturbed_start = situations.distractor = situations.drop = true;
    }
    world_.Reset(seed, situations);
    sim::OperatorOptions op;
    op.noise = options_.noise;
    op.skill = options_.skill;
    op.seed = seed;
    human_ = std::make_unique<sim::ScriptedOperator>(op);
    after_success_ = 0;
    ended_ = false;
    first_ = true;
  }

  SimSourceOptions options_;
  sim::World world_;
  sim::Renderer renderer_;
  std::unique_ptr<sim::ScriptedOperator> human_;
  uint64_t scene_ = 0;
  int after_success_ = 0;
  bool ended_ = false, first_ = true;
};

class ReplaySource final : public FrameSource {
 public:
  ReplaySource(std::string path, dataset::Episode e) : path_(std::move(path)), e_(std::move(e)) {}
  Result<CapturedFrame> Next() override {
    CapturedFrame f;
    f.episode_start = t_ == 0;
    f.wrist = e_.wrist[t_];
    f.third = e_.third[t_];
    f.pose = e_.qpos[t_];
    f.subtask_done = t_ + 1 == e_.size();
    t_ = (t_ + 1) % e_.size();
    return f;
  }
  std::string Describe() const override {
    return "replay of " + path_ + " (" + std::to_string(e_.size()) + " frames)";
  }

 private:
  std::string path_;
  dataset::Episode e_;
  size_t t_ = 0;
};

}  // namespace

Status ValidateSimSourceOptions(const SimSourceOptions& o) {
  if (!(o.ood_share >= 0 && o.ood_share <= 1)) {
    return InvalidArgumentError("sim ood_share must be in [0, 1]");
  }
  sim::OperatorOptions op;
  op.noise = o.noise;
  op.skill = o.skill;
  HILUMI_RETURN_IF_ERROR(sim::ValidateOperatorOptions(op));
  if (o.jpeg_quality < 1 || o.jpeg_quality > 100) {
    return InvalidArgumentError("sim jpeg_quality must be 1..100");
  }
  if (o.max_episode_frames < 30)
    return InvalidArgumentError("sim max_episode_frames must be >= 30");
  return Status::Ok();
}

Result<std::unique_ptr<FrameSource>> MakeSimSource(const SimSourceOptions& options) {
  HILUMI_RETURN_IF_ERROR(ValidateSimSourceOptions(options));
  return std::unique_ptr<FrameSource>(new SimSource(options));
}

Result<std::unique_ptr<FrameSource>> MakeReplaySource(const std::string& path) {
  HILUMI_ASSIGN_OR_RETURN(dataset::Episode e, dataset::ReadEpisodeFile(path));
  if (e.size() < 2) return InvalidArgumentError(path + ": a replay needs at least 2 frames");
  return std::unique_ptr<FrameSource>(new ReplaySource(path, std::move(e)));
}

}  // namespace hilumi::stations
