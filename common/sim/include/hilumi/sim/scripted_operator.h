// A scripted human operator for the simulated task.
//
// Reactive: every frame it looks at the world state and decides where to move
// next (approach above the red cube, align, descend, close, lift, carry over
// the blue cube, lower, open, retreat), so it can start from any state,
// including a recovery after the cube slipped. That is what a corrective
// segment needs: "from the current state until the subtask is done".
//
// Noise: an Ornstein-Uhlenbeck wobble on the hand velocity plus occasional
// short hesitations, both scaled by `noise`. Skill scales hand speed.
// Determinism: same options and seed, same world, same actions.
// Threading: one thread at a time.
#ifndef HILUMI_SIM_SCRIPTED_OPERATOR_H_
#define HILUMI_SIM_SCRIPTED_OPERATOR_H_

#include <Eigen/Core>
#include <cstdint>
#include <random>

#include "hilumi/dataset/episode.h"
#include "hilumi/sim/world.h"

namespace hilumi::sim {

struct OperatorOptions {
  double noise = 0.3;  // 0 = perfectly smooth hand, 1 = very shaky and hesitant
  double skill = 0.8;  // 0 = slow and careful, 1 = fast (hand speed 0.08 + 0.12 * skill m/s)
  uint64_t seed = 1;   // noise stream
};
Status ValidateOperatorOptions(const OperatorOptions& options);

class ScriptedOperator {
 public:
  explicit ScriptedOperator(const OperatorOptions& options);

  // The pose (+ gripper) the hand moves to next, given the current world.
  dataset::PoseVector NextAction(const WorldState& state);

 private:
  OperatorOptions options_;
  std::mt19937_64 rng_;
  Eigen::Vector3d wobble_ = Eigen::Vector3d::Zero();
  int hesitate_frames_ = 0;
};

}  // namespace hilumi::sim

#endif  // HILUMI_SIM_SCRIPTED_OPERATOR_H_
