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

Result<Action> MakeAction(const Eigen::Vector3d& position, const Eigen::Quaterniond& orientation,
                          double gripper, const std::string& where) {
  static constexpr const char* kPositionNames[3] = {"px", "py", "pz"};
  for (int i = 0; i < 3; ++i) {
    if (!std::isfinite(position[i])) {
      return InvalidArgumentError(where + ": position " + kPositionNames[i] + " is " +
                                  Format(position[i]) + ", expected a finite number of metres");
    }
  }
  const double q[4] = {orientation.w(), orientation.x(), orientation.y(), orientation.z()};
  static constexpr const char* kQuatNames[4] = {"qw", "qx", "qy", "qz"};
  for (int i = 0; i < 4; ++i) {
    if (!std::isfinite(q[i])) {
      return InvalidArgumentError(where + ": quaternion " + kQuatNames[i] + " is " + Format(q[i]) +
                                  ", expected a finite number");
    }
  }
  if (!std::isfinite(gripper)) {
    return InvalidArgumentError(where + ": gripper is " + Format(gripper) +
                                ", expected a finite number");
  }
  const double norm = orientation.norm();
  if (std::abs(norm - 1.0) > kQuaternionNormTolerance) {
    return InvalidArgumentError(where + ": quaternion (w,x,y,z) has norm " + Format(norm) +
                                ", expected unit norm within " + Format(kQuaternionNormTolerance));
  }
  Action action;
  action.position = position;
  action.orientation = orientation.normalized();
  action.gripper = gripper;
  return action;
}

Result<Action> MakeAction(std::span<const double> flat, const std::string& where) {
  if (flat.size() != kActionFlatSize) {
    return InvalidArgumentError(where + ": has " + std::to_string(flat.size()) +
                                " numbers, expected 8 [px,py,pz,qw,qx,qy,qz,g]");
  }
  return MakeAction(Eigen::Vector3d(flat[0], flat[1], flat[2]),
                    Eigen::Quaterniond(flat[3], flat[4], flat[5], flat[6]), flat[7], where);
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
