#include "hilumi/math/action.h"

#include <algorithm>
#include <cmath>
#include <sstream>

namespace hilumi::math {
namespace {

std::string Format(double v) {
  std::ostringstream out;
  out.precision(6);
  out << v;
  return out.str();
}

}  // namespace

std::string ActionDefect(std::span<const double> flat) {
  if (flat.size() != kActionFlatSize) {
    return "has " + std::to_string(flat.size()) + " numbers, expected 8 [px,py,pz,qw,qx,qy,qz,g]";
  }
  static constexpr const char* kPositionNames[3] = {"px", "py", "pz"};
  for (int i = 0; i < 3; ++i) {
    if (!std::isfinite(flat[i])) {
      return std::string("position ") + kPositionNames[i] + " is " + Format(flat[i]) +
             ", expected a finite number of metres";
    }
    if (std::abs(flat[i]) > kMaxPositionMetres) {
      return std::string("position ") + kPositionNames[i] + " is " + Format(flat[i]) +
             ", expected metres within +-" + Format(kMaxPositionMetres) + " of the frame origin";
    }
  }
  static constexpr const char* kQuatNames[4] = {"qw", "qx", "qy", "qz"};
  for (int i = 0; i < 4; ++i) {
    if (!std::isfinite(flat[3 + i])) {
      return std::string("quaternion ") + kQuatNames[i] + " is " + Format(flat[3 + i]) +
             ", expected a finite number";
    }
  }
  if (!std::isfinite(flat[7]) || flat[7] < kGripperMin || flat[7] > kGripperMax) {
    return "gripper is " + Format(flat[7]) + ", expected an opening in [" + Format(kGripperMin) +
           ", " + Format(kGripperMax) + "]";
  }
  const double norm =
      std::sqrt(flat[3] * flat[3] + flat[4] * flat[4] + flat[5] * flat[5] + flat[6] * flat[6]);
  if (std::abs(norm - 1.0) > kQuaternionNormTolerance) {
    return "quaternion (w,x,y,z) has norm " + Format(norm) + ", expected unit norm within " +
           Format(kQuaternionNormTolerance);
  }
  return "";
}

Result<Action> MakeAction(const Eigen::Vector3d& position, const Eigen::Quaterniond& orientation,
                          double gripper, const std::string& where) {
  const std::array<double, kActionFlatSize> flat = {
      position.x(),    position.y(),    position.z(),    orientation.w(),
      orientation.x(), orientation.y(), orientation.z(), gripper};
  return MakeAction(flat, where);
}

Result<Action> MakeAction(std::span<const double> flat, const std::string& where) {
  const std::string defect = ActionDefect(flat);
  if (!defect.empty()) return InvalidArgumentError(where + ": " + defect);
  Action action;
  action.position = Eigen::Vector3d(flat[0], flat[1], flat[2]);
  action.orientation = Eigen::Quaterniond(flat[3], flat[4], flat[5], flat[6]).normalized();
  action.gripper = flat[7];
  return action;
}

std::array<double, kActionFlatSize> ToFlat(const Action& a) {
  return {a.position.x(),    a.position.y(),    a.position.z(),    a.orientation.w(),
          a.orientation.x(), a.orientation.y(), a.orientation.z(), a.gripper};
}

double GeodesicDistance(const Eigen::Quaterniond& q1, const Eigen::Quaterniond& q2) {
  const double dot = q1.coeffs().dot(q2.coeffs());
  const double s = dot < 0.0 ? -1.0 : 1.0;
  const double dw = q1.w() - s * q2.w();
  const double dx = q1.x() - s * q2.x();
  const double dy = q1.y() - s * q2.y();
  const double dz = q1.z() - s * q2.z();
  // For unit quaternions |q1 - q2| = 2 sin(theta / 4) when q1 . q2 >= 0.
  const double half_chord = 0.5 * std::sqrt(dw * dw + dx * dx + dy * dy + dz * dz);
  return 4.0 * std::asin(std::min(1.0, half_chord));
}

double GeodesicDistance(const Eigen::Matrix3d& r1, const Eigen::Matrix3d& r2) {
  const double trace = (r1.transpose() * r2).trace();
  const double c = std::clamp((trace - 1.0) / 2.0, -1.0, 1.0);
  return std::acos(c);
}

}  // namespace hilumi::math
