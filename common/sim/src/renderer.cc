#include "hilumi/sim/renderer.h"

#include <algorithm>
#include <array>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

namespace hilumi::sim {
namespace {

using Eigen::Vector3d;

struct Camera {
  Vector3d origin;
  Vector3d right, down, forward;  // camera axes in world coordinates
  double focal = 200.0;           // pixels

  // Depth along forward, and pixel coordinates.
  bool Project(const Vector3d& p, cv::Point2d& px, double& depth) const {
    const Vector3d d = p - origin;
    depth = forward.dot(d);
    if (depth < 0.005) return false;
    px.x = focal * right.dot(d) / depth + kImageSize / 2.0;
    px.y = focal * down.dot(d) / depth + kImageSize / 2.0;
    return true;
  }
};

struct Face {
  std::vector<Vector3d> corners;
  cv::Scalar color;
  bool cull = true;  // drop if facing away
};

const cv::Scalar kRed(40, 40, 210), kBlue(190, 90, 30), kYellow(30, 200, 230);
const cv::Scalar kGripper(70, 70, 75), kTableA(150, 178, 196), kTableB(136, 164, 184);
const Vector3d kLight = Vector3d(-0.3, -0.5, 1.0).normalized();

cv::Scalar BlockColor(BlockRole role) {
  switch (role) {
    case BlockRole::kPick:
      return kRed;
    case BlockRole::kTarget:
      return kBlue;
    case BlockRole::kDistractor:
      return kYellow;
  }
  return kRed;
}

// The six faces of a box centred at c with half-extents h, turned by R.
void AddBox(const Vector3d& c, const Vector3d& h, const Eigen::Matrix3d& r, cv::Scalar color,
            std::vector<Face>& faces) {
  std::array<Vector3d, 8> v;
  for (int i = 0; i < 8; ++i) {
    const Vector3d s((i & 1) ? 1 : -1, (i & 2) ? 1 : -1, (i & 4) ? 1 : -1);
    v[i] = c + r * s.cwiseProduct(h);
  }
  const int quads[6][4] = {{0, 1, 3, 2}, {4, 6, 7, 5}, {0, 4, 5, 1},
                           {2, 3, 7, 6}, {0, 2, 6, 4}, {1, 5, 7, 3}};
  for (const auto& q : quads) faces.push_back({{v[q[0]], v[q[1]], v[q[2]], v[q[3]]}, color});
}

Eigen::Matrix3d YawMatrix(double yaw) {
  return Eigen::AngleAxisd(yaw, Vector3d::UnitZ()).toRotationMatrix();
}

void AddGripper(const WorldState& s, bool with_palm, std::vector<Face>& faces) {
  const Eigen::Matrix3d r = s.gripper_orientation.toRotationMatrix();
  const Vector3d& p = s.gripper_position;
  const double half_gap = 0.004 + 0.026 * s.gripper_opening;
  for (int side : {-1, 1}) {
    const Vector3d finger = p + r * Vector3d(side * (half_gap + 0.004), 0, 0.025);
    AddBox(finger, {0.004, 0.009, 0.025}, r, kGripper, faces);
  }
  if (with_palm) AddBox(p + r * Vector3d(0, 0, 0.058), {0.036, 0.012, 0.008}, r, kGripper, faces);
}

void Draw(const Camera& cam, const WorldState& s, bool wrist, cv::Mat& img) {
  // Table tiles first (always beneath everything), then shadows.
  constexpr double kTile = 0.05;
  for (int i = -7; i < 7; ++i) {
    for (int j = -7; j < 7; ++j) {
      std::vector<cv::Point> poly;
      bool ok = true;
      for (auto [a, b] : {std::pair{0, 0}, {1, 0}, {1, 1}, {0, 1}}) {
        cv::Point2d px;
        double depth;
        if (!cam.Project({(i + a) * kTile, (j + b) * kTile, 0.0}, px, depth)) ok = false;
        poly.emplace_back(cvRound(px.x * 16), cvRound(px.y * 16));
      }
      if (ok) cv::fillConvexPoly(img, poly, ((i + j) & 1) ? kTableA : kTableB, cv::LINE_8, 4);
    }
  }
  auto shadow = [&](const Vector3d& c, double half, double yaw) {
    const Vector3d offset = Vector3d(-kLight.x(), -kLight.y(), 0) * (c.z() / kLight.z());
    std::vector<cv::Point> poly;
    for (auto [a, b] : {std::pair{-1, -1}, {1, -1}, {1, 1}, {-1, 1}}) {
      const Vector3d corner = c + offset + YawMatrix(yaw) * Vector3d(a * half, b * half, 0);
      cv::Point2d px;
      double depth;
      if (!cam.Project({corner.x(), corner.y(), 0.0005}, px, depth)) return;
      poly.emplace_back(cvRound(px.x * 16), cvRound(px.y * 16));
    }
    cv::fillConvexPoly(img, poly, cv::Scalar(95, 112, 125), cv::LINE_8, 4);
  };
  for (const Block& b : s.blocks) shadow(b.center, b.size / 2, b.yaw);
  shadow(s.gripper_position + Vector3d(0, 0, 0.03), 0.02, YawOf(s.gripper_orientation));

  std::vector<Face> faces;
  for (const Block& b : s.blocks) {
    AddBox(b.center, Vector3d::Constant(b.size / 2), YawMatrix(b.yaw), BlockColor(b.role), faces);
  }
  AddGripper(s, /*with_palm=*/!wrist, faces);

  struct Projected {
    std::vector<cv::Point> poly;
    double depth;
    cv::Scalar color;
  };
  std::vector<Projected> drawn;
  for (const Face& f : faces) {
    Vector3d centre = Vector3d::Zero();
    for (const auto& c : f.corners) centre += c;
    centre /= static_cast<double>(f.corners.size());
    const Vector3d normal = (f.corners[1] - f.corners[0]).cross(f.corners[2] - f.corners[1]);
    if (normal.dot(cam.origin - centre) <= 0) continue;  // back face
    Projected p;
    bool ok = true;
    for (const auto& c : f.corners) {
      cv::Point2d px;
      double depth;
      ok = ok && cam.Project(c, px, depth);
      p.poly.emplace_back(cvRound(px.x * 16), cvRound(px.y * 16));
    }
    if (!ok) continue;
    p.depth = (centre - cam.origin).norm();
    const double shade = 0.55 + 0.45 * std::max(0.0, normal.normalized().dot(kLight));
    p.color = f.color * shade;
    drawn.push_back(std::move(p));
  }
  std::sort(drawn.begin(), drawn.end(),
            [](const Projected& a, const Projected& b) { return a.depth > b.depth; });
  for (const Projected& p : drawn) cv::fillConvexPoly(img, p.poly, p.color, cv::LINE_AA, 4);
}

}  // namespace

cv::Mat Renderer::RenderThird(const WorldState& state) const {
  Camera cam;
  cam.origin = Vector3d(0.0, -0.50, 0.42);
  cam.forward = (Vector3d(0.0, 0.02, 0.0) - cam.origin).normalized();
  cam.right = cam.forward.cross(Vector3d::UnitZ()).normalized();
  cam.down = cam.forward.cross(cam.right);
  cam.focal = 230.0;
  cv::Mat img(kImageSize, kImageSize, CV_8UC3, cv::Scalar(60, 55, 50));
  Draw(cam, state, /*wrist=*/false, img);
  return img;
}

cv::Mat Renderer::RenderWrist(const WorldState& state) const {
  const Eigen::Matrix3d r = state.gripper_orientation.toRotationMatrix();
  Camera cam;
  cam.origin = state.gripper_position + r * Vector3d(0, -0.03, 0.075);
  cam.forward = (r * Vector3d(0, 0.35, -1)).normalized();
  cam.right = r * Vector3d::UnitX();
  cam.down = cam.forward.cross(cam.right);
  cam.focal = 120.0;
  cv::Mat img(kImageSize, kImageSize, CV_8UC3, cv::Scalar(60, 55, 50));
  Draw(cam, state, /*wrist=*/true, img);
  return img;
}

std::vector<uint8_t> EncodeJpeg(const cv::Mat& bgr, int quality) {
  std::vector<uint8_t> out;
  cv::imencode(".jpg", bgr, out, {cv::IMWRITE_JPEG_QUALITY, quality});
  return out;
}

}  // namespace hilumi::sim
