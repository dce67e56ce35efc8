#include "hilumi/trainer_bridge/service.h"

#include <cstdint>
#include <cstdio>
#include <map>
#include <thread>

#include "hilumi/coordinator/admin_client.h"
#include "hilumi/transport/core.h"
#include "hilumi/transport/topics.h"

namespace hilumi::trainer_bridge {

namespace {

using Clock = std::chrono::steady_clock;

msg::ModelVersion Announcement(const BridgeConfig& c, const RegisteredModel& m) {
  msg::ModelVersion v;
  v.model_version(m.version);
  v.kind(m.policy ? msg::ModelKind::MODEL_POLICY : msg::ModelKind::MODEL_ADVANTAGE);
  v.round(m.round);
  v.task(m.task);
  v.backend(c.backend);
  v.uri(m.uri);
  v.sha256(m.sha256);
  v.tau_p(m.tau_p);
  v.tau_a(m.tau_a);
  v.created_ns(transport::UnixNanos());
  return v;
}

class Service {
 public:
  Service(transport::Participant& p, const BridgeConfig& c, const ServiceOptions& o,
          const std::atomic<bool>& stop)
      : participant_(p), c_(c), o_(o), stop_(stop) {}

  Status Run() {
    HILUMI_ASSIGN_OR_RETURN(announcer_, participant_.CreatePublisher<msg::ModelVersion>(
                                            transport::topics::kModelVersion));
    HILUMI_ASSIGN_OR_RETURN(admin_, coordinator::AdminClient::Create(
                                        participant_, c_.id, c_.coordinator_id, c_.admin_token));
    // Round 0 from D_0: nothing can be collected without theta_0 and psi_0.
    auto r0 = ReadRegistered(c_, 0);
    if (!r0.ok()) {
      Log("round 0: training psi_0 and theta_0 on D_0 (" + c_.base_data + ")");
      RunHooks hooks;
      hooks.progress = o_.log;
      hooks.cancel = &stop_;
      r0 = RunRound(c_, 0, hooks);
      if (!r0.ok()) return r0.status().WithContext("round 0");
      if (o_.on_registered) o_.on_registered(*r0);
    }
    // Announce the newest registered round (late servers learn it from the history).
    HILUMI_ASSIGN_OR_RETURN(RoundResult newest, NewestRegistered(c_, UINT32_MAX));
    HILUMI_RETURN_IF_ERROR(Announce(newest));
    while (!stop_.load()) {
      Poll();
      const auto until = Clock::now() + o_.poll;
      while (!stop_.load() && Clock::now() < until) {
        std::this_thread::sleep_for(std::chrono::milliseconds(50));
      }
    }
    return Status::Ok();
  }

 private:
  void Log(const std::string& line) {
    if (o_.log) o_.log(line);
  }

  Status Announce(const RoundResult& r) {
    for (const RegisteredModel* m : {&r.advantage, &r.policy}) {
      HILUMI_RETURN_IF_ERROR(announcer_->Publish(Announcement(c_, *m)));
      char line[300];
      std::snprintf(line, sizeof line, "announced %s (sha256 %.12s, %s %.4f)", m->version.c_str(),
                    m->sha256.c_str(), m->policy ? "tau_P" : "tau_A",
                    m->policy ? m->tau_p : m->tau_a);
      Log(line);
    }
    return Status::Ok();
  }

  void Poll() {
    auto list = admin_->Call("round.list", nlohmann::json::object(), o_.admin_budget);
    if (!list.ok()) {
      if (list.status().message() != last_error_) Log("coordinator: " + list.status().message());
      last_error_ = list.status().message();
      return;
    }
    last_error_.clear();
    for (const auto& r : (*list)["rounds"]) {
      const std::string phase = r.value("phase", "");
      if (r.value("task", "") != c_.task || (phase != "ready" && phase != "training")) continue;
      const uint32_t round = r.value("round", 0u);
      const auto retry = retry_at_.find(round);
      if (retry != retry_at_.end() && Clock::now() < retry->second) continue;
      Train(round, phase);
      return;  // one round per poll; the list is asked again
    }
  }

