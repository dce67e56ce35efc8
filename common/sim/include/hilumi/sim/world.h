// The simulated tabletop task: pick the red cube and stack it on the blue one.
//
// World frame: x right, y away from the third-person camera, z up, metres; the
// table top is z = 0. The gripper is the operator's handheld UMI gripper: its
// pose is the point between the fingertips plus an orientation (mostly yaw
// about z), and its opening g is in [0, 1] (1 = fully open).
//
// Two subtasks, in order: kPick (the red cube is grasped and lifted 4 cm) and
// kStack (the red cube rests on the blue cube). Grasping needs the fingertips
// at the cube, the gripper yaw aligned with a cube face (within 20 degrees)
// and the gripper closing there. Opening releases; a released cube falls to
// the table unless it is over the blue cube.
//
// Situations the base demonstrations never contain can be switched on:
// perturbed starts (cube far from the base region and turned), a yellow
// distractor cube next to the path, and a slip that drops the carried cube
// once so the operator must recover.
//
// Determinism: Reset(seed) fixes everything; Step() uses no randomness except
// the slip time drawn at Reset.
// Threading: a World is a plain value; one thread at a time.
#ifndef HILUMI_SIM_WORLD_H_
#define HILUMI_SIM_WORLD_H_

#include <Eigen/Geometry>
#include <cstdint>
#include <string>
#include <vector>

#include "hilumi/base/status.h"
#include "hilumi/dataset/episode.h"

namespace hilumi::sim {

inline constexpr double kFps = 30.0;
inline constexpr double kCubeSize = 0.04;    // red and yellow cubes, edge in m
inline constexpr double kTargetSize = 0.05;  // blue cube
inline constexpr const char* kTaskPrompt = "stack the red cube on the blue cube";

// Which out-of-distribution situations an episode may contain.
struct Situations {
  bool perturbed_start = false;  // cube starts outside the base region, turned 25-45 degrees
  bool distractor = false;       // a yellow cube near the red one
  bool drop = false;             // the carried cube slips once after the pick
  bool any() const { return perturbed_start || distractor || drop; }
};
// Parses "base" (none) or a comma list of perturbed,distractor,drop; "ood" = all three.
Result<Situations> ParseSituations(const std::string& text);
std::string SituationsName(const Situations& s);
// The situations of a scene drawn for a fleet of simulated stations: base with probability
// 1 - ood_share, otherwise one of perturbed, distractor and drop (each a third of them), so
// every off-base scene differs from the base data in one way that more data can teach.
Situations DrawSceneSituations(uint64_t scene_seed, double ood_share);

enum class BlockRole : uint8_t { kPick = 0, kTarget = 1, kDistractor = 2 };

struct Block {
  BlockRole role = BlockRole::kPick;
  Eigen::Vector3d center = Eigen::Vector3d::Zero();  // m
  double yaw = 0.0;                                  // rad about z
  double size = kCubeSize;                           // edge, m
};

enum class Subtask : int { kPick = 0, kStack = 1, kDone = 2 };

struct WorldState {
  Eigen::Vector3d gripper_position{0.0, -0.10, 0.15};
  Eigen::Quaterniond gripper_orientation = Eigen::Quaterniond::Identity();
  double gripper_opening = 1.0;
  std::vector<Block> blocks;  // [0] red (pick), [1] blue (target), optional [2] yellow
  int held = -1;              // index of the held block, -1 if none
  bool pick_done = false;     // latched once the red cube was lifted
  bool stacked = false;       // red cube resting on the blue cube
  int64_t frame = 0;
};

// Gripper yaw (rad) from its orientation.
double YawOf(const Eigen::Quaterniond& q);

class World {
 public:
  // Limits on what one 30 Hz step may move (so a policy cannot teleport).
  static constexpr double kMaxStepM = 0.02;
  static constexpr double kMaxStepRad = 0.25;

  World() = default;
  // Samples a new scene. Same (seed, situations) gives the same scene.
  void Reset(uint64_t seed, const Situations& situations);

  // Moves the gripper toward the commanded pose (clamped to the workspace and
  // the per-step limits), then applies grasp, release, slip and stacking.
  // Rejects non-finite commands or non-unit quaternions.
  Status Step(const dataset::PoseVector& command);

  const WorldState& state() const { return state_; }
  dataset::PoseVector Pose() const;  // current qpos
  Subtask CurrentSubtask() const;
  // Fraction of subtasks done: pick (latched) and stack (current), each 1/2.
  double ProgressScore() const;
  bool Success() const { return state_.stacked; }
  const Situations& situations() const { return situations_; }

 private:
  bool InGraspZone(const Block& b) const;
  void Release();

  WorldState state_;
  Situations situations_;
  int64_t slip_frame_ = -1;  // frames after the pick at which the cube slips
  int64_t pick_frame_ = -1;
  bool slipped_ = false;
};

}  // namespace hilumi::sim

#endif  // HILUMI_SIM_WORLD_H_
