// One training round, step by step, resumable (docs/trainer-bridge.md):
//
//   data       load D_0 and the round's unions; write advantage_mix.json, policy_mix.json
//   advantage  train psi_r from psi_{r-1} (round 0: psi_0 on D_0, which calibrates tau_A
//              per task: kappa_0 / 2)
//   labels     score every base frame with psi_r: kappa_r per task, b per frame
//   acbc       write the ACBC export (episodes + per-frame prompts c^b)
//   policy     train theta_r from theta_{r-1} on it (round 0: theta_0 on D_0)
//   tau_p      round 0 with held-out base data: tau_P per task (0.99 quantile of ES);
//              later rounds carry theta_0's
//   register   copy both models into the registry with their SHA-256 and lineage
//
// After each step `<work>/rounds/<r>/state.json` records what it made (paths, SHA-256,
// figures), written atomically. A restarted bridge skips every step whose record is there
// and whose files still hash the same, so a crash costs at most the step it interrupted.
// The state also records the round's inputs (the training settings of the configuration,
// the SHA-256 of D_0's, the held-out data's and round.json's manifests, the parent models'
// SHA-256): when any differs at the next run, the round starts over from its first step.
// Threading: one Run() at a time per work directory (the caller serialises).
#ifndef HILUMI_TRAINER_BRIDGE_ROUND_RUNNER_H_
#define HILUMI_TRAINER_BRIDGE_ROUND_RUNNER_H_

#include <atomic>
#include <cstdint>
#include <functional>
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "hilumi/base/file_util.h"
#include "hilumi/base/status.h"
#include "hilumi/trainer_bridge/config.h"

namespace hilumi::trainer_bridge {

// A registered model version (what hilumi/model_version announces).
struct RegisteredModel {
  std::string version;  // "<prefix>/r<r>/policy" or ".../advantage"
  bool policy = true;
  uint32_t round = 0;
  std::string task;
  std::string uri;     // absolute path in the registry
  std::string sha256;  // of the file
  double tau_p = 0;    // policy: tau_P of the task (0 if not calibrated)
  double tau_a = 0;    // advantage: kappa_0 / 2 of the task
};

struct RoundResult {
  uint32_t round = 0;
  RegisteredModel policy, advantage;
  std::vector<std::string> steps_run;      // in order
  std::vector<std::string> steps_skipped;  // done before a restart
  nlohmann::json state;                    // state.json as written
};

struct RunHooks {
  // A line of progress ("advantage: step 1200/3000, loss 0.0021").
  std::function<void(const std::string&)> progress = nullptr;
  // Called after each step is recorded; returning an error stops the run there (tests
  // use it to stand in for a crash).
  std::function<Status(const std::string& step)> after_step = nullptr;
  // When set, the run stops before its next step and an external trainer's command is
  // stopped (SIGTERM, then SIGKILL); the round resumes at the next run.
  const std::atomic<bool>* cancel = nullptr;
};

inline const std::vector<std::string>& RoundSteps() {
  static const std::vector<std::string> steps = {"data",   "advantage", "labels",  "acbc",
                                                 "policy", "tau_p",     "register"};
  return steps;
}

// Takes <work_dir>/bridge.lock (creating work_dir): one bridge process per work_dir, so two
// bridges (or a service and a `--round` run) never prepare or resume the same round at once.
// Held while the returned lock lives; FAILED_PRECONDITION, naming the holder's process id,
// when another holds it. The kernel releases it when the holder exits, however it ends.
Result<FileLock> LockWorkDir(const BridgeConfig& config);

// Runs (or resumes) round `round` of `config`.
Result<RoundResult> RunRound(const BridgeConfig& config, uint32_t round, const RunHooks& hooks);

// The registered models of a round, read back from the registry (lineage.json), e.g.
// to plan the next round with them; NOT_FOUND if the round is not registered.
Result<RoundResult> ReadRegistered(const BridgeConfig& config, uint32_t round);

// The newest registered round below `below` (all rounds when UINT32_MAX), scanning the
// registry's r<N> directories; NOT_FOUND if there is none.
Result<RoundResult> NewestRegistered(const BridgeConfig& config, uint32_t below);

// Takes a registered round out of the registry (lineage.json becomes lineage.withdrawn.json,
// the model files stay): for a round aborted while it was trained, so that no later round
// continues from its models.
Status WithdrawRegistered(const BridgeConfig& config, uint32_t round, const std::string& why);

// The version id of a round's model: "<prefix>/r<r>/policy".
std::string VersionId(const BridgeConfig& config, uint32_t round, bool policy);

}  // namespace hilumi::trainer_bridge

#endif  // HILUMI_TRAINER_BRIDGE_ROUND_RUNNER_H_
