// Recording demonstrations and running policies in the simulator.
//
// RecordDemonstration(): the scripted operator performs the whole task once;
// every frame is rendered in both views, JPEG-encoded (as a station would
// publish it) and stored with its pose and the human's action (the next pose).
// EvaluatePolicy(): closed loop. The policy sees the same JPEG frames and
// pose; it returns an action chunk whose first `execute_steps` actions the
// simulator executes before asking again. Reports success (stacked) and the
// task progress score (fraction of subtasks done) per episode.
//
// Seeds: episode i of a run with seed S uses EpisodeSeed(S, i, salt); demos
// and evaluations use different salts, so the same --seed never evaluates on
// the very scenes it trained on.
// Threading: free functions; the policy callback runs on the caller's thread.
#ifndef HILUMI_SIM_EPISODES_H_
#define HILUMI_SIM_EPISODES_H_

#include <functional>
#include <string>
#include <vector>

#include "hilumi/base/status.h"
#include "hilumi/dataset/episode.h"
#include "hilumi/sim/scripted_operator.h"
#include "hilumi/sim/world.h"

namespace hilumi::sim {

enum class SeedSalt : uint64_t { kDemos = 0x44454d4f, kEval = 0x4556414c };
uint64_t EpisodeSeed(uint64_t base_seed, uint64_t index, SeedSalt salt);

struct DemoOptions {
  Situations situations;  // base demonstrations: none
  // Noise and skill of the scripted human. Its seed is not used: the operator of scene S
  // is always seeded with S, as at a simulated station (stations/), so every scene has its
  // own wobble, hesitations and roll offset. With one seed for all scenes, the hand's roll
  // was the same function of the frame number in every demonstration (a clock) and the
  // stations' data did not share it (docs/reference-models.md).
  OperatorOptions operator_options;
  size_t max_frames = 900;  // 30 s; a longer demonstration is cut and marked truncated
  int jpeg_quality = 90;
  double start_time = 1.8e9;  // Unix seconds of frame 0 (fixed, so files are reproducible)
  std::string site = "sim";
  std::string station = "sim-station-0";
  std::string operator_id = "scripted";
};

// One full demonstration of the task from scene `seed`.
Result<dataset::Episode> RecordDemonstration(uint64_t seed, const DemoOptions& options,
                                             const std::string& episode_id);

// A corrective segment as HIL-UMI records it: the operator performs scene
// `seed` from its start; recording begins at frame `start_frame` (where a
// trigger fired) and runs until the subtask active at that frame is complete
// (or options.max_frames recorded frames, then truncated). frame_id holds the
// scene's frame numbers, so a segment can be placed in its stream.
struct SegmentSpec {
  int64_t start_frame = 0;
  dataset::EpisodeStream stream = dataset::EpisodeStream::kPolicy;
  int64_t round = 1;
  dataset::TriggerRecord trigger;  // what fired at start_frame
};
Result<dataset::Episode> RecordSegment(uint64_t seed, const DemoOptions& options,
                                       const SegmentSpec& spec, const std::string& episode_id);

// The frame at which the scripted operator completes the task (the red cube is stacked) in
// scene `seed`, capped at options.max_frames; computed without rendering. A segment's
// trigger must come before it.
Result<int64_t> TaskCompletionFrame(uint64_t seed, const DemoOptions& options);

// What a policy sees at one frame.
struct SimObservation {
  std::vector<uint8_t> wrist_jpeg;
  std::vector<uint8_t> third_jpeg;
  dataset::PoseVector qpos{};
  int64_t frame = 0;
  std::string prompt;
};
// Returns one chunk of future poses (+ gripper), at least `execute_steps` long.
using ChunkPolicy = std::function<Result<std::vector<dataset::PoseVector>>(const SimObservation&)>;

struct EvalOptions {
  size_t episodes = 20;
  uint64_t seed = 1;
  Situations situations;
  size_t max_frames = 600;   // 20 s per attempt
  size_t execute_steps = 4;  // actions executed from each chunk before re-planning
  int jpeg_quality = 90;
};

struct EpisodeOutcome {
  uint64_t scene_seed = 0;
  bool success = false;
  double progress = 0.0;  // fraction of subtasks done
  size_t frames = 0;
};

struct EvalReport {
  std::vector<EpisodeOutcome> episodes;
  double success_rate = 0.0;
  double mean_progress = 0.0;
};

// Runs the policy for options.episodes scenes. `on_episode` (optional) is
// called after each one, for progress display.
Result<EvalReport> EvaluatePolicy(
    const ChunkPolicy& policy, const EvalOptions& options,
    const std::function<void(size_t, const EpisodeOutcome&)>& on_episode = nullptr);

}  // namespace hilumi::sim

#endif  // HILUMI_SIM_EPISODES_H_
