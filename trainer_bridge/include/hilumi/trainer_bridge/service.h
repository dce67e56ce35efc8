// The trainer bridge as a DDS service (`hilumi trainer-bridge`, docs/trainer-bridge.md).
//
// On start it makes sure round 0 is registered (psi_0, theta_0, tau_A and tau_P from D_0;
// RunRound(0), resumed if a run was cut) and announces the newest registered versions on
// hilumi/model_version (transient-local: servers that start later load them too). Then,
// every poll interval, it asks the coordinator for its rounds (admin verb round.list):
// the first round of its task that is ready, or training (a bridge that crashed mid-round
// resumes it), is taken with round.training, run with RunRound(r) on this thread, its
// models announced and the round reported with round.done. A failed run hands the round
// back with round.ready and its cause, and is tried again after `retry_after`.
// Threading: Run() blocks the calling thread until `stop` is set; nothing runs on the
// participant's executor but the requester's replies.
#ifndef HILUMI_TRAINER_BRIDGE_SERVICE_H_
#define HILUMI_TRAINER_BRIDGE_SERVICE_H_

#include <atomic>
#include <chrono>
#include <functional>
#include <string>

#include "hilumi/base/status.h"
#include "hilumi/trainer_bridge/config.h"
#include "hilumi/trainer_bridge/round_runner.h"
#include "hilumi/transport/participant.h"

namespace hilumi::trainer_bridge {

struct ServiceOptions {
  std::chrono::milliseconds poll{1000};
  std::chrono::milliseconds admin_budget{5000};
  std::chrono::milliseconds retry_after{30000};
  // Progress and events, one line each (the CLI prints them on stderr).
  std::function<void(const std::string&)> log = nullptr;
  // After each registered round (the demo and tests watch it).
  std::function<void(const RoundResult&)> on_registered = nullptr;
};

// Runs the bridge until `stop` becomes true. Returns an error only for what retrying
// cannot mend (a bad configuration, round 0 failing, a participant that cannot publish).
Status RunBridgeService(transport::Participant& participant, const BridgeConfig& config,
                        const ServiceOptions& options, const std::atomic<bool>& stop);

}  // namespace hilumi::trainer_bridge

#endif  // HILUMI_TRAINER_BRIDGE_SERVICE_H_
