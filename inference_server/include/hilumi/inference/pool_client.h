// How a station asks the server pool: server choice, time budgets, failover.
//
// ServerDirectory follows hilumi/server_status and keeps, per server, its
// latest status and when it was last heard (steady clock). A server is lost
// when its status instance goes (unregistered, or its writer lost) or when
// it has been silent for `lost_after_heartbeats` of its announced heartbeat
// periods (servers stop their heartbeat while a model call hangs, and DDS
// liveliness alone is too slow across vendors: a Fast DDS reader does not
// notice a Cyclone writer deleted inside a live participant, and participant
// leases are 3 s). One directory may serve every PoolClient of a process.
//
// PoolClient sends each request to one server: of two servers drawn at
// random among those alive, SERVING and listing the requested version, the
// less loaded (its announced queue depth plus this client's requests in
// flight to it, over its capacity) — "power of two choices". The first
// attempt may use `first_attempt_share` of the budget; the request moves to
// another server (at most max_attempts tries in all, within the one budget)
// when the attempt times out, when its server answers UNAVAILABLE,
// RESOURCE_EXHAUSTED, WRONG_MODEL, DEADLINE_EXCEEDED or INTERNAL, or at once
// when its server is lost. Only the reply to the request's current attempt
// can answer it: a reply to an abandoned attempt, or one that comes after the
// request was answered, is dropped and counted (`late_ignored`), never taken
// as the answer to a later request. While no server serves the version, the
// request waits (within its budget) for one to appear.
//
// Contract: every SamplePolicy/ScoreAdvantage call ends in exactly one
// callback, on the participant's executor, with the result and its metrics,
// by the end of its budget (plus executor latency); a client destroyed first
// calls back the rest with UNAVAILABLE on the destroying thread.
// Threading: all methods thread-safe; callbacks must not block.
#ifndef HILUMI_INFERENCE_POOL_CLIENT_H_
#define HILUMI_INFERENCE_POOL_CLIENT_H_

#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "hilumi/base/status.h"
#include "hilumi/inference.h"
#include "hilumi/status.h"
#include "hilumi/transport/participant.h"

namespace hilumi::inference {

// One server as the directory sees it.
struct ServerView {
  msg::ServerStatus status;  // the latest announcement
  double silent_ms = 0;      // since it was last heard
  bool alive = false;        // heard recently and its instance is live
};

class ServerDirectory {
 public:
  struct Options {
    double lost_after_heartbeats = 3;  // silent for this many announced periods = lost
    uint32_t sweep_ms = 50;            // how often silence is checked
    uint32_t forget_after_ms = 60000;  // a lost server last heard this long ago is forgotten
  };
  // `participant` must outlive the directory.
  static Result<std::shared_ptr<ServerDirectory>> Create(transport::Participant& participant,
                                                         Options options);
  static Result<std::shared_ptr<ServerDirectory>> Create(transport::Participant& participant) {
    return Create(participant, Options{});
  }
  ~ServerDirectory();

  std::vector<ServerView> Servers() const;
  // Servers alive, SERVING and listing `version` of `kind`.
  std::vector<ServerView> Serving(msg::ModelKind kind, const std::string& version) const;
  // Blocks until `count` servers serve `version` of `kind`, or `timeout`.
  bool WaitFor(msg::ModelKind kind, const std::string& version, size_t count,
               std::chrono::milliseconds timeout) const;
  uint64_t lost_count() const;  // servers declared lost so far

  // Listeners (PoolClients): `on_lost(id)` when a server is declared lost,
  // `on_change()` after any status arrived. Called on the executor.
  using ListenerId = uint64_t;
  ListenerId Listen(std::function<void(const std::string&)> on_lost,
                    std::function<void()> on_change);
  void Unlisten(ListenerId id);  // after it returns, no callback of `id` runs

  class Impl;

 private:
  explicit ServerDirectory(std::shared_ptr<Impl> impl) : impl_(std::move(impl)) {}
  std::shared_ptr<Impl> impl_;
};

// What one request cost.
struct CallMetrics {
  int attempts = 0;                   // servers tried
  std::vector<std::string> servers;   // in order
  double total_ms = 0;                // call to callback
  double queue_ms = 0, model_ms = 0;  // of the answering server (0 on failure)
  uint32_t batch_size = 0;            // of the answering server's model call
  std::string failover;               // why the last failover happened ("" = none)
};

template <typename Rep>
struct Outcome {
  Result<Rep> result;
  CallMetrics metrics;
};
using PolicyOutcome = Outcome<msg::PolicySamples>;
using AdvantageOutcome = Outcome<msg::AdvantageScore>;

struct PoolClientStats {
  uint64_t calls = 0, ok = 0, failed = 0;
  uint64_t failovers = 0;          // attempts started after the first
  uint64_t late_ignored = 0;       // replies to abandoned attempts or answered requests, dropped
  uint64_t waited_for_server = 0;  // calls that found no server at first
  size_t in_flight = 0;
};

struct PoolClientOptions {
  std::string client_id;             // "<site>/<station>"; ValidateEndpointId rules
  int max_attempts = 2;              // tries per request, the first included (1..8)
  double first_attempt_share = 0.6;  // of the budget, when max_attempts > 1
  uint64_t seed = 0;                 // server choice (0 = from the clock)
  size_t max_in_flight = 256;        // requests of this client at once; more fail at once
};

class PoolClient {
 public:
  // `participant` must outlive the client; `directory` may be shared by many
  // clients (null = the client makes its own).
  static Result<std::unique_ptr<PoolClient>> Create(transport::Participant& participant,
                                                    PoolClientOptions options,
                                                    std::shared_ptr<ServerDirectory> directory);
  ~PoolClient();
  PoolClient(const PoolClient&) = delete;
  PoolClient& operator=(const PoolClient&) = delete;

  // `request.model_version` says which version must answer. `target` pins
  // one server ("" = choose); a pinned request does not fail over.
  void SamplePolicy(msg::PolicyRequest request, std::chrono::milliseconds budget,
                    std::function<void(PolicyOutcome)> done, const std::string& target = "");
  void ScoreAdvantage(msg::AdvantageRequest request, std::chrono::milliseconds budget,
                      std::function<void(AdvantageOutcome)> done, const std::string& target = "");

  PoolClientStats stats() const;
  ServerDirectory& directory();

  class Impl;

 private:
  explicit PoolClient(std::shared_ptr<Impl> impl) : impl_(std::move(impl)) {}
  std::shared_ptr<Impl> impl_;
};

}  // namespace hilumi::inference

#endif  // HILUMI_INFERENCE_POOL_CLIENT_H_
