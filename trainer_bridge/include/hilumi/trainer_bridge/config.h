// The trainer bridge's configuration (bridge.yaml), docs/trainer-bridge.md.
//
// What a bridge trains for: one task, from the coordinator's round directories
// (`coordinator_data`, a path the bridge shares with the coordinator) and the base
// demonstrations D_0 (`base_data`). Its own files: `work_dir` (each round's prepared
// data, step state and logs; a restarted bridge resumes from it) and `registry` (the
// registered model versions with their lineage).
// Threading: plain data.
#ifndef HILUMI_TRAINER_BRIDGE_CONFIG_H_
#define HILUMI_TRAINER_BRIDGE_CONFIG_H_

#include <cstdint>
#include <string>

#include "hilumi/base/status.h"
#include "hilumi/math/advantage.h"
#include "hilumi/models/advantage_model.h"
#include "hilumi/models/calibration.h"
#include "hilumi/models/reference_policy.h"

namespace hilumi::trainer_bridge {

enum class TrainerKind { kReference, kCommand };

// An external trainer: one shell command per model, run with /bin/sh -c after its
// {placeholders} are replaced by shell-quoted values (docs/trainer-bridge.md lists them).
struct CommandTrainer {
  std::string advantage;            // trains psi_r: writes {out} and the base scores {scores_out}
  std::string policy;               // trains theta_r from the ACBC export: writes {out}
  int64_t time_limit_s = 6 * 3600;  // then the command's process group is killed
  // SPEC's training figures (the paper's openpi runs), handed to the commands.
  double policy_lr = 1e-5;
  double advantage_lr = 5e-5;
  int64_t warmup_steps = 500;
  int64_t batch = 128;
  double weight_decay = 1e-10;
  int64_t steps = 5000;
};

struct BridgeConfig {
  std::string id = "trainer-bridge";
  std::string coordinator_id = "coordinator";
  std::string task;              // instruction c of the rounds it trains
  std::string coordinator_data;  // the coordinator's --data directory
  std::string base_data;         // D_0
  std::string heldout_data;      // held-out base demos for tau_P (optional)
  std::string work_dir;
  std::string registry;
  std::string admin_token;            // read from admin_token_file
  std::string version_prefix;         // model versions "<prefix>/r<r>/policy"; default: "task"
  std::string backend = "reference";  // what servers load the models with
  std::string positive_tag = math::kPositiveTag;
  std::string negative_tag = math::kNegativeTag;
  double alpha = math::kDefaultAlpha;
  double eta = math::kDefaultEta;
  size_t horizon_k = math::kDefaultHorizonK;
  uint64_t seed = 1;
  double tau_p_quantile = 0.99;  // of ES over the held-out base data
  double fixed_tau_p = 0.0;      // > 0: use this tau_P instead of calibrating one
  bool plain_bc = false;         // SFT baseline: no advantage labels
  TrainerKind kind = TrainerKind::kReference;
  models::AdvantageTrainOptions advantage;  // reference kind
  models::PolicyTrainOptions policy;        // reference kind
  CommandTrainer command;                   // command kind
};

// Reads and checks bridge.yaml; relative paths are taken from the file's directory.
Result<BridgeConfig> LoadBridgeConfig(const std::string& path);
// The checks LoadBridgeConfig makes, for configurations built in code.
Status ValidateBridgeConfig(const BridgeConfig& config);

}  // namespace hilumi::trainer_bridge

#endif  // HILUMI_TRAINER_BRIDGE_CONFIG_H_
