// Observation features for the built-in reference models.
//
// A fixed descriptor (no learning, no downloads), computed the same way at
// training and at inference:
//   per camera (wrist, then third), from the image shrunk to 56x56:
//     - for each of 6 hue classes of saturated pixels (red, orange/yellow,
//       green, cyan, blue, magenta) and for dark unsaturated pixels (the
//       gripper): pixel fraction and mean x, y in [-1, 1]   (7 x 3 = 21)
//     - a 4x4 grey thumbnail in [0, 1]                       (16)
//   then the proprioception: px, py, pz, qw, qx, qy, qz, gripper   (8)
// D = 2 * 37 + 8 = 82. Images are the encoded frames (JPEG or PNG) as they
// arrive from a camera or an episode file, decoded by dataset::DecodeImage();
// a frame that does not decode, or decodes only with a libjpeg warning about
// corrupt data, is an error.
// Threading: free functions, no shared state.
#ifndef HILUMI_MODELS_FEATURES_H_
#define HILUMI_MODELS_FEATURES_H_

#include <Eigen/Core>
#include <cstdint>
#include <span>
#include <string>

#include "hilumi/base/status.h"
#include "hilumi/dataset/episode.h"

namespace hilumi::models {

inline constexpr int kColourClasses = 7;
inline constexpr int kPerCamera = kColourClasses * 3 + 16;
inline constexpr int kProprioOffset = 2 * kPerCamera;
inline constexpr int kFeatureSize = kProprioOffset + dataset::kPoseSize;
// Names the descriptor; a model file records it and refuses to load against another.
inline constexpr const char* kFeatureSpec = "hilumi.features.colour-moments-thumb.v1/82";

// Which block a feature index belongs to (for per-block distance weights).
enum class FeatureBlock { kColourMoments, kThumbnail, kProprio };
FeatureBlock BlockOf(int index);

// Features of one observation; an image that does not decode is an error.
Result<Eigen::VectorXd> ObservationFeatures(std::span<const uint8_t> wrist_image,
                                            std::span<const uint8_t> third_image,
                                            const dataset::PoseVector& qpos);

// Hashed bag-of-words embedding of an instruction (lower-cased words), unit length.
inline constexpr int kPromptEmbedding = 16;
Eigen::VectorXd PromptEmbedding(const std::string& prompt);

}  // namespace hilumi::models

#endif  // HILUMI_MODELS_FEATURES_H_
