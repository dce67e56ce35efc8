// Where a station's frames come from: camera images and the gripper pose, one frame per
// 30 Hz tick.
//
// SimSource is the built-in simulator (common/sim): a scripted operator performs the stack
// task in scene after scene (a share of them with out-of-distribution situations) while
// both cameras are rendered and JPEG-encoded; it marks a subtask done when the simulated
// operator finishes it. ReplaySource plays a recorded HDF5 episode (pose and both images)
// frame by frame, again and again; its last frame marks the subtask done. CaptureSource
// reads two cameras through OpenCV and the pose from a tracker over UDP (below).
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
  double ood_share = 0.5;  // share of scenes off the base data (sim::DrawSceneSituations)
  double noise = 0.3;      // operator noise (sim::OperatorOptions)
  double skill = 0.8;
  int jpeg_quality = 90;
  uint32_t max_episode_frames = 600;  // a scene not done by then is left
};
Status ValidateSimSourceOptions(const SimSourceOptions& options);
Result<std::unique_ptr<FrameSource>> MakeSimSource(const SimSourceOptions& options);

// Plays `path` (an episode file) in a loop.
Result<std::unique_ptr<FrameSource>> MakeReplaySource(const std::string& path);

// Two cameras through OpenCV VideoCapture and the gripper pose from a tracker over UDP.
//
// Cameras: a device index ("0"), a file or a URL, as VideoCapture opens them. Each camera
// is read on a thread of its own (a blocking read must not stall the station host's one
// tick thread), which resizes every frame to 224x224 and JPEG-encodes it; a station frame
// takes each camera's newest frame. When a camera's newest frame is older than
// max_frame_age_ms (or there is none yet) the station frame is unusable ("camera ... gave no
// frame for N ms"); a camera that fails 30 reads in a row is opened again. Files play at
// their own frame rate.
//
// Tracker datagrams (one JSON object per UDP datagram, at most 1 KiB), e.g. from a
// headset-controller bridge:
//   {"p": [x, y, z], "q": [w, x, y, z], "g": 0.5, "done": false}
// p in metres (task frame), q a unit quaternion, g the gripper opening in [0, 1], "done"
// optional: true when the operator pressed the button that marks the subtask done.
// Malformed datagrams are counted and ignored.
// Synchronisation: each pose is stamped by the kernel when its datagram arrives
// (SO_TIMESTAMPNS); a frame takes the pose nearest in time to the moment the wrist camera's
// frame was read, among the last 32 poses (nearest, not interpolated).
// If that pose is older than max_pose_age_ms the frame is unusable ("tracker silent").
struct CaptureSourceOptions {
  std::string wrist_camera;  // VideoCapture source of the wrist camera
  std::string third_camera;  // and of the fixed third-person camera
  std::string tracker_bind = "127.0.0.1";
  uint16_t tracker_port = 0;  // UDP port the tracker sends to (0 = any free one, see port())
  uint32_t max_pose_age_ms = 100;
  uint32_t max_frame_age_ms = 200;  // a camera's newest frame older than this: unusable
  int jpeg_quality = 90;
};
class CaptureSource : public FrameSource {
 public:
  static Result<std::unique_ptr<CaptureSource>> Create(const CaptureSourceOptions& options);
  virtual uint16_t port() const = 0;           // the tracker's UDP port
  virtual uint64_t bad_datagrams() const = 0;  // malformed tracker datagrams so far
};

}  // namespace hilumi::stations

#endif  // HILUMI_STATIONS_SOURCES_H_
