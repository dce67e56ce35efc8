// Episode: one recorded base demonstration or corrective segment, in memory.
//
// This is the unit hilumi stores on disk (one HDF5 file per episode, see
// hdf5_episode.h and docs/dataset-format.md) and the unit the trainer bridge
// reads. Frames are 30 Hz; frame t holds the observation o_t (two camera
// images, the end-effector pose and gripper opening = qpos_t) and the action
// a_t the human took from it (the next pose, qpos_{t+1}; the last frame's is
// the pose after it if the recording stopped while the scene went on, else its
// own pose). A segment may also carry an action tail: the poses
// the human went on to take after its last frame's action, recorded without
// observations (so they are not frames and count against no budget). They
// let the segment's last frames have a whole chunk of T actions after them.
//
// Invariants checked by ValidateEpisode(): at least one frame; every per-frame
// array has the same length; qpos, actions and the action tail (at most
// kMaxActionTail) are sound poses; timestamps strictly increase; every image
// is non-empty.
// Threading: plain value types.
#ifndef HILUMI_DATASET_EPISODE_H_
#define HILUMI_DATASET_EPISODE_H_

#include <array>
#include <cstdint>
#include <limits>
#include <string>
#include <string_view>
#include <vector>

#include "hilumi/base/status.h"

namespace hilumi::dataset {

// Pose + gripper per frame: px, py, pz (m), qw, qx, qy, qz (unit), gripper opening in [0, 1].
inline constexpr int kPoseSize = 8;
using PoseVector = std::array<float, kPoseSize>;
inline constexpr const char* kPoseLayout = "px,py,pz,qw,qx,qy,qz,gripper";

// At most this many actions in an episode's action tail (a chunk is T = 20 actions).
inline constexpr size_t kMaxActionTail = 1024;

// Which dataset an episode belongs to (SPEC: D_0, D^A_r, D^P_r).
enum class EpisodeStream : uint8_t { kBase = 0, kAdvantage = 1, kPolicy = 2 };
std::string_view EpisodeStreamName(EpisodeStream stream);  // "base" | "advantage" | "policy"
Result<EpisodeStream> ParseEpisodeStream(std::string_view name);

// What started a corrective segment. Base episodes have kind "none".
struct TriggerRecord {
  std::string kind = "none";  // none | policy_ood | advantage | manual
  double score = std::numeric_limits<double>::quiet_NaN();      // ES or A_t at the trigger
  double threshold = std::numeric_limits<double>::quiet_NaN();  // tau_P or tau_A in force
  int64_t frame = -1;  // station stream frame id at which it fired, -1 for none
};

// Attributes of one episode file.
struct EpisodeMeta {
  std::string episode_id;   // [A-Za-z0-9_.-]+, the file is episode_<id>.hdf5
  std::string task;         // instruction c, e.g. "stack the red cube on the blue cube"
  std::string site;         // collecting site, e.g. "sim" or "lab-zurich"
  std::string station;      // station id within the site
  std::string operator_id;  // who demonstrated
  int64_t round = 0;        // collection round r (0 for base data)
  EpisodeStream stream = EpisodeStream::kBase;
  TriggerRecord trigger;   // why a segment was recorded
  bool truncated = false;  // recording stopped before the (sub)task was complete
  bool simulated = false;  // produced by the built-in simulator
  double fps = 30.0;       // nominal frame rate
};

// Per-frame data. Images are camera frames as encoded bytes (JPEG, or PNG for
// frames stored raw) exactly as stored; decode with DecodeImage() (image.h).
struct Episode {
  EpisodeMeta meta;
  std::vector<PoseVector> qpos;             // o_t's pose + gripper
  std::vector<PoseVector> action;           // a_t, the human's next pose + gripper
  std::vector<double> timestamp;            // seconds since the Unix epoch (UTC)
  std::vector<int64_t> frame_id;            // station stream frame id of each frame
  std::vector<std::vector<uint8_t>> wrist;  // encoded wrist camera image per frame
  std::vector<std::vector<uint8_t>> third;  // encoded third-person image per frame
  // Not per frame: the human's poses after the last frame's action, in order (the action
  // sequence goes on as action[0..n-1], action_tail[0..]). Empty for most episodes.
  std::vector<PoseVector> action_tail;

  size_t size() const { return qpos.size(); }
};

// Why one pose (qpos or action row) is unsound, by the system's one pose rule
// (math::ActionDefect: finite, positions within 1 km, quaternion within
// math::kQuaternionNormTolerance of unit norm, gripper in [0, 1]). Empty if it is sound.
std::string PoseDefect(const PoseVector& pose);

// Checks the invariants above; the error names the first bad field and frame.
Status ValidateEpisode(const Episode& episode);

// Checks an episode id ([A-Za-z0-9_.-]+, at most 128 characters).
Status ValidateEpisodeId(std::string_view id);

// "episode_<id>.hdf5".
std::string EpisodeFileName(std::string_view episode_id);

}  // namespace hilumi::dataset

#endif  // HILUMI_DATASET_EPISODE_H_
