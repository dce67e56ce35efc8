// What one training round is made of, and the files the bridge prepares from it
// (docs/trainer-bridge.md):
//
//   advantage data of round r: Mix(D^A_r, U_{j<r} D^A_j), D^A_0 = D_0
//   policy data of round r:    Mix(D^P_r, U_{j<r} D^P_j), D^P_0 = D_0
//   round 0:                   psi_0 and theta_0 on D_0 alone
//
// D^A_r and U_{j<r} D^A_j come from the coordinator's cumulative union of round r
// (rounds/<r>/union/<stream>/, every entry with its round), D_0 from the bridge's
// base_data. A Mix manifest lists both sets with each episode's draw probability under
// Mix with frames drawn uniformly inside a set (alpha * L_e / frames(new), or
// (1 - alpha) * L_e / frames(history)), which is how the reference trainer draws; the
// advantage manifest adds each episode's progress targets z_t (base: t/(L-1); segment:
// t/(L-1) * L/Lbar_0).
// Threading: free functions.
#ifndef HILUMI_TRAINER_BRIDGE_ROUND_DATA_H_
#define HILUMI_TRAINER_BRIDGE_ROUND_DATA_H_

#include <cstdint>
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "hilumi/base/status.h"
#include "hilumi/models/calibration.h"
#include "hilumi/models/training_data.h"

namespace hilumi::trainer_bridge {

// Episodes of one round's training, loaded with their features.
struct RoundData {
  uint32_t round = 0;
  std::vector<models::DatasetData> datasets;     // owns the episodes
  std::vector<const models::EpisodeData*> base;  // D_0
  std::vector<const models::EpisodeData*> advantage_new, advantage_history;
  std::vector<const models::EpisodeData*> policy_new, policy_history;
};

// Loads D_0 and, for r >= 1, the unions of rounds/<r>/round.json under coordinator_data:
// entries of round r are new, earlier rounds' are history, D_0 joins both histories.
// Segments of fewer than 2 frames are refused (no progress scale). `progress` as LoadDataset.
Result<RoundData> LoadRoundData(
    uint32_t round, const std::string& base_data, const std::string& coordinator_data,
    const std::string& task,
    const std::function<void(const std::string&, size_t, size_t)>& progress = nullptr);

// {"schema": "hilumi.mix", "alpha", "new": {"frames", "episodes": [...]}, "history": {...}}
// with per episode {"file", "episode_id", "stream", "round", "frames", "probability"} and,
// for the advantage manifest (mean_base_length > 0), "progress": [z_0 .. z_{L-1}].
Result<nlohmann::json> MixManifest(const std::vector<const models::EpisodeData*>& fresh,
                                   const std::vector<const models::EpisodeData*>& history,
                                   double alpha, double mean_base_length);

// Mean length of the base episodes (Lbar_0).
Result<double> MeanBaseLength(const std::vector<const models::EpisodeData*>& base);

// The ACBC export (docs/trainer-bridge.md, "openpi"): dir/episodes/ holds the policy
// data's HDF5 files (hard links, copies across file systems) and dir/acbc.json lists
// each with its Mix probability and its per-frame prompt c^b (runs of equal prompts:
// [{"from", "to", "prompt"}], to exclusive), plus kappa_r per task and the tags.
struct AcbcExportOptions {
  std::string positive_tag;
  std::string negative_tag;
  double alpha = 0.5;
  bool plain_bc = false;  // every frame positive
};
Result<nlohmann::json> WriteAcbcExport(const std::string& dir, const RoundData& data,
                                       const models::BaseLabelsByTask& labels,
                                       const AcbcExportOptions& options);

// c^b with configurable tags: "<instruction> <tag>".
std::string PromptWithTag(const std::string& instruction, const std::string& tag);

}  // namespace hilumi::trainer_bridge

#endif  // HILUMI_TRAINER_BRIDGE_ROUND_DATA_H_
