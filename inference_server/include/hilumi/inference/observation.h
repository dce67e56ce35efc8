// Conversions between the dataset's episode rows and the wire types:
// poses (8-vectors <-> msg::ActionPose) and an episode frame as the
// msg::Observation a station would have sent for it (replay, `hilumi query`).
// Threading: free functions, no shared state.
#ifndef HILUMI_INFERENCE_OBSERVATION_H_
#define HILUMI_INFERENCE_OBSERVATION_H_

#include <cstddef>

#include "hilumi/base/status.h"
#include "hilumi/dataset/episode.h"
#include "hilumi/inference.h"

namespace hilumi::inference {

// [px, py, pz, qw, qx, qy, qz, g] <-> msg::ActionPose (docs/conventions.md).
msg::ActionPose PoseToMsg(const dataset::PoseVector& v);
dataset::PoseVector PoseFromMsg(const msg::ActionPose& p);

// Frame `t` of `episode` as an observation: both images as stored (their
// encoding and size read from the bytes), qpos[t] as the state, the episode's
// site/station/id and task. OUT_OF_RANGE-style INVALID_ARGUMENT for a frame
// past the end; INVALID_ARGUMENT for an image that does not decode.
Result<msg::Observation> ObservationFromEpisode(const dataset::Episode& episode, size_t t);

}  // namespace hilumi::inference

#endif  // HILUMI_INFERENCE_OBSERVATION_H_
