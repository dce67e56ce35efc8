// One inference server of the pool (`hilumi serve`): answers the policy and
// advantage requests addressed to it with a Backend's models, publishes its
// status, follows model-version announcements (hot-swap) and serves
// /metrics and /healthz.
//
// Request path: the transport's Replier (request_reply.h) delivers only the
// requests addressed to this server (or to any server), answers
// RESOURCE_EXHAUSTED itself once `capacity` requests are unanswered, and
// drops requests whose budget ran out before they arrived. The handler then
// refuses, with the reason and a per-cause counter, a request that fails
// ValidatePolicyRequest / ValidateAdvantageRequest (REPLY_INVALID_ARGUMENT),
// names a version not loaded here (REPLY_WRONG_MODEL) or comes while nothing
// of its kind is loaded or the server drains (REPLY_UNAVAILABLE). Accepted
// requests wait in a per-kind queue; a worker takes up to `max_batch`
// requests of one version, waiting at most `batch_wait_ms` after the first
// for more, runs one model call, and answers each with its queue and model
// times and the batch size. A request whose budget ends in the queue is
// answered DEADLINE_EXCEEDED (suppressed by the transport if too late).
//
// Status: msg::ServerStatus every `heartbeat_ms` and on change. While a
// model call has been running for longer than `hang_after_ms` the heartbeat
// stops, so clients treat a hung server like a dead one. On shutdown the
// server publishes DRAINING, answers what it holds, and unregisters its
// status instance.
//
// Hot-swap: a msg::ModelVersion for this server's backend is loaded on a
// loader thread next to the versions being served (state stays SERVING if
// something of that kind is served; LOADING only while nothing is). Once
// loaded, the version is listed in the status. An older version of the same
// kind and task is dropped when it has had no request for `retire_after_ms`
// (or when more than 4 would be served).
//
// Threading: Create() starts everything; the destructor drains and joins.
// stats() and metrics() from any thread.
#ifndef HILUMI_INFERENCE_SERVER_H_
#define HILUMI_INFERENCE_SERVER_H_

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "hilumi/base/status.h"
#include "hilumi/inference/backend.h"
#include "hilumi/transport/participant.h"

namespace hilumi::inference {

// The most versions of one kind a server holds at once: what
// ServerStatus.policy_versions / advantage_versions can list (idl/). A load
// beyond it is refused; older versions make room by retiring.
inline constexpr size_t kMaxVersionsPerKind = 16;

struct ServerOptions {
  std::string server_id;  // unique in the pool; DDS partition rules (ValidateEndpointId)
  std::string host;       // shown in the status ("" = this host's name)
  size_t capacity = 64;   // unanswered requests at most; more are RESOURCE_EXHAUSTED
  size_t max_batch = 8;   // requests per model call
  // How long the first request of a batch waits for more. 0: no waiting;
  // requests that arrive during a model call still form the next batch
  // (docs/inference-server.md has the measurement behind the default).
  double batch_wait_ms = 0.0;
  uint32_t heartbeat_ms = 100;  // status period; clients call a server lost after 3 missed
  // A model call longer than this stops the heartbeat (and /healthz says hung):
  // with the defaults a hung server is lost to clients after 0.6 + 0.3 s (by arithmetic).
  // Raise it for backends whose calls are slower (openpi: N calls per request).
  double hang_after_ms = 600;
  double retire_after_ms = 10000;    // an older version unused this long is dropped
  bool follow_announcements = true;  // load versions announced on hilumi/model_version
  // Before publishing anything, the server listens this long for another
  // server's status with the same id and refuses to start if one is there
  // (one that is draining is waited for, up to 10 s more). 3 s covers
  // discovery between the two vendors on one host, which can take over 1 s
  // (docs/inference-server.md); 0 skips the check (in-process tests).
  double id_check_ms = 3000;
  std::vector<ModelSpec> models;  // loaded before serving starts
  int http_port = -1;             // /metrics and /healthz: -1 = off, 0 = any free port
  std::string http_address = "127.0.0.1";
};

// Counters since Create, per kind (policy, advantage) summed.
struct ServerStats {
  uint64_t answered = 0;        // replies with a result
  uint64_t invalid = 0;         // REPLY_INVALID_ARGUMENT (validation or backend input error)
  uint64_t wrong_model = 0;     // REPLY_WRONG_MODEL
  uint64_t unavailable = 0;     // REPLY_UNAVAILABLE (nothing loaded, draining)
  uint64_t exhausted = 0;       // REPLY_RESOURCE_EXHAUSTED (capacity)
  uint64_t expired = 0;         // budget ended before arrival or in the queue
  uint64_t internal = 0;        // REPLY_INTERNAL (backend failure)
  uint64_t batches = 0;         // model calls
  uint64_t models_loaded = 0;   // versions loaded (including at start)
  uint64_t models_retired = 0;  // versions dropped
  uint64_t load_failures = 0;   // announcements that could not be loaded
  size_t queued = 0;            // waiting for a worker now
  std::vector<std::string> policy_versions, advantage_versions;  // served now
};

class Server {
 public:
  // `participant` must outlive the server. The models in options.models are
  // loaded before Create returns; a failure there is the returned error.
  static Result<std::unique_ptr<Server>> Create(transport::Participant& participant,
                                                std::unique_ptr<Backend> backend,
                                                ServerOptions options);
  ~Server();
  Server(const Server&) = delete;
  Server& operator=(const Server&) = delete;

  // Stops taking requests (state DRAINING), answers what it holds within
  // `timeout_ms`, and unregisters the status. Idempotent; the destructor calls it.
  void Drain(double timeout_ms = 5000);

  ServerStats stats() const;
  // Prometheus text of this server's metrics (what /metrics serves).
  std::string MetricsText() const;
  // The /metrics endpoint's URL, "" when HTTP is off.
  std::string metrics_url() const;
  const std::string& server_id() const;

  class Impl;

 private:
  explicit Server(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace hilumi::inference

#endif  // HILUMI_INFERENCE_SERVER_H_
