#include "hilumi/sim/world.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <numbers>
#include <random>
#include <sstream>

#include "hilumi/math/action.h"

namespace hilumi::sim {
namespace {

constexpr double kPi = std::numbers::pi;
constexpr double kGraspXy = 0.015;  // fingertip centre to cube centre, m
constexpr double kGraspZ = 0.015;
constexpr double kGraspYaw = 20.0 * kPi / 180.0;
constexpr double kCloseBelow = 0.45;  // opening below which the fingers hold a cube
constexpr double kOpenAbove = 0.55;   // opening above which a held cube is released
constexpr double kStackXy = 0.02;     // red centre within this of blue centre to stack
constexpr double kLift = 0.04;        // lift above the resting height that completes kPick

double Uniform(std::mt19937_64& rng, double lo, double hi) {
  return std::uniform_real_distribution<double>(lo, hi)(rng);
}

// Smallest yaw difference between a gripper and a cube (cubes look the same every 90 degrees).
double CubeYawError(double gripper_yaw, double cube_yaw) {
  double d = std::fmod(gripper_yaw - cube_yaw, kPi / 2.0);
  if (d > kPi / 4.0) d -= kPi / 2.0;
  if (d < -kPi / 4.0) d += kPi / 2.0;
  return std::abs(d);
}

}  // namespace

Result<Situations> ParseSituations(const std::string& text) {
  Situations s;
  if (text == "base" || text.empty()) return s;
  if (text == "ood") return Situations{true, true, true};
  std::stringstream parts(text);
  std::string part;
  while (std::getline(parts, part, ',')) {
    if (part == "perturbed") {
      s.perturbed_start = true;
    } else if (part == "distractor") {
      s.distractor = true;
    } else if (part == "drop") {
      s.drop = true;
    } else {
      return InvalidArgumentError("situation '" + part +
                                  "' is not one of base, ood, perturbed, distractor, drop");
    }
  }
  return s;
}

std::string SituationsName(const Situations& s) {
  std::string out;
  if (s.perturbed_start) out += "perturbed";
  if (s.distractor) out += std::string(out.empty() ? "" : ",") + "distractor";
  if (s.drop) out += std::string(out.empty() ? "" : ",") + "drop";
  return out.empty() ? "base" : out;
}

Situations DrawSceneSituations(uint64_t scene_seed, double ood_share) {
  std::mt19937_64 rng(scene_seed);
  Situations s;
  if (std::uniform_real_distribution<double>(0, 1)(rng) >= ood_share) return s;
  switch (std::uniform_int_distribution<int>(0, 2)(rng)) {
    case 0:
      s.perturbed_start = true;
      break;
    case 1:
      s.distractor = true;
      break;
    default:
      s.drop = true;
  }
  return s;
}

double YawOf(const Eigen::Quaterniond& q) {
  const Eigen::Vector3d x = q * Eigen::Vector3d::UnitX();
  return std::atan2(x.y(), x.x());
}

void World::Reset(uint64_t seed, const Situations& situations) {
  std::mt19937_64 rng(seed * 0x9E3779B97F4A7C15ull + 0x5157ull);
  situations_ = situations;
  state_ = WorldState{};
  Block red{BlockRole::kPick, {0, 0, kCubeSize / 2}, 0, kCubeSize};
  Block blue{BlockRole::kTarget, {0, 0, kTargetSize / 2}, 0, kTargetSize};
  if (situations.perturbed_start) {
    // Far right-back of the table and turned: a region no base demo visits.
    red.center.x() = Uniform(rng, 0.00, 0.08);
    red.center.y() = Uniform(rng, 0.11, 0.18);
    red.yaw = (rng() % 2 ? 1 : -1) * Uniform(rng, 25, 44) * kPi / 180;
    state_.gripper_position = {Uniform(rng, -0.20, -0.14), Uniform(rng, -0.20, -0.14),
                               Uniform(rng, 0.06, 0.09)};
  } else {
    red.center.x() = Uniform(rng, -0.13, -0.05);
    red.center.y() = Uniform(rng, -0.06, 0.06);
    red.yaw = Uniform(rng, -15, 15) * kPi / 180;
    state_.gripper_position = {Uniform(rng, -0.03, 0.03), Uniform(rng, -0.13, -0.07),
                               Uniform(rng, 0.13, 0.17)};
  }
  blue.center.x() = Uniform(rng, 0.08, 0.12);
  blue.center.y() = Uniform(rng, -0.04, 0.04);
  blue.yaw = Uniform(rng, -10, 10) * kPi / 180;
  state_.gripper_orientation =
      Eigen::Quaterniond(Eigen::AngleAxisd(Uniform(rng, -0.2, 0.2), Eigen::Vector3d::UnitZ()));
  state_.blocks = {red, blue};
  if (situations.distractor) {
    // Between the red cube and the target, where the carry path passes.
    Block yellow{BlockRole::kDistractor, {0, 0, kCubeSize / 2}, 0, kCubeSize};
    yellow.center.x() = 0.5 * (red.center.x() + blue.center.x()) + Uniform(rng, -0.02, 0.02);
    yellow.center.y() = 0.5 * (red.center.y() + blue.center.y()) + Uniform(rng, 0.05, 0.08);
    yellow.yaw = Uniform(rng, -0.6, 0.6);
    state_.blocks.push_back(yellow);
  }
  slip_frame_ = situations.drop ? static_cast<int64_t>(Uniform(rng, 6, 18)) : -1;
  pick_frame_ = -1;
  slipped_ = false;
}

dataset::PoseVector World::Pose() const {
  const auto& p = state_.gripper_position;
  const auto& q = state_.gripper_orientation;
  return {static_cast<float>(p.x()), static_cast<float>(p.y()),
          static_cast<float>(p.z()), static_cast<float>(q.w()),
          static_cast<float>(q.x()), static_cast<float>(q.y()),
          static_cast<float>(q.z()), static_cast<float>(state_.gripper_opening)};
}

bool World::InGraspZone(const Block& b) const {
  const Eigen::Vector3d d = state_.gripper_position - b.center;
  return d.head<2>().norm() < kGraspXy && std::abs(d.z()) < kGraspZ &&
         CubeYawError(YawOf(state_.gripper_orientation), b.yaw) < kGraspYaw;
}

void World::Release() {
  Block& b = state_.blocks[state_.held];
  state_.held = -1;
  const Block& blue = state_.blocks[1];
  const double xy = (b.center.head<2>() - blue.center.head<2>()).norm();
  if (b.role == BlockRole::kPick && xy < kStackXy && b.center.z() > blue.size) {
    b.center.z() = blue.size + b.size / 2;
    state_.stacked = true;
    return;
  }
  // Falls to the table; if that overlaps the blue cube it tips off beside it.
  const double clearance = (b.size + blue.size) / 2 + 0.002;
  if (xy < clearance) {
    Eigen::Vector2d away = b.center.head<2>() - blue.center.head<2>();
    if (away.norm() < 1e-6) away = Eigen::Vector2d(-1, 0);
    b.center.head<2>() = blue.center.head<2>() + away.normalized() * clearance;
  }
  b.center.z() = b.size / 2;
}

Status World::Step(const dataset::PoseVector& command) {
  const std::array<double, dataset::kPoseSize> flat = {command[0], command[1], command[2],
                                                       command[3], command[4], command[5],
                                                       command[6], command[7]};
  const std::string defect = math::ActionDefect(flat);
  if (!defect.empty()) return InvalidArgumentError("sim command: " + defect);
  Eigen::Quaterniond q(command[3], command[4], command[5], command[6]);
  q.normalize();
  // Position: clamp the step, then the workspace.
  Eigen::Vector3d target(command[0], command[1], command[2]);
  Eigen::Vector3d delta = target - state_.gripper_position;
  if (delta.norm() > kMaxStepM) delta *= kMaxStepM / delta.norm();
  Eigen::Vector3d p = state_.gripper_position + delta;
  p.x() = std::clamp(p.x(), -0.30, 0.30);
  p.y() = std::clamp(p.y(), -0.30, 0.30);
  p.z() = std::clamp(p.z(), 0.005, 0.35);
  // Orientation: slerp toward the command by at most kMaxStepRad.
  const double angle = state_.gripper_orientation.angularDistance(q);
  if (angle > kMaxStepRad) q = state_.gripper_orientation.slerp(kMaxStepRad / angle, q);
  state_.gripper_position = p;
  state_.gripper_orientation = q.normalized();
  const double previous_opening = state_.gripper_opening;
  state_.gripper_opening = command[7];
  ++state_.frame;

  if (state_.held >= 0) {
    Block& b = state_.blocks[state_.held];
    b.center = state_.gripper_position;
    b.yaw = YawOf(state_.gripper_orientation);
    if (b.role == BlockRole::kPick && !state_.pick_done && b.center.z() >= b.size / 2 + kLift) {
      state_.pick_done = true;
      pick_frame_ = state_.frame;
    }
    const bool slip = slip_frame_ >= 0 && !slipped_ && pick_frame_ >= 0 &&
                      b.role == BlockRole::kPick && state_.frame - pick_frame_ >= slip_frame_;
    if (slip) slipped_ = true;
    if (state_.gripper_opening > kOpenAbove || slip) Release();
  } else if (previous_opening >= kCloseBelow && state_.gripper_opening < kCloseBelow) {
    // Closing: grasp whatever graspable block the fingertips are at.
    for (size_t i = 0; i < state_.blocks.size(); ++i) {
      Block& b = state_.blocks[i];
      if (b.role == BlockRole::kTarget || !InGraspZone(b)) continue;
      if (b.role == BlockRole::kPick) state_.stacked = false;
      state_.held = static_cast<int>(i);
      b.center = state_.gripper_position;
      break;
    }
  }
  return Status::Ok();
}

Subtask World::CurrentSubtask() const {
  if (state_.stacked) return Subtask::kDone;
  const Block& red = state_.blocks[0];
  const bool carrying = state_.held == 0 && red.center.z() >= red.size / 2 + kLift;
  return carrying ? Subtask::kStack : Subtask::kPick;
}

double World::ProgressScore() const {
  return 0.5 * (state_.pick_done ? 1.0 : 0.0) + 0.5 * (state_.stacked ? 1.0 : 0.0);
}

}  // namespace hilumi::sim
