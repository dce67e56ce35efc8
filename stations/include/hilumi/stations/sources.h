// Where a station's frames come from: camera images and the gripper pose, one frame per
// 30 Hz tick.
//
// SimSource is the built-in simulator (common/sim): a scripted operator performs the stack
// task in scene after scene (a share of them with out-of-distribution situations) while
// both cameras are rendered and JPEG-encoded; it marks a subtask done when the simulated
// operator finishes it. ReplaySource plays a recorded HDF5 episode (pose and both images)
// frame by frame, again and again; its last frame marks the subtask done.
// Threading: one thread at a time.
#ifndef HILUMI_STATIONS_SOURCES_H_
#define HILUMI_STATIONS_SOURCES_H_

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "hilumi/base/status.h"
#include "hilumi/dataset/episode.h"

namespace hilumi::stations {

struct CapturedFrame {
  std::vector<uint8_t> wrist, third;  // encoded images (JPEG)
  int width = 224, height = 224;      // of both images
  dataset::PoseVector pose{};
  bool episode_start = false;  // first frame of a new episode (frame index restarts at 0)
  bool subtask_done = false;   // the operator marked the current subtask done at this frame
  // Non-empty: this frame is unusable (camera gone, tracker silent, a pose jump or NaN);
  // the station shows it, cues the operator and records nothing of it.
  std::string problem;
};

class FrameSource {
 public:
  virtual ~FrameSource() = default;
  // The next frame. An error ends the source (the station reports it and stops recording).
  virtual Result<CapturedFrame> Next() = 0;
  virtual std::string Describe() const = 0;
};

struct SimSourceOptions {
  uint64_t seed = 1;
  double ood_share = 0.5;  // share of scenes with perturbed start, distractor and drop
  double noise = 0.3;      // operator noise (sim::OperatorOptions)
  double skill = 0.8;
  int jpeg_quality = 90;
  uint32_t max_episode_frames = 600;  // a scene not done by then is left
};
Status ValidateSimSourceOptions(const SimSourceOptions& options);
Result<std::unique_ptr<FrameSource>> MakeSimSource(const SimSourceOptions& options);

// Plays `path` (an episode file) in a loop.
Result<std::unique_ptr<FrameSource>> MakeReplaySource(const std::string& path);

}  // namespace hilumi::stations

#endif  // HILUMI_STATIONS_SOURCES_H_
