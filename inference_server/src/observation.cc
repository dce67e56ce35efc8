#include "hilumi/inference/observation.h"

#include <string>

#include "hilumi/dataset/image.h"

namespace hilumi::inference {
namespace {

Status FillImage(const std::vector<uint8_t>& bytes, const char* camera, msg::Image* image) {
  HILUMI_ASSIGN_OR_RETURN(dataset::DecodedImage decoded, dataset::DecodeImage(bytes));
  if (!decoded.warning.empty()) {
    return InvalidArgumentError(std::string(camera) + " image: " + decoded.warning);
  }
  const bool png = bytes.size() >= 4 && bytes[0] == 0x89 && bytes[1] == 'P';
  image->camera(camera);
  image->encoding(png ? "png" : "jpeg");
  image->width(static_cast<uint32_t>(decoded.bgr.cols));
  image->height(static_cast<uint32_t>(decoded.bgr.rows));
  image->data(bytes);
  return Status::Ok();
}

}  // namespace

msg::ActionPose PoseToMsg(const dataset::PoseVector& v) {
  msg::ActionPose p;
  p.position().x(v[0]);
  p.position().y(v[1]);
  p.position().z(v[2]);
  p.orientation().w(v[3]);
  p.orientation().x(v[4]);
  p.orientation().y(v[5]);
  p.orientation().z(v[6]);
  p.gripper(v[7]);
  return p;
}

dataset::PoseVector PoseFromMsg(const msg::ActionPose& p) {
  return {static_cast<float>(p.position().x()),    static_cast<float>(p.position().y()),
          static_cast<float>(p.position().z()),    static_cast<float>(p.orientation().w()),
          static_cast<float>(p.orientation().x()), static_cast<float>(p.orientation().y()),
          static_cast<float>(p.orientation().z()), static_cast<float>(p.gripper())};
}

Result<msg::Observation> ObservationFromEpisode(const dataset::Episode& episode, size_t t) {
  if (t >= episode.size()) {
    return InvalidArgumentError("frame " + std::to_string(t) + " is past the end of episode " +
                                episode.meta.episode_id + " (" + std::to_string(episode.size()) +
                                " frames)");
  }
  msg::Observation o;
  o.id().site(episode.meta.site);
  o.id().station(episode.meta.station);
  o.id().episode(episode.meta.episode_id);
  o.id().frame(t);
  o.task(episode.meta.task);
  const auto ns = static_cast<int64_t>(episode.timestamp[t] * 1e9);
  o.capture_ns(ns);
  o.pose_ns(ns);
  HILUMI_RETURN_IF_ERROR(FillImage(episode.wrist[t], "wrist", &o.wrist()));
  HILUMI_RETURN_IF_ERROR(FillImage(episode.third[t], "third", &o.third()));
  o.state(PoseToMsg(episode.qpos[t]));
  return o;
}

}  // namespace hilumi::inference