  void Train(uint32_t round, const std::string& phase) {
    const std::string tag = "round " + std::to_string(round);
    if (phase == "ready") {
      auto taken = admin_->Call("round.training", {{"round", round}}, o_.admin_budget);
      if (!taken.ok()) {
        Log(tag + ": could not take it for training: " + taken.status().message());
        return;
      }
      Log(tag + ": ready; training");
    } else {
      Log(tag + ": is training (a bridge run was cut); resuming it");
    }
    RunHooks hooks;
    hooks.progress = o_.log;
    hooks.cancel = &stop_;
    auto result = RunRound(c_, round, hooks);
    if (!result.ok() && stop_.load()) {
      Log(tag + ": stopped; it stays training and resumes at the next start (" +
          result.status().message() + ")");
      return;
    }
    if (!result.ok()) {
      const std::string cause = "training failed: " + result.status().message();
      Log(tag + ": " + cause + "; handing it back, next try in " +
          std::to_string(o_.retry_after.count() / 1000) + " s");
      retry_at_[round] = Clock::now() + o_.retry_after;
      auto back = admin_->Call("round.ready", {{"round", round}, {"cause", cause.substr(0, 2000)}},
                               o_.admin_budget);
      if (!back.ok()) Log(tag + ": round.ready: " + back.status().message());
      return;
    }
    if (!result->steps_skipped.empty()) {
      std::string skipped;
      for (const auto& s : result->steps_skipped) skipped += (skipped.empty() ? "" : ", ") + s;
      Log(tag + ": resumed; steps already done: " + skipped);
    }
    // An admin may have aborted the round while it was trained: its models are withdrawn,
    // never announced, and no later round continues from them.
    auto now = admin_->Call("round.status", {{"round", round}}, o_.admin_budget);
    if (now.ok() && now->value("phase", "") == "aborted") {
      const Status w = WithdrawRegistered(c_, round, "round aborted while it was trained");
      Log(tag + ": was aborted while it was trained; its models are withdrawn" +
          (w.ok() ? "" : " (" + w.message() + ")"));
      return;
    }
    if (Status s = Announce(*result); !s.ok()) Log(tag + ": announce: " + s.message());
    if (o_.on_registered) o_.on_registered(*result);
    // Done is reported until the coordinator has it (it may be restarting); when the bridge
    // is stopping, 10 more tries.
    for (int attempt = 0, stopping = 0; !stop_.load() || stopping++ < 10; ++attempt) {
      auto done = admin_->Call(
          "round.done",
          {{"round", round},
           {"cause", "registered " + result->policy.version + " and " + result->advantage.version}},
          o_.admin_budget);
      if (done.ok()) {
        Log(tag + ": done");
        return;
      }
      if (attempt % 10 == 0) Log(tag + ": round.done: " + done.status().message());
      if (done.status().code() != StatusCode::kUnavailable &&
          done.status().code() != StatusCode::kDeadlineExceeded) {
        // Refused (aborted meanwhile, a changed token): not again before retry_after.
        retry_at_[round] = Clock::now() + o_.retry_after;
        Log(tag + ": round.done refused: " + done.status().message());
        return;
      }
      std::this_thread::sleep_for(std::chrono::seconds(1));
    }
  }

  transport::Participant& participant_;
  const BridgeConfig& c_;
  const ServiceOptions& o_;
  const std::atomic<bool>& stop_;
  std::unique_ptr<transport::Publisher<msg::ModelVersion>> announcer_;
  std::unique_ptr<coordinator::AdminClient> admin_;
  std::map<uint32_t, Clock::time_point> retry_at_;
  std::string last_error_;
};

}  // namespace

Status RunBridgeService(transport::Participant& participant, const BridgeConfig& config,
                        const ServiceOptions& options, const std::atomic<bool>& stop) {
  HILUMI_RETURN_IF_ERROR(ValidateBridgeConfig(config));
  if (config.admin_token.empty()) {
    return InvalidArgumentError("the bridge needs the admin token (bridge.admin_token_file)");
  }
  HILUMI_ASSIGN_OR_RETURN(FileLock lock, LockWorkDir(config));  // held until the service ends
  Service s(participant, config, options, stop);
  return s.Run();
}

}  // namespace hilumi::trainer_bridge
