// Actions and action chunks of a handheld UMI gripper, and the SO(3) geodesic.
//
// An Action is one end-effector target a_k = (p_k, R_k, g_k): position p in
// metres, orientation as a unit quaternion (w, x, y, z) in the same common
// frame for every chunk that is compared, and gripper opening g in [0, 1]
// (0 = closed, 1 = fully open; the same range as the dataset's qpos). A Chunk
// is T consecutive actions.
//
// These are the pose rules of the whole system: MakeAction() (score inputs,
// policy samples), the dataset's PoseDefect() and the simulator's commands all
// apply ActionDefect(). A sound action has finite fields, positions within
// kMaxPositionMetres of the frame origin (so no distance can overflow a
// double), a quaternion within kQuaternionNormTolerance of unit norm (then
// normalised) and a gripper opening in [kGripperMin, kGripperMax].
// Threading: plain values and pure functions; thread-safe.
#ifndef HILUMI_MATH_ACTION_H_
#define HILUMI_MATH_ACTION_H_

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <array>
#include <span>
#include <string>
#include <vector>

#include "hilumi/base/status.h"

namespace hilumi::math {

// A quaternion whose norm differs from 1 by more than this is an error.
inline constexpr double kQuaternionNormTolerance = 1e-3;
// Every position coordinate must lie in [-kMaxPositionMetres, kMaxPositionMetres].
inline constexpr double kMaxPositionMetres = 1000.0;
// The gripper opening range.
inline constexpr double kGripperMin = 0.0;
inline constexpr double kGripperMax = 1.0;

// Number of doubles in the flat action layout [px, py, pz, qw, qx, qy, qz, g].
inline constexpr int kActionFlatSize = 8;

struct Action {
  Eigen::Vector3d position = Eigen::Vector3d::Zero();               // metres
  Eigen::Quaterniond orientation = Eigen::Quaterniond::Identity();  // unit, (w, x, y, z)
  double gripper = 0.0;
};

using Chunk = std::vector<Action>;

// Why the flat action [px,py,pz,qw,qx,qy,qz,g] breaks the rules above, e.g. "gripper is 7,
// expected an opening in [0, 1]"; empty if it is sound. Wrong length is a defect too.
std::string ActionDefect(std::span<const double> flat);

// Validates and builds an Action from the flat layout [px,py,pz,qw,qx,qy,qz,g].
// `where` names the input in error messages (e.g. "samples[2][5]").
Result<Action> MakeAction(std::span<const double> flat, const std::string& where);

// Same from separate parts.
Result<Action> MakeAction(const Eigen::Vector3d& position, const Eigen::Quaterniond& orientation,
                          double gripper, const std::string& where);

// Flat layout of an action, [px,py,pz,qw,qx,qy,qz,g].
std::array<double, kActionFlatSize> ToFlat(const Action& action);

// Geodesic distance on SO(3) in radians, in [0, pi], between the rotations
// of two unit quaternions (q and -q are the same rotation). Equal to
// arccos((tr(R1^T R2) - 1) / 2) but computed as 4 asin(|q1 - s q2| / 2) with
// s = sign(q1 . q2), which keeps full precision near 0 and near pi.
double GeodesicDistance(const Eigen::Quaterniond& q1, const Eigen::Quaterniond& q2);

// Geodesic distance between two rotation matrices, exactly the paper's
// formula arccos((tr(R1^T R2) - 1) / 2) with the argument clamped to [-1, 1]
// (rounding can push it slightly outside for near-identical or opposite
// rotations).
double GeodesicDistance(const Eigen::Matrix3d& r1, const Eigen::Matrix3d& r2);

}  // namespace hilumi::math

#endif  // HILUMI_MATH_ACTION_H_
