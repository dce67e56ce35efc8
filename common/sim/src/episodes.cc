#include "hilumi/sim/episodes.h"

#include <functional>

#include "hilumi/sim/renderer.h"

namespace hilumi::sim {

uint64_t EpisodeSeed(uint64_t base_seed, uint64_t index, SeedSalt salt) {
  // splitmix64 over (seed, index, salt): well-spread and reproducible.
  uint64_t z = base_seed * 0x9E3779B97F4A7C15ull + index * 0xBF58476D1CE4E5B9ull +
               static_cast<uint64_t>(salt);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

namespace {

void AddFrame(const World& world, const Renderer& renderer, int quality, double t0,
              dataset::Episode& e) {
  const WorldState& s = world.state();
  e.qpos.push_back(world.Pose());
  e.timestamp.push_back(t0 + static_cast<double>(s.frame) / kFps);
  e.frame_id.push_back(s.frame);
  e.wrist.push_back(EncodeJpeg(renderer.RenderWrist(s), quality));
  e.third.push_back(EncodeJpeg(renderer.RenderThird(s), quality));
}

bool DemonstrationDone(const World& w) {
  const WorldState& s = w.state();
  return s.stacked && s.gripper_position.z() > 0.14 && s.gripper_opening > 0.95;
}

// The scripted human of scene `seed`: the caller's noise and skill, its noise stream seeded by
// the scene (as a simulated station does), so no two scenes share one hand wobble.
OperatorOptions SceneOperator(uint64_t seed, const DemoOptions& options) {
  OperatorOptions op = options.operator_options;
  op.seed = seed;
  return op;
}

// Where a recording ends: a whole demonstration ends once the cube is stacked and the hand
// has retreated; a segment once the subtask in progress at its first frame is complete.
enum class StopRule { kDemonstrationDone, kSubtaskDone };

// Runs the operator on scene `seed`; records frames from `first_frame` until `rule` holds.
Result<dataset::Episode> Record(uint64_t seed, const DemoOptions& options, int64_t first_frame,
                                StopRule rule, const std::string& episode_id) {
  HILUMI_RETURN_IF_ERROR(ValidateOperatorOptions(options.operator_options));
  if (options.max_frames < 2) return InvalidArgumentError("max_frames must be at least 2");
  World world;
  world.Reset(seed, options.situations);
  ScriptedOperator human(SceneOperator(seed, options));
  // Unrecorded lead-in (segments): the operator keeps demonstrating up to the trigger.
  while (world.state().frame < first_frame) {
    if (world.Success()) {
      return FailedPreconditionError("scene " + std::to_string(seed) +
                                     ": the task is already complete before frame " +
                                     std::to_string(first_frame));
    }
    HILUMI_RETURN_IF_ERROR(world.Step(human.NextAction(world.state())));
  }
  std::function<bool(const World&)> done = DemonstrationDone;
  if (rule == StopRule::kSubtaskDone) {
    const Subtask active = world.CurrentSubtask();
    if (active == Subtask::kDone) {
      return FailedPreconditionError("scene " + std::to_string(seed) +
                                     ": the task is already complete at frame " +
                                     std::to_string(first_frame));
    }
    done = [active](const World& w) {
      return static_cast<int>(w.CurrentSubtask()) > static_cast<int>(active);
    };
  }
  Renderer renderer;
  dataset::Episode e;
  e.meta.episode_id = episode_id;
  e.meta.task = kTaskPrompt;
  e.meta.site = options.site;
  e.meta.station = options.station;
  e.meta.operator_id = options.operator_id;
  e.meta.simulated = true;
  e.meta.fps = kFps;
  bool finished = false;
  while (e.size() + 1 < options.max_frames) {
    AddFrame(world, renderer, options.jpeg_quality, options.start_time, e);
    HILUMI_RETURN_IF_ERROR(world.Step(human.NextAction(world.state())));
    e.action.push_back(world.Pose());  // what the hand did: the next pose
    if (done(world)) {
      finished = true;
      break;
    }
  }
  AddFrame(world, renderer, options.jpeg_quality, options.start_time, e);
  e.action.push_back(e.qpos.back());
  e.meta.truncated = !finished;
  return e;
}

}  // namespace

Result<int64_t> TaskCompletionFrame(uint64_t seed, const DemoOptions& options) {
  HILUMI_RETURN_IF_ERROR(ValidateOperatorOptions(options.operator_options));
  World world;
  world.Reset(seed, options.situations);
  ScriptedOperator human(SceneOperator(seed, options));
  while (static_cast<size_t>(world.state().frame) < options.max_frames && !world.Success()) {
    HILUMI_RETURN_IF_ERROR(world.Step(human.NextAction(world.state())));
  }
  return world.state().frame;
}

Result<dataset::Episode> RecordDemonstration(uint64_t seed, const DemoOptions& options,
                                             const std::string& episode_id) {
  HILUMI_ASSIGN_OR_RETURN(dataset::Episode e,
                          Record(seed, options, 0, StopRule::kDemonstrationDone, episode_id));
  e.meta.stream = dataset::EpisodeStream::kBase;
  HILUMI_RETURN_IF_ERROR(dataset::ValidateEpisode(e));
  return e;
}

Result<dataset::Episode> RecordSegment(uint64_t seed, const DemoOptions& options,
                                       const SegmentSpec& spec, const std::string& episode_id) {
  if (spec.start_frame < 0) return InvalidArgumentError("segment start frame must be >= 0");
  if (spec.stream == dataset::EpisodeStream::kBase) {
    return InvalidArgumentError("a corrective segment belongs to the advantage or policy stream");
  }
  HILUMI_ASSIGN_OR_RETURN(dataset::Episode e, Record(seed, options, spec.start_frame,
                                                     StopRule::kSubtaskDone, episode_id));
  e.meta.stream = spec.stream;
  e.meta.round = spec.round;
  e.meta.trigger = spec.trigger;
  HILUMI_RETURN_IF_ERROR(dataset::ValidateEpisode(e));
  return e;
}

Result<EvalReport> EvaluatePolicy(
    const ChunkPolicy& policy, const EvalOptions& options,
    const std::function<void(size_t, const EpisodeOutcome&)>& on_episode) {
  if (options.episodes == 0) return InvalidArgumentError("episodes must be at least 1");
  if (options.execute_steps == 0) return InvalidArgumentError("execute_steps must be >= 1");
  Renderer renderer;
  EvalReport report;
  for (size_t i = 0; i < options.episodes; ++i) {
    EpisodeOutcome outcome;
    outcome.scene_seed = EpisodeSeed(options.seed, i, SeedSalt::kEval);
    World world;
    world.Reset(outcome.scene_seed, options.situations);
    while (!world.Success() && static_cast<size_t>(world.state().frame) < options.max_frames) {
      SimObservation obs;
      obs.wrist_jpeg = EncodeJpeg(renderer.RenderWrist(world.state()), options.jpeg_quality);
      obs.third_jpeg = EncodeJpeg(renderer.RenderThird(world.state()), options.jpeg_quality);
      obs.qpos = world.Pose();
      obs.frame = world.state().frame;
      obs.prompt = kTaskPrompt;
      auto chunk = policy(obs);
      if (!chunk.ok()) {
        return chunk.status().WithContext("episode " + std::to_string(i) + " frame " +
                                          std::to_string(obs.frame));
      }
      if (chunk->size() < options.execute_steps) {
        return InvalidArgumentError(
            "policy returned a chunk of " + std::to_string(chunk->size()) +
            " actions, expected >= " + std::to_string(options.execute_steps));
      }
      for (size_t k = 0; k < options.execute_steps && !world.Success(); ++k) {
        HILUMI_RETURN_IF_ERROR(world.Step((*chunk)[k]));
      }
    }
    outcome.success = world.Success();
    outcome.progress = world.ProgressScore();
    outcome.frames = static_cast<size_t>(world.state().frame);
    report.episodes.push_back(outcome);
    if (on_episode) on_episode(i, outcome);
  }
  double successes = 0, progress = 0;
  for (const auto& o : report.episodes) {
    successes += o.success ? 1 : 0;
    progress += o.progress;
  }
  report.success_rate = successes / static_cast<double>(report.episodes.size());
  report.mean_progress = progress / static_cast<double>(report.episodes.size());
  return report;
}

}  // namespace hilumi::sim
