// Request validation shared by every backend (backend.h).
#include <string>

#include "hilumi/inference/backend.h"
#include "hilumi/math/action.h"

namespace hilumi::inference {
namespace {

Status CheckImage(const msg::Image& image, const std::string& where) {
  if (image.data().empty()) return InvalidArgumentError(where + ".data is empty");
  if (image.data().size() > kMaxImageBytes) {
    return InvalidArgumentError(where + ".data has " + std::to_string(image.data().size()) +
                                " bytes, more than the limit of " + std::to_string(kMaxImageBytes));
  }
  if (image.encoding() != "jpeg" && image.encoding() != "png") {
    return InvalidArgumentError(where + ".encoding must be \"jpeg\" or \"png\", got \"" +
                                image.encoding() + "\"");
  }
  if (image.width() == 0 || image.height() == 0 || image.width() > kMaxImageSide ||
      image.height() > kMaxImageSide) {
    return InvalidArgumentError(where + " declares " + std::to_string(image.width()) + "x" +
                                std::to_string(image.height()) + " pixels; sides must be 1.." +
                                std::to_string(kMaxImageSide));
  }
  return Status::Ok();
}

// The system's one pose rule (math/action.h): finite, within
// math::kMaxPositionMetres, a unit quaternion, gripper in [0, 1].
Status CheckPose(const msg::ActionPose& p, const std::string& where) {
  const double flat[] = {p.position().x(),    p.position().y(),    p.position().z(),
                         p.orientation().w(), p.orientation().x(), p.orientation().y(),
                         p.orientation().z(), p.gripper()};
  const std::string why = math::ActionDefect(flat);
  if (why.empty()) return Status::Ok();
  return InvalidArgumentError(where + ": " + why);
}

Status CheckObservation(const msg::Observation& o, const std::string& where) {
  HILUMI_RETURN_IF_ERROR(CheckImage(o.wrist(), where + ".wrist"));
  HILUMI_RETURN_IF_ERROR(CheckImage(o.third(), where + ".third"));
  return CheckPose(o.state(), where + ".state");
}

}  // namespace

Status ValidatePolicyRequest(const msg::PolicyRequest& request) {
  if (request.num_samples() < 2 || request.num_samples() > kMaxSamples) {
    return InvalidArgumentError("num_samples must be 2.." + std::to_string(kMaxSamples) + ", got " +
                                std::to_string(request.num_samples()));
  }
  if (request.chunk_length() < 1 || request.chunk_length() > kMaxChunkLength) {
    return InvalidArgumentError("chunk_length must be 1.." + std::to_string(kMaxChunkLength) +
                                ", got " + std::to_string(request.chunk_length()));
  }
  return CheckObservation(request.observation(), "observation");
}

Status ValidateAdvantageRequest(const msg::AdvantageRequest& request) {
  if (request.horizon_k() < 1) return InvalidArgumentError("horizon_k must be >= 1, got 0");
  HILUMI_RETURN_IF_ERROR(CheckObservation(request.earlier(), "earlier"));
  return CheckObservation(request.current(), "current");
}

}  // namespace hilumi::inference
