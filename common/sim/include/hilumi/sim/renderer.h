// Renders the simulated scene into the two cameras of a UMI station.
//
// Both views are 224x224 BGR (OpenCV's order), drawn with a small painter's
// algorithm over convex faces: a checkered table, the cubes with shaded
// faces and shadows, and the gripper. The third-person camera is fixed in
// front of the table; the wrist camera rides on the gripper 7 cm above the
// fingertips, looking down along the gripper, so it turns with the gripper
// and shows the fingers open or closed.
// Threading: Render*() are const and touch no shared state.
#ifndef HILUMI_SIM_RENDERER_H_
#define HILUMI_SIM_RENDERER_H_

#include <opencv2/core.hpp>

#include "hilumi/sim/world.h"

namespace hilumi::sim {

inline constexpr int kImageSize = 224;

class Renderer {
 public:
  cv::Mat RenderThird(const WorldState& state) const;
  cv::Mat RenderWrist(const WorldState& state) const;
};

// JPEG bytes of a BGR image (quality 0-100), as stations publish camera frames.
std::vector<uint8_t> EncodeJpeg(const cv::Mat& bgr, int quality = 90);

}  // namespace hilumi::sim

#endif  // HILUMI_SIM_RENDERER_H_
