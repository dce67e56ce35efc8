#include "hilumi/sim/scripted_operator.h"

#include <algorithm>
#include <cmath>
#include <numbers>

namespace hilumi::sim {
namespace {

constexpr double kPi = std::numbers::pi;
constexpr double kHoverZ = 0.09;       // above a cube before descending onto it
constexpr double kCarryZ = 0.11;       // carrying height
constexpr double kAlignXy = 0.005;     // how precisely the hand lines up before descending
constexpr double kMaxYawRate = 0.07;   // rad per frame
constexpr double kGripperRate = 0.16;  // opening change per frame

// The cube-face yaw nearest to the current gripper yaw.
double NearestFaceYaw(double gripper_yaw, double cube_yaw) {
  double best = cube_yaw;
  double best_err = 1e9;
  for (int k = -4; k <= 4; ++k) {
    const double candidate = cube_yaw + k * kPi / 2;
    const double err = std::abs(std::remainder(gripper_yaw - candidate, 2 * kPi));
    if (err < best_err) {
      best_err = err;
      best = candidate;
    }
  }
  return gripper_yaw - std::remainder(gripper_yaw - best, 2 * kPi);
}

}  // namespace

Status ValidateOperatorOptions(const OperatorOptions& o) {
  if (!(o.noise >= 0 && o.noise <= 1)) {
    return InvalidArgumentError("operator noise " + std::to_string(o.noise) + " is outside [0, 1]");
  }
  if (!(o.skill >= 0 && o.skill <= 1)) {
    return InvalidArgumentError("operator skill " + std::to_string(o.skill) + " is outside [0, 1]");
  }
  return Status::Ok();
}

ScriptedOperator::ScriptedOperator(const OperatorOptions& options)
    : options_(options), rng_(options.seed * 0xD1B54A32D192ED03ull + 17) {}

dataset::PoseVector ScriptedOperator::NextAction(const WorldState& s) {
  const Eigen::Vector3d& p = s.gripper_position;
  const double yaw = YawOf(s.gripper_orientation);
  const Block& red = s.blocks[0];
  const Block& blue = s.blocks[1];

  // Decide the waypoint (position, yaw, opening) from the state.
  Eigen::Vector3d goal = p;
  double goal_yaw = yaw;
  double goal_open = s.gripper_opening;
  bool locked_xy = false;  // only vertical motion allowed (descending onto a cube)
  if (s.stacked) {
    goal = {p.x(), p.y(), 0.16};
    goal_open = 1.0;
  } else if (s.held == 0) {
    const Eigen::Vector2d to_blue = blue.center.head<2>() - p.head<2>();
    const double place_z = blue.size + red.size / 2 + 0.003;
    goal_yaw = NearestFaceYaw(yaw, blue.yaw);
    if (to_blue.norm() > kAlignXy) {
      const bool low = p.z() < kCarryZ - 0.015;
      goal = low && to_blue.norm() > 0.03 ? Eigen::Vector3d(p.x(), p.y(), kCarryZ)
                                          : Eigen::Vector3d(blue.center.x(), blue.center.y(),
                                                            std::max(kCarryZ - 0.01, p.z()));
    } else if (p.z() > place_z + 0.003) {
      goal = {blue.center.x(), blue.center.y(), place_z};
      locked_xy = true;
    }
    // Keep the grip closed until the cube sits right over the blue one.
    goal_open = (to_blue.norm() <= kAlignXy && p.z() <= place_z + 0.003) ? 1.0 : 0.0;
  } else if (s.held > 0) {
    goal_open = 1.0;  // holding the wrong cube: let it go
  } else {
    const Eigen::Vector2d to_red = red.center.head<2>() - p.head<2>();
    goal_yaw = NearestFaceYaw(yaw, red.yaw);
    const bool aligned = to_red.norm() <= kAlignXy && std::abs(goal_yaw - yaw) < 0.06;
    if (s.gripper_opening < 0.95 && !(aligned && p.z() < red.center.z() + 0.006)) {
      goal_open = 1.0;  // open before approaching (also after a missed grasp)
      goal = {p.x(), p.y(), p.z() + 0.01};
    } else if (!aligned) {
      const bool low = p.z() < kHoverZ - 0.02;
      goal = low && to_red.norm() > 0.02
                 ? Eigen::Vector3d(p.x(), p.y(), kHoverZ)
                 : Eigen::Vector3d(red.center.x(), red.center.y(), std::max(kHoverZ - 0.01, p.z()));
    } else if (p.z() > red.center.z() + 0.004) {
      goal = {red.center.x(), red.center.y(), red.center.z()};
      locked_xy = true;
    } else {
      goal_open = 0.0;  // close on the cube
    }
  }

  // Move toward the waypoint at hand speed, with wobble and hesitations.
  const double speed = (0.08 + 0.12 * options_.skill) / kFps;
  Eigen::Vector3d step = goal - p;
  const double dist = step.norm();
  if (dist > speed) step *= speed / dist;
  std::normal_distribution<double> gauss(0.0, 1.0);
  const double sigma = options_.noise * 0.0012;
  wobble_ = 0.8 * wobble_ + sigma * Eigen::Vector3d(gauss(rng_), gauss(rng_), gauss(rng_));
  if (locked_xy) wobble_.head<2>() *= 0.2;
  if (hesitate_frames_ == 0 &&
      std::uniform_real_distribution<double>(0, 1)(rng_) < 0.012 * options_.noise) {
    hesitate_frames_ = 3 + static_cast<int>(rng_() % 8);
  }
  double rate = 1.0;
  if (hesitate_frames_ > 0) {
    --hesitate_frames_;
    rate = 0.15;
  }
  Eigen::Vector3d next = p + rate * step + wobble_;
  next.z() = std::max(next.z(), 0.006);
  const double yaw_step = std::clamp(goal_yaw - yaw, -kMaxYawRate, kMaxYawRate) * rate;
  const double tilt = options_.noise * 0.03;
  const Eigen::Quaterniond q =
      Eigen::AngleAxisd(yaw + yaw_step, Eigen::Vector3d::UnitZ()) *
      Eigen::AngleAxisd(tilt * std::sin(0.05 * s.frame + 1.3 * options_.seed),
                        Eigen::Vector3d::UnitX()) *
      Eigen::AngleAxisd(tilt * std::cos(0.04 * s.frame), Eigen::Vector3d::UnitY());
  const double open = s.gripper_opening +
                      std::clamp(goal_open - s.gripper_opening, -kGripperRate, kGripperRate) * rate;
  return {static_cast<float>(next.x()), static_cast<float>(next.y()),
          static_cast<float>(next.z()), static_cast<float>(q.w()),
          static_cast<float>(q.x()),    static_cast<float>(q.y()),
          static_cast<float>(q.z()),    static_cast<float>(std::clamp(open, 0.0, 1.0))};
}

}  // namespace hilumi::sim
