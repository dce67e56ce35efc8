#include "hilumi/dataset/episode.h"

#include <array>
#include <cmath>
#include <string>

#include "hilumi/math/action.h"

namespace hilumi::dataset {

std::string_view EpisodeStreamName(EpisodeStream stream) {
  switch (stream) {
    case EpisodeStream::kBase:
      return "base";
    case EpisodeStream::kAdvantage:
      return "advantage";
    case EpisodeStream::kPolicy:
      return "policy";
  }
  return "unknown";
}

Result<EpisodeStream> ParseEpisodeStream(std::string_view name) {
  if (name == "base") return EpisodeStream::kBase;
  if (name == "advantage") return EpisodeStream::kAdvantage;
  if (name == "policy") return EpisodeStream::kPolicy;
  return InvalidArgumentError("stream '" + std::string(name) +
                              "' is not one of base, advantage, policy");
}

Status ValidateEpisodeId(std::string_view id) {
  if (id.empty() || id.size() > 128) {
    return InvalidArgumentError("episode id '" + std::string(id) +
                                "' must have 1 to 128 characters");
  }
  for (char c : id) {
    const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
                    c == '_' || c == '-' || c == '.';
    if (!ok) {
      return InvalidArgumentError("episode id '" + std::string(id) +
                                  "' may only contain letters, digits, '_', '-' and '.'");
    }
  }
  return Status::Ok();
}

std::string EpisodeFileName(std::string_view episode_id) {
  return "episode_" + std::string(episode_id) + ".hdf5";
}

std::string PoseDefect(const PoseVector& pose) {
  std::array<double, kPoseSize> flat;
  for (int i = 0; i < kPoseSize; ++i) flat[i] = pose[i];
  return math::ActionDefect(flat);
}

namespace {

Status CheckPose(const PoseVector& pose, const char* array, size_t frame) {
  const std::string why = PoseDefect(pose);
  if (why.empty()) return Status::Ok();
  return InvalidArgumentError(std::string(array) + "[" + std::to_string(frame) + "]: " + why);
}

}  // namespace

Status ValidateEpisode(const Episode& e) {
  HILUMI_RETURN_IF_ERROR(ValidateEpisodeId(e.meta.episode_id));
  const size_t n = e.qpos.size();
  if (n == 0) return InvalidArgumentError("episode " + e.meta.episode_id + ": no frames");
  auto same = [&](size_t m, const char* what) -> Status {
    if (m == n) return Status::Ok();
    return InvalidArgumentError("episode " + e.meta.episode_id + ": " + what + " has " +
                                std::to_string(m) + " frames, qpos has " + std::to_string(n));
  };
  HILUMI_RETURN_IF_ERROR(same(e.action.size(), "action"));
  HILUMI_RETURN_IF_ERROR(same(e.timestamp.size(), "timestamp"));
  HILUMI_RETURN_IF_ERROR(same(e.frame_id.size(), "frame_id"));
  HILUMI_RETURN_IF_ERROR(same(e.wrist.size(), "wrist images"));
  HILUMI_RETURN_IF_ERROR(same(e.third.size(), "third images"));
  if (e.meta.task.empty()) {
    return InvalidArgumentError("episode " + e.meta.episode_id + ": empty task prompt");
  }
  if (!(e.meta.fps > 0.0) || !std::isfinite(e.meta.fps)) {
    return InvalidArgumentError("episode " + e.meta.episode_id + ": fps must be > 0");
  }
  if (e.action_tail.size() > kMaxActionTail) {
    return InvalidArgumentError("episode " + e.meta.episode_id + ": action tail of " +
                                std::to_string(e.action_tail.size()) + " actions, at most " +
                                std::to_string(kMaxActionTail));
  }
  for (size_t j = 0; j < e.action_tail.size(); ++j) {
    HILUMI_RETURN_IF_ERROR(CheckPose(e.action_tail[j], "action_tail", j));
  }
  for (size_t t = 0; t < n; ++t) {
    HILUMI_RETURN_IF_ERROR(CheckPose(e.qpos[t], "qpos", t));
    HILUMI_RETURN_IF_ERROR(CheckPose(e.action[t], "action", t));
    if (!std::isfinite(e.timestamp[t]) || (t > 0 && !(e.timestamp[t] > e.timestamp[t - 1]))) {
      return InvalidArgumentError("timestamp[" + std::to_string(t) +
                                  "]: not finite or not strictly after the previous frame");
    }
    if (e.wrist[t].empty() || e.third[t].empty()) {
      return InvalidArgumentError("images[" + std::to_string(t) + "]: empty image");
    }
  }
  return Status::Ok();
}

}  // namespace hilumi::dataset
