// Closed-loop simulator evaluation of a reference policy file, as `sim eval` and
// `hilumi demo` run it: the policy is queried with the positive advantage tag (SPEC, ACBC)
// and one chunk per re-plan.
#ifndef HILUMI_CLI_REFERENCE_EVAL_H_
#define HILUMI_CLI_REFERENCE_EVAL_H_

#include <Eigen/Core>

#include "hilumi/models/features.h"
#include "hilumi/models/reference_policy.h"
#include "hilumi/sim/episodes.h"

namespace hilumi::cli {

// `policy` must outlive the returned function.
inline sim::ChunkPolicy ReferenceChunkPolicy(const models::ReferencePolicy& policy, uint64_t seed) {
  return [&policy,
          seed](const sim::SimObservation& obs) -> Result<std::vector<dataset::PoseVector>> {
    HILUMI_ASSIGN_OR_RETURN(Eigen::VectorXd f,
                            models::ObservationFeatures(obs.wrist_jpeg, obs.third_jpeg, obs.qpos));
    HILUMI_ASSIGN_OR_RETURN(
        auto chunks, policy.Sample(f, obs.qpos, models::TaggedPromptText(obs.prompt, true), 1,
                                   seed * 1000003u + static_cast<uint64_t>(obs.frame)));
    return chunks.front();
  };
}

}  // namespace hilumi::cli

#endif  // HILUMI_CLI_REFERENCE_EVAL_H_
