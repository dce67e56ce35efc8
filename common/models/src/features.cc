#include "hilumi/models/features.h"

#include <cctype>
#include <cmath>
#include <opencv2/imgproc.hpp>

#include "hilumi/dataset/image.h"

namespace hilumi::models {
namespace {

constexpr int kSmall = 56;

// Hue class of a saturated pixel (OpenCV hue is 0..179), or -1.
int HueClass(int h) {
  if (h < 8 || h >= 170) return 0;  // red
  if (h < 35) return 1;             // orange / yellow
  if (h < 80) return 2;             // green
  if (h < 100) return 3;            // cyan
  if (h < 140) return 4;            // blue
  return 5;                         // magenta
}

Status CameraFeatures(std::span<const uint8_t> encoded, const char* name, double* out) {
  auto decoded = dataset::DecodeImage(encoded);
  if (!decoded.ok()) {
    return InvalidArgumentError(std::string(name) + " image (" + std::to_string(encoded.size()) +
                                " bytes): " + decoded.status().message());
  }
  if (!decoded->warning.empty()) {
    return InvalidArgumentError(std::string(name) +
                                " image: corrupt, libjpeg warns: " + decoded->warning);
  }
  const cv::Mat& bgr = decoded->bgr;
  cv::Mat small, hsv, grey, thumb;
  cv::resize(bgr, small, cv::Size(kSmall, kSmall), 0, 0, cv::INTER_AREA);
  cv::cvtColor(small, hsv, cv::COLOR_BGR2HSV);
  double mass[kColourClasses] = {}, sx[kColourClasses] = {}, sy[kColourClasses] = {};
  for (int y = 0; y < kSmall; ++y) {
    const cv::Vec3b* row = hsv.ptr<cv::Vec3b>(y);
    for (int x = 0; x < kSmall; ++x) {
      const int h = row[x][0], s = row[x][1], v = row[x][2];
      int cls = -1;
      if (s > 90 && v > 50) {
        cls = HueClass(h);
      } else if (v < 95 && s < 70) {
        cls = 6;  // dark, unsaturated: the gripper
      }
      if (cls < 0) continue;
      mass[cls] += 1;
      sx[cls] += (x + 0.5) / kSmall * 2 - 1;
      sy[cls] += (y + 0.5) / kSmall * 2 - 1;
    }
  }
  const double pixels = kSmall * kSmall;
  for (int c = 0; c < kColourClasses; ++c) {
    out[3 * c] = mass[c] / pixels;
    out[3 * c + 1] = mass[c] > 0 ? sx[c] / mass[c] : 0.0;
    out[3 * c + 2] = mass[c] > 0 ? sy[c] / mass[c] : 0.0;
  }
  cv::cvtColor(small, grey, cv::COLOR_BGR2GRAY);
  cv::resize(grey, thumb, cv::Size(4, 4), 0, 0, cv::INTER_AREA);
  for (int i = 0; i < 16; ++i)
    out[3 * kColourClasses + i] = thumb.at<uint8_t>(i / 4, i % 4) / 255.0;
  return Status::Ok();
}

}  // namespace

FeatureBlock BlockOf(int index) {
  if (index >= kProprioOffset) return FeatureBlock::kProprio;
  return index % kPerCamera < 3 * kColourClasses ? FeatureBlock::kColourMoments
                                                 : FeatureBlock::kThumbnail;
}

Result<Eigen::VectorXd> ObservationFeatures(std::span<const uint8_t> wrist_image,
                                            std::span<const uint8_t> third_image,
                                            const dataset::PoseVector& qpos) {
  Eigen::VectorXd f(kFeatureSize);
  HILUMI_RETURN_IF_ERROR(CameraFeatures(wrist_image, "wrist", f.data()));
  HILUMI_RETURN_IF_ERROR(CameraFeatures(third_image, "third", f.data() + kPerCamera));
  for (int i = 0; i < dataset::kPoseSize; ++i) {
    if (!std::isfinite(qpos[i])) {
      return InvalidArgumentError("qpos[" + std::to_string(i) + "]: not finite");
    }
    f[kProprioOffset + i] = qpos[i];
  }
  return f;
}

Eigen::VectorXd PromptEmbedding(const std::string& prompt) {
  Eigen::VectorXd e = Eigen::VectorXd::Zero(kPromptEmbedding);
  std::string word;
  auto flush = [&] {
    if (word.empty()) return;
    uint32_t h = 2166136261u;  // FNV-1a
    for (unsigned char c : word) h = (h ^ c) * 16777619u;
    e[h % kPromptEmbedding] += ((h >> 16) & 1) ? 1.0 : -1.0;
    word.clear();
  };
  for (char c : prompt) {
    if (std::isalnum(static_cast<unsigned char>(c))) {
      word += static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    } else {
      flush();
    }
  }
  flush();
  const double n = e.norm();
  if (n > 0) e /= n;
  return e;
}

}  // namespace hilumi::models
