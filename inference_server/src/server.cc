// Server: request validation, per-kind micro-batching lanes, status
// heartbeat, model loading and retirement (server.h).
#include "hilumi/inference/server.h"

#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdio>
#include <deque>
#include <map>
#include <mutex>
#include <optional>
#include <set>
#include <thread>

#include "hilumi/metrics/http_endpoint.h"
#include "hilumi/metrics/registry.h"
#include "hilumi/transport/request_reply.h"
#include "hilumi/transport/topics.h"

namespace hilumi::inference {
namespace {

using Clock = std::chrono::steady_clock;
namespace topics = transport::topics;

double MsSince(Clock::time_point t) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t).count();
}

int64_t NowNs() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

std::string HostName() {
  char buf[256] = {};
  if (::gethostname(buf, sizeof buf - 1) != 0) return "unknown";
  return buf;
}

const char* KindName(msg::ModelKind kind) {
  return kind == msg::MODEL_POLICY ? "policy" : "advantage";
}

// Replies counted per reply code (hilumi_server_requests_total{kind,code}),
// and refusals per cause (hilumi_server_refused_total{kind,cause}).
struct Causes {
  metrics::Counter* ok;
  metrics::Counter* invalid;
  metrics::Counter* wrong_model;
  metrics::Counter* unavailable;
  metrics::Counter* expired;
  metrics::Counter* internal;
  // causes
  metrics::Counter* validation;        // ValidatePolicyRequest / ValidateAdvantageRequest
  metrics::Counter* backend_input;     // the backend found the input bad (e.g. a corrupt JPEG)
  metrics::Counter* not_loaded;        // nothing of the kind loaded yet
  metrics::Counter* version;           // the version asked for is not loaded
  metrics::Counter* draining;          // the server drains
  metrics::Counter* expired_in_queue;  // budget ended before a worker took it
  metrics::Counter* backend_error;     // the backend failed
};

}  // namespace

class Server::Impl {
 public:
  Impl(transport::Participant& participant, std::unique_ptr<Backend> backend, ServerOptions o)
      : participant_(participant), backend_(std::move(backend)), options_(std::move(o)) {
    if (options_.host.empty()) options_.host = HostName();
  }

  ~Impl() {
    Drain(5000);
    peers_.reset();  // its callbacks use the members below it
    // No handler runs after a replier's destructor; then nothing is queued any more.
    policy_.replier.reset();
    advantage_.replier.reset();
    policy_.queue.clear();
    advantage_.queue.clear();
  }

  Status Start();
  void Drain(double timeout_ms);
  ServerStats stats() const;
  std::string MetricsText() const { return metrics_.Render(); }
  std::string metrics_url() const { return http_ ? http_->url() + "/metrics" : ""; }
  const std::string& server_id() const { return options_.server_id; }

 private:
  // One loaded version.
  struct Loaded {
    ModelSpec spec;
    std::string task;
    uint64_t order = 0;  // load order: higher = newer
    std::shared_ptr<PolicyModel> policy;
    std::shared_ptr<AdvantageScorer> scorer;
    std::atomic<int64_t> last_used_ns{0};  // steady clock
  };

  // A per-kind queue and its worker.
  template <typename Req, typename Rep>
  struct Lane {
    struct Job {
      Req request;
      transport::ReplyHandle<Rep> handle;
      Clock::time_point enqueued;
      std::shared_ptr<Loaded> model;
    };
    msg::ModelKind kind;
    std::mutex mutex;
    std::condition_variable wake;
    std::deque<Job> queue;
    bool stop = false;
    std::atomic<int64_t> call_started_ns{0};  // steady; 0 while no model call runs
    std::atomic<int64_t> progress_ns{0};      // steady; a step of the running call ended
    std::atomic<size_t> in_model{0};
    std::thread worker;
    std::unique_ptr<transport::Replier<Req, Rep>> replier;
    Causes causes{};
    metrics::Histogram* queue_ms = nullptr;
    metrics::Histogram* model_ms = nullptr;
    metrics::Histogram* batch_size = nullptr;
    metrics::Counter* batches = nullptr;
  };
  using PolicyLane = Lane<msg::PolicyRequest, msg::PolicySamples>;
  using AdvantageLane = Lane<msg::AdvantageRequest, msg::AdvantageScore>;

  Status SetUpMetrics();
  template <typename Req, typename Rep>
  Status SetUpLane(Lane<Req, Rep>& lane, msg::ModelKind kind);
  template <typename Req, typename Rep>
  void OnRequest(Lane<Req, Rep>& lane, const Req& request, transport::ReplyHandle<Rep> handle);
  template <typename Req, typename Rep>
  void Work(Lane<Req, Rep>& lane);
  template <typename Req, typename Rep>
  void RunBatch(Lane<Req, Rep>& lane, std::vector<typename Lane<Req, Rep>::Job>& jobs);

  Status Load(const ModelSpec& spec, const std::string& task);
  void Loader();
  void OnAnnouncement(const msg::ModelVersion& v);
  void Heartbeat();
  void RetireOld();
  bool Hung() const;
  msg::ServerStatus MakeStatus() const;
  void PublishStatus();
  std::vector<std::string> Versions(msg::ModelKind kind) const;
  std::shared_ptr<Loaded> Find(msg::ModelKind kind, const std::string& version) const;
  bool Serves(msg::ModelKind kind) const;
  Status WatchId();
  Status WaitIdFree(Clock::time_point watch_started);
  void OnPeerStatus(const msg::ServerStatus& s, const transport::SampleInfo& info);

  transport::Participant& participant_;
  std::unique_ptr<Backend> backend_;
  ServerOptions options_;

  metrics::MetricsRegistry metrics_;
  std::unique_ptr<metrics::HttpEndpoint> http_;
  metrics::Counter* loads_ = nullptr;
  metrics::Counter* load_failures_ = nullptr;
  metrics::Counter* retired_ = nullptr;
  metrics::Histogram* latency_ms_ = nullptr;

  PolicyLane policy_;
  AdvantageLane advantage_;

  mutable std::mutex models_mutex_;
  std::vector<std::shared_ptr<Loaded>> models_;  // oldest first
  uint64_t next_order_ = 1;

  std::mutex loader_mutex_;
  std::condition_variable loader_wake_;
  std::deque<std::pair<ModelSpec, std::string>> to_load_;  // bounded: kMaxPendingLoads
  std::vector<std::string> loading_;                       // versions queued or loading
  static constexpr size_t kMaxPendingLoads = 16;
  std::thread loader_;

  std::unique_ptr<transport::Publisher<msg::ServerStatus>> status_pub_;
  // Other servers' status, watched for one that uses this server's id.
  std::unique_ptr<transport::Subscriber<msg::ServerStatus>> peers_;
  std::mutex peers_mutex_;
  std::condition_variable peers_wake_;
  std::optional<transport::WriterId> own_writer_;  // set once status_pub_ exists
  std::optional<msg::ServerStatus> twin_;          // the last foreign status with our id
  std::set<std::string> reported_twins_;           // writers warned about while serving
  metrics::Counter* twin_seen_ = nullptr;
  std::unique_ptr<transport::Subscriber<msg::ModelVersion>> announcements_;
  std::mutex heartbeat_mutex_;
  std::condition_variable heartbeat_wake_;
  bool heartbeat_now_ = false;
  std::thread heartbeat_;

  std::atomic<bool> draining_{false};
  std::atomic<bool> drain_started_{false};
  std::atomic<bool> stopped_{false};  // loader and heartbeat threads end
  bool reported_hang_ = false;
  std::atomic<double> mean_latency_ms_{0.0};
};

Status Server::Impl::SetUpMetrics() {
  HILUMI_ASSIGN_OR_RETURN(
      loads_, metrics_.AddCounter("hilumi_server_model_loads_total", "Model versions loaded"));
  HILUMI_ASSIGN_OR_RETURN(load_failures_,
                          metrics_.AddCounter("hilumi_server_model_load_failures_total",
                                              "Announced model versions that failed to load"));
  HILUMI_ASSIGN_OR_RETURN(retired_, metrics_.AddCounter("hilumi_server_model_retired_total",
                                                        "Model versions dropped after a swap"));
  HILUMI_ASSIGN_OR_RETURN(latency_ms_,
                          metrics_.AddHistogram("hilumi_server_latency_seconds",
                                                "Receive to reply of answered requests",
                                                metrics::LatencyBucketsSeconds()));
  HILUMI_RETURN_IF_ERROR(metrics_.AddCallbackGauge(
      "hilumi_server_serving", "1 while the server serves, 0 while loading or draining", {},
      [this] {
        return draining_ || (!Serves(msg::MODEL_POLICY) && !Serves(msg::MODEL_ADVANTAGE)) ? 0.0
                                                                                          : 1.0;
      }));
  return Status::Ok();
}

template <typename Req, typename Rep>
Status Server::Impl::SetUpLane(Lane<Req, Rep>& lane, msg::ModelKind kind) {
  lane.kind = kind;
  const metrics::Labels k = {{"kind", KindName(kind)}};
  auto counter = [&](const char* code) {
    return metrics_.AddCounter("hilumi_server_requests_total",
                               "Requests handled, per kind and outcome code (deadline_exceeded: "
                               "the budget ended before a reply; none is sent)",
                               {{"kind", KindName(kind)}, {"code", code}});
  };
  HILUMI_ASSIGN_OR_RETURN(lane.causes.ok, counter("ok"));
  HILUMI_ASSIGN_OR_RETURN(lane.causes.invalid, counter("invalid_argument"));
  HILUMI_ASSIGN_OR_RETURN(lane.causes.wrong_model, counter("wrong_model"));
  HILUMI_ASSIGN_OR_RETURN(lane.causes.unavailable, counter("unavailable"));
  HILUMI_ASSIGN_OR_RETURN(lane.causes.expired, counter("deadline_exceeded"));
  HILUMI_ASSIGN_OR_RETURN(lane.causes.internal, counter("internal"));
  auto cause = [&](const char* c) {
    return metrics_.AddCounter("hilumi_server_refused_total",
                               "Requests not answered with a result, per kind and cause",
                               {{"kind", KindName(kind)}, {"cause", c}});
  };
  HILUMI_ASSIGN_OR_RETURN(lane.causes.validation, cause("validation"));
  HILUMI_ASSIGN_OR_RETURN(lane.causes.backend_input, cause("bad_input"));
  HILUMI_ASSIGN_OR_RETURN(lane.causes.not_loaded, cause("not_loaded"));
  HILUMI_ASSIGN_OR_RETURN(lane.causes.version, cause("wrong_model"));
  HILUMI_ASSIGN_OR_RETURN(lane.causes.draining, cause("draining"));
  HILUMI_ASSIGN_OR_RETURN(lane.causes.expired_in_queue, cause("expired_in_queue"));
  HILUMI_ASSIGN_OR_RETURN(lane.causes.backend_error, cause("backend_error"));
  HILUMI_ASSIGN_OR_RETURN(
      lane.queue_ms,
      metrics_.AddHistogram("hilumi_server_queue_seconds", "Time in the server queue",
                            metrics::LatencyBucketsSeconds(), k));
  HILUMI_ASSIGN_OR_RETURN(
      lane.model_ms, metrics_.AddHistogram("hilumi_server_model_seconds", "Time of one model call",
                                           metrics::LatencyBucketsSeconds(), k));
  HILUMI_ASSIGN_OR_RETURN(
      lane.batch_size, metrics_.AddHistogram("hilumi_server_batch_size", "Requests per model call",
                                             {1, 2, 4, 8, 16, 32, 64}, k));
  HILUMI_ASSIGN_OR_RETURN(lane.batches,
                          metrics_.AddCounter("hilumi_server_batches_total", "Model calls", k));
  HILUMI_RETURN_IF_ERROR(metrics_.AddCallbackGauge("hilumi_server_queue_depth",
                                                   "Requests waiting for a worker", k, [&lane] {
                                                     std::lock_guard<std::mutex> lock(lane.mutex);
                                                     return static_cast<double>(lane.queue.size());
                                                   }));

  typename transport::Replier<Req, Rep>::Options ro;
  ro.server_id = options_.server_id;
  ro.request_topic = kind == msg::MODEL_POLICY ? topics::kPolicyRequest : topics::kAdvantageRequest;
  ro.reply_topic = kind == msg::MODEL_POLICY ? topics::kPolicySamples : topics::kAdvantageScore;
  ro.capacity = options_.capacity;
  HILUMI_ASSIGN_OR_RETURN(
      lane.replier,
      (transport::Replier<Req, Rep>::Create(
          participant_, ro, [this, &lane](const Req& r, transport::ReplyHandle<Rep> h) {
            OnRequest(lane, r, std::move(h));
          })));
  const metrics::Labels kc = {{"kind", KindName(kind)}};
  auto* replier = lane.replier.get();
  HILUMI_RETURN_IF_ERROR(metrics_.AddCallbackCounter(
      "hilumi_server_rejected_full_total",
      "Requests answered RESOURCE_EXHAUSTED (capacity reached)", kc,
      [replier] { return static_cast<double>(replier->stats().rejected_full); }));
  HILUMI_RETURN_IF_ERROR(metrics_.AddCallbackCounter(
      "hilumi_server_expired_on_arrival_total",
      "Requests whose budget had ended when they arrived (dropped: the requester gave up)", kc,
      [replier] { return static_cast<double>(replier->stats().expired); }));
  lane.worker = std::thread([this, &lane] { Work(lane); });
  return Status::Ok();
}

Status Server::Impl::Start() {
  HILUMI_RETURN_IF_ERROR(transport::ValidateEndpointId(options_.server_id, "server id"));
  if (options_.capacity == 0 || options_.max_batch == 0) {
    return InvalidArgumentError("server: capacity and max_batch must be >= 1");
  }
  if (!(options_.batch_wait_ms >= 0 && options_.batch_wait_ms <= 1000)) {
    return InvalidArgumentError("server: batch_wait_ms must be 0..1000");
  }
  if (options_.heartbeat_ms < 10 || options_.heartbeat_ms > 10000) {
    return InvalidArgumentError("server: heartbeat_ms must be 10..10000");
  }
  if (!(options_.hang_after_ms > 0) || !(options_.retire_after_ms > 0)) {
    return InvalidArgumentError("server: hang_after_ms and retire_after_ms must be > 0");
  }
  if (!(options_.id_check_ms >= 0 && options_.id_check_ms <= 60000)) {
    return InvalidArgumentError("server: id_check_ms must be 0..60000");
  }
  HILUMI_RETURN_IF_ERROR(SetUpMetrics());
  // Nothing is published under this id before it is known to be free:
  // another server's status instance has the same key, and clients would
  // take our LOADING for its state. The models load while the check runs.
  const auto watch_started = Clock::now();
  HILUMI_RETURN_IF_ERROR(WatchId());
  for (const ModelSpec& spec : options_.models) HILUMI_RETURN_IF_ERROR(Load(spec, ""));
  HILUMI_RETURN_IF_ERROR(WaitIdFree(watch_started));
  HILUMI_ASSIGN_OR_RETURN(status_pub_,
                          participant_.CreatePublisher<msg::ServerStatus>(topics::kServerStatus));
  {
    std::lock_guard<std::mutex> lock(peers_mutex_);
    own_writer_ = status_pub_->id();
  }
  if (options_.http_port >= 0) {
    HILUMI_ASSIGN_OR_RETURN(
        http_, metrics::HttpEndpoint::Create(
                   {options_.http_address, options_.http_port}, metrics_, [this]() -> Status {
                     if (draining_) return UnavailableError("draining");
                     if (Hung()) {
                       return UnavailableError(
                           "hung: a model call has run for more than " +
                           std::to_string(static_cast<int>(options_.hang_after_ms)) + " ms");
                     }
                     if (!Serves(msg::MODEL_POLICY) && !Serves(msg::MODEL_ADVANTAGE)) {
                       return UnavailableError("loading: no model version to serve yet");
                     }
                     return Status::Ok();
                   }));
  }
  HILUMI_RETURN_IF_ERROR(SetUpLane(policy_, msg::MODEL_POLICY));
  HILUMI_RETURN_IF_ERROR(SetUpLane(advantage_, msg::MODEL_ADVANTAGE));
  loader_ = std::thread([this] { Loader(); });
  heartbeat_ = std::thread([this] { Heartbeat(); });
  if (options_.follow_announcements) {
    transport::SubscriberCallbacks<msg::ModelVersion> cb;
    cb.on_sample = [this](const msg::ModelVersion& v, const transport::SampleInfo&) {
      OnAnnouncement(v);
    };
    HILUMI_ASSIGN_OR_RETURN(announcements_, participant_.CreateSubscriber<msg::ModelVersion>(
                                                topics::kModelVersion, cb));
  }
  return Status::Ok();
}

Status Server::Impl::WatchId() {
  HILUMI_ASSIGN_OR_RETURN(
      twin_seen_, metrics_.AddCounter("hilumi_server_duplicate_id_total",
                                      "Status samples of another server that uses this id"));
  transport::SubscriberCallbacks<msg::ServerStatus> cb;
  cb.on_sample = [this](const msg::ServerStatus& s, const transport::SampleInfo& info) {
    OnPeerStatus(s, info);
  };
  cb.on_instance_gone = [this](const msg::ServerStatus& last, transport::InstanceState) {
    if (last.server_id() != options_.server_id) return;
    std::lock_guard<std::mutex> lock(peers_mutex_);
    if (!own_writer_) twin_.reset();  // before we publish, this instance is only the other's
    peers_wake_.notify_all();
  };
  HILUMI_ASSIGN_OR_RETURN(
      peers_, participant_.CreateSubscriber<msg::ServerStatus>(topics::kServerStatus, cb));
  return Status::Ok();
}

void Server::Impl::OnPeerStatus(const msg::ServerStatus& s, const transport::SampleInfo& info) {
  if (s.server_id() != options_.server_id) return;
  std::lock_guard<std::mutex> lock(peers_mutex_);
  if (own_writer_ && info.writer == *own_writer_) return;
  twin_seen_->Increment();
  twin_ = s;
  peers_wake_.notify_all();
  // Found while serving (both started within one check window, or discovery
  // was slower than it): both now answer requests addressed to this id. Said
  // once per foreign writer; the operator has to stop one of them.
  if (own_writer_ && reported_twins_.insert(info.writer.ToString()).second) {
    std::fprintf(stderr,
                 "[%s] another server uses this id (host %s, backend %s, %s): requests to '%s' "
                 "reach both; stop one of them\n",
                 options_.server_id.c_str(), s.host().c_str(), s.backend().c_str(),
                 s.metrics_url().empty() ? "no metrics URL" : s.metrics_url().c_str(),
                 options_.server_id.c_str());
  }
}

Status Server::Impl::WaitIdFree(Clock::time_point watch_started) {
  const auto window = std::chrono::duration_cast<Clock::duration>(
      std::chrono::duration<double, std::milli>(options_.id_check_ms));
  // A twin that is draining is waited for, up to this long, so that a
  // server can be restarted under its id while the old process finishes.
  const auto drain_allowance = std::chrono::seconds(10);
  std::unique_lock<std::mutex> lock(peers_mutex_);
  while (true) {
    const auto now = Clock::now();
    if (twin_ && twin_->state() != msg::SERVER_DRAINING) break;
    if (twin_ && now >= watch_started + window + drain_allowance) break;
    if (!twin_ && now >= watch_started + window) return Status::Ok();
    peers_wake_.wait_until(
        lock, twin_ ? watch_started + window + drain_allowance : watch_started + window);
  }
  const msg::ServerStatus& t = *twin_;
  const char* state = t.state() == msg::SERVER_DRAINING  ? "still draining"
                      : t.state() == msg::SERVER_LOADING ? "loading"
                                                         : "serving";
  return AlreadyExistsError("server id '" + options_.server_id +
                            "' is in use by a server that is " + state + " (host " + t.host() +
                            ", backend " + t.backend() +
                            (t.metrics_url().empty() ? "" : ", " + t.metrics_url()) +
                            "): stop that one or give this one another --server-id");
}

bool Server::Impl::Serves(msg::ModelKind kind) const {
  std::lock_guard<std::mutex> lock(models_mutex_);
  for (const auto& m : models_) {
    if (m->spec.kind == kind) return true;
  }
  return false;
}

std::shared_ptr<Server::Impl::Loaded> Server::Impl::Find(msg::ModelKind kind,
                                                         const std::string& version) const {
  std::lock_guard<std::mutex> lock(models_mutex_);
  for (const auto& m : models_) {
    if (m->spec.kind == kind && m->spec.version == version) return m;
  }
  return nullptr;
}

std::vector<std::string> Server::Impl::Versions(msg::ModelKind kind) const {
  std::lock_guard<std::mutex> lock(models_mutex_);
  std::vector<std::string> out;
  for (const auto& m : models_) {
    if (m->spec.kind == kind) out.push_back(m->spec.version);
  }
  return out;
}

template <typename Req, typename Rep>
void Server::Impl::OnRequest(Lane<Req, Rep>& lane, const Req& request,
                             transport::ReplyHandle<Rep> handle) {
  const char* kind = KindName(lane.kind);
  if (draining_) {
    lane.causes.unavailable->Increment();
    lane.causes.draining->Increment();
    (void)handle.Fail(msg::REPLY_UNAVAILABLE, "server " + options_.server_id + " is draining");
    return;
  }
  Status valid;
  if constexpr (std::is_same_v<Req, msg::PolicyRequest>) {
    valid = ValidatePolicyRequest(request);
  } else {
    valid = ValidateAdvantageRequest(request);
  }
  if (!valid.ok()) {
    lane.causes.invalid->Increment();
    lane.causes.validation->Increment();
    (void)handle.Fail(msg::REPLY_INVALID_ARGUMENT, valid.message());
    return;
  }
  std::shared_ptr<Loaded> model = Find(lane.kind, request.model_version());
  if (!model) {
    const std::vector<std::string> served = Versions(lane.kind);
    if (served.empty()) {
      lane.causes.unavailable->Increment();
      lane.causes.not_loaded->Increment();
      (void)handle.Fail(msg::REPLY_UNAVAILABLE,
                        "server " + options_.server_id + " has no " + kind + " model loaded yet");
      return;
    }
    std::string list;
    for (const auto& v : served) list += (list.empty() ? "" : ", ") + v;
    lane.causes.wrong_model->Increment();
    lane.causes.version->Increment();
    (void)handle.Fail(msg::REPLY_WRONG_MODEL, "server " + options_.server_id + " serves " + kind +
                                                  " versions [" + list + "], not '" +
                                                  request.model_version() + "'");
    return;
  }
  model->last_used_ns.store(Clock::now().time_since_epoch().count());
  {
    std::lock_guard<std::mutex> lock(lane.mutex);
    // Drain may have stopped the worker and refused what was queued since
    // the draining_ check above: then nobody would run this job.
    if (!lane.stop) {
      lane.queue.push_back({request, std::move(handle), Clock::now(), std::move(model)});
      lane.wake.notify_one();
      return;
    }
  }
  lane.causes.unavailable->Increment();
  lane.causes.draining->Increment();
  (void)handle.Fail(msg::REPLY_UNAVAILABLE, "server " + options_.server_id + " is draining");
}

template <typename Req, typename Rep>
void Server::Impl::Work(Lane<Req, Rep>& lane) {
  using Job = typename Lane<Req, Rep>::Job;
  const auto wait = std::chrono::duration_cast<Clock::duration>(
      std::chrono::duration<double, std::milli>(options_.batch_wait_ms));
  std::unique_lock<std::mutex> lock(lane.mutex);
  while (true) {
    lane.wake.wait_for(lock, std::chrono::milliseconds(100),
                       [&] { return lane.stop || !lane.queue.empty(); });
    if (lane.queue.empty()) {
      if (lane.stop) return;
      continue;
    }
    // Gather the front job's version, up to max_batch, waiting at most `wait`
    // after it arrived (a stopping server does not wait).
    const Loaded* version = lane.queue.front().model.get();
    const auto until = lane.queue.front().enqueued + wait;
    auto same = [&] {
      size_t n = 0;
      for (const Job& j : lane.queue) n += j.model.get() == version;
      return n;
    };
    while (!lane.stop && same() < options_.max_batch && Clock::now() < until) {
      lane.wake.wait_until(lock, until);
    }
    std::vector<Job> jobs;
    for (auto it = lane.queue.begin();
         it != lane.queue.end() && jobs.size() < options_.max_batch;) {
      if (it->model.get() == version) {
        jobs.push_back(std::move(*it));
        it = lane.queue.erase(it);
      } else {
        ++it;
      }
    }
    lane.in_model = jobs.size();
    lock.unlock();
    RunBatch(lane, jobs);
    lock.lock();
    lane.in_model = 0;
  }
}

template <typename Req, typename Rep>
void Server::Impl::RunBatch(Lane<Req, Rep>& lane, std::vector<typename Lane<Req, Rep>::Job>& jobs) {
  const auto start = Clock::now();
  // Requests whose budget ended in the queue are not run.
  std::vector<typename Lane<Req, Rep>::Job*> live;
  for (auto& j : jobs) {
    if (j.handle.deadline() <= start) {
      lane.causes.expired->Increment();
      lane.causes.expired_in_queue->Increment();
      (void)j.handle.Fail(msg::REPLY_DEADLINE_EXCEEDED, "budget ended in the server queue");
    } else {
      live.push_back(&j);
    }
  }
  if (live.empty()) return;
  std::vector<const Req*> batch;
  for (auto* j : live) batch.push_back(&j->request);
  lane.call_started_ns.store(start.time_since_epoch().count());
  const Loaded& model = *live.front()->model;
  auto results = [&] {
    if constexpr (std::is_same_v<Req, msg::PolicyRequest>) {
      return model.policy->Sample(batch);
    } else {
      return model.scorer->Score(batch);
    }
  }();
  lane.call_started_ns.store(0);
  const double model_ms = MsSince(start);
  lane.batches->Increment();
  lane.model_ms->Observe(model_ms / 1000.0);
  lane.batch_size->Observe(static_cast<double>(batch.size()));
  for (size_t i = 0; i < live.size(); ++i) {
    auto& job = *live[i];
    const double queue_ms = std::chrono::duration<double, std::milli>(start - job.enqueued).count();
    lane.queue_ms->Observe(queue_ms / 1000.0);
    if (i >= results.size()) {
      lane.causes.internal->Increment();
      lane.causes.backend_error->Increment();
      (void)job.handle.Fail(msg::REPLY_INTERNAL, "the backend returned too few results");
      continue;
    }
    auto& result = results[i];
    if (!result.ok()) {
      const bool bad_input = result.status().code() == StatusCode::kInvalidArgument;
      (bad_input ? lane.causes.invalid : lane.causes.internal)->Increment();
      (bad_input ? lane.causes.backend_input : lane.causes.backend_error)->Increment();
      (void)job.handle.Fail(bad_input ? msg::REPLY_INVALID_ARGUMENT : msg::REPLY_INTERNAL,
                            result.status().message());
      continue;
    }
    Rep reply;
    reply.header().code(msg::REPLY_OK);
    reply.model_version(model.spec.version);
    reply.batch_size(static_cast<uint32_t>(batch.size()));
    reply.queue_ms(queue_ms);
    reply.model_ms(model_ms);
    if constexpr (std::is_same_v<Req, msg::PolicyRequest>) {
      reply.chunks(std::move(*result));
    } else {
      reply.advantage(*result);
    }
    const double total = MsSince(job.enqueued);
    if (job.handle.Send(std::move(reply)).ok()) {
      lane.causes.ok->Increment();
      latency_ms_->Observe(total / 1000.0);
      mean_latency_ms_.store(0.9 * mean_latency_ms_.load() + 0.1 * total);
    } else {
      lane.causes.expired->Increment();
    }
  }
}

Status Server::Impl::Load(const ModelSpec& spec, const std::string& task) {
  auto full = [&] {
    std::lock_guard<std::mutex> lock(models_mutex_);
    size_t same_kind = 0;
    for (const auto& m : models_) same_kind += m->spec.kind == spec.kind;
    return same_kind >= kMaxVersionsPerKind;
  };
  const auto refuse_full = [&] {
    return FailedPreconditionError(
        "server " + options_.server_id + " already serves " + std::to_string(kMaxVersionsPerKind) +
        " " + KindName(spec.kind) + " versions, the most its status can list; version " +
        spec.version + " can load once an older one retires (retire_after_ms)");
  };
  if (full()) return refuse_full();
  auto loaded = std::make_shared<Loaded>();
  loaded->spec = spec;
  loaded->task = task;
  if (spec.kind == msg::MODEL_POLICY) {
    auto m = backend_->LoadPolicy(spec);
    if (!m.ok()) return m.status().WithContext("loading policy " + spec.version);
    loaded->policy = std::move(*m);
    loaded->policy->SetProgressHook(
        [this] { policy_.progress_ns.store(Clock::now().time_since_epoch().count()); });
  } else {
    auto m = backend_->LoadAdvantage(spec);
    if (!m.ok()) return m.status().WithContext("loading advantage model " + spec.version);
    loaded->scorer = std::move(*m);
  }
  loaded->last_used_ns.store(Clock::now().time_since_epoch().count());
  {
    std::lock_guard<std::mutex> lock(models_mutex_);
    for (const auto& m : models_) {
      if (m->spec.kind == spec.kind && m->spec.version == spec.version) {
        return AlreadyExistsError(std::string(KindName(spec.kind)) + " version " + spec.version +
                                  " is already loaded");
      }
    }
    size_t same_kind = 0;
    for (const auto& m : models_) same_kind += m->spec.kind == spec.kind;
    if (same_kind >= kMaxVersionsPerKind) return refuse_full();
    loaded->order = next_order_++;
    models_.push_back(std::move(loaded));
  }
  loads_->Increment();
  std::fprintf(stderr, "[%s] loaded %s version %s\n", options_.server_id.c_str(),
               KindName(spec.kind), spec.version.c_str());
  return Status::Ok();
}

void Server::Impl::OnAnnouncement(const msg::ModelVersion& v) {
  if (v.backend() != backend_->name()) return;
  ModelSpec spec{v.model_version(), v.kind(), v.uri(), v.sha256()};
  if (Find(spec.kind, spec.version)) return;
  {
    std::lock_guard<std::mutex> lock(loader_mutex_);
    if (std::find(loading_.begin(), loading_.end(), spec.version) != loading_.end()) return;
    if (to_load_.size() >= kMaxPendingLoads) {
      load_failures_->Increment();
      std::fprintf(stderr, "[%s] %zu versions already wait to load; not loading %s\n",
                   options_.server_id.c_str(), to_load_.size(), spec.version.c_str());
      return;
    }
    loading_.push_back(spec.version);
    to_load_.emplace_back(spec, v.task());
  }
  loader_wake_.notify_one();
}

void Server::Impl::Loader() {
  std::unique_lock<std::mutex> lock(loader_mutex_);
  while (!stopped_) {
    loader_wake_.wait_for(lock, std::chrono::milliseconds(200),
                          [&] { return stopped_ || !to_load_.empty(); });
    if (stopped_ || to_load_.empty()) continue;
    auto [spec, task] = to_load_.front();
    to_load_.pop_front();
    lock.unlock();
    PublishStatus();  // LOADING if nothing of its kind is served yet
    const Status s = Load(spec, task);
    if (!s.ok() && s.code() != StatusCode::kAlreadyExists) {
      load_failures_->Increment();
      std::fprintf(stderr, "[%s] %s\n", options_.server_id.c_str(), s.ToString().c_str());
    }
    lock.lock();
    loading_.erase(std::remove(loading_.begin(), loading_.end(), spec.version), loading_.end());
    lock.unlock();
    PublishStatus();
    lock.lock();
  }
}

void Server::Impl::RetireOld() {
  const int64_t now = Clock::now().time_since_epoch().count();
  const int64_t idle = std::chrono::duration_cast<Clock::duration>(
                           std::chrono::duration<double, std::milli>(options_.retire_after_ms))
                           .count();
  std::vector<std::shared_ptr<Loaded>> dropped;
  {
    std::lock_guard<std::mutex> lock(models_mutex_);
    for (auto it = models_.begin(); it != models_.end();) {
      const Loaded& m = **it;
      bool newer = false;
      for (const auto& o : models_) {
        if (o->spec.kind != m.spec.kind) continue;
        // A model loaded at start has no task (""): any newer version of its kind replaces it.
        newer = newer || (o->order > m.order && (o->task == m.task || m.task.empty()));
      }
      const bool unused = now - m.last_used_ns.load() > idle;
      if (newer && unused) {
        dropped.push_back(std::move(*it));
        it = models_.erase(it);
      } else {
        ++it;
      }
    }
  }
  for (const auto& d : dropped) {
    retired_->Increment();
    std::fprintf(stderr, "[%s] dropped %s version %s (a newer one is served)\n",
                 options_.server_id.c_str(), KindName(d->spec.kind), d->spec.version.c_str());
  }
  if (!dropped.empty()) PublishStatus();
}

bool Server::Impl::Hung() const {
  const int64_t now = Clock::now().time_since_epoch().count();
  const int64_t limit = std::chrono::duration_cast<Clock::duration>(
                            std::chrono::duration<double, std::milli>(options_.hang_after_ms))
                            .count();
  // Hung: a model call has run for longer than the limit since it started or
  // since its last step ended (backend.h, SetProgressHook).
  for (const auto* lane : {&policy_.call_started_ns, &advantage_.call_started_ns}) {
    const int64_t started = lane->load();
    if (started == 0) continue;
    const int64_t step = lane == &policy_.call_started_ns ? policy_.progress_ns.load()
                                                          : advantage_.progress_ns.load();
    if (now - std::max(started, step) > limit) return true;
  }
  return false;
}

msg::ServerStatus Server::Impl::MakeStatus() const {
  msg::ServerStatus s;
  s.server_id(options_.server_id);
  s.host(options_.host);
  s.backend(backend_->name());
  const auto pv = Versions(msg::MODEL_POLICY);
  const auto av = Versions(msg::MODEL_ADVANTAGE);
  s.state(draining_                  ? msg::SERVER_DRAINING
          : pv.empty() && av.empty() ? msg::SERVER_LOADING
                                     : msg::SERVER_SERVING);
  s.policy_versions(pv);  // at most kMaxVersionsPerKind (Load)
  s.advantage_versions(av);
  size_t depth = 0;
  {
    std::lock_guard<std::mutex> lock(const_cast<PolicyLane&>(policy_).mutex);
    depth += policy_.queue.size();
  }
  {
    std::lock_guard<std::mutex> lock(const_cast<AdvantageLane&>(advantage_).mutex);
    depth += advantage_.queue.size();
  }
  depth += policy_.in_model + advantage_.in_model;
  s.queue_depth(static_cast<uint32_t>(depth));
  s.capacity(static_cast<uint32_t>(options_.capacity));
  s.max_batch(static_cast<uint32_t>(options_.max_batch));
  s.mean_latency_ms(mean_latency_ms_.load());
  s.stamp_ns(NowNs());
  s.metrics_url(metrics_url());
  s.heartbeat_ms(options_.heartbeat_ms);
  return s;
}

void Server::Impl::PublishStatus() {
  {
    std::lock_guard<std::mutex> lock(heartbeat_mutex_);
    heartbeat_now_ = true;
  }
  heartbeat_wake_.notify_one();
}

void Server::Impl::Heartbeat() {
  std::unique_lock<std::mutex> lock(heartbeat_mutex_);
  while (!stopped_) {
    heartbeat_wake_.wait_for(lock, std::chrono::milliseconds(options_.heartbeat_ms),
                             [&] { return heartbeat_now_ || stopped_.load(); });
    if (stopped_) break;
    heartbeat_now_ = false;
    lock.unlock();
    RetireOld();
    if (Hung()) {
      if (!reported_hang_) {
        std::fprintf(stderr, "[%s] a model call has run for more than %.0f ms: status withheld\n",
                     options_.server_id.c_str(), options_.hang_after_ms);
      }
      reported_hang_ = true;
    } else {
      reported_hang_ = false;
      const Status s = status_pub_->Publish(MakeStatus());
      if (!s.ok())
        std::fprintf(stderr, "[%s] status: %s\n", options_.server_id.c_str(), s.ToString().c_str());
    }
    lock.lock();
  }
}

void Server::Impl::Drain(double timeout_ms) {
  if (drain_started_.exchange(true)) return;
  draining_ = true;
  PublishStatus();  // DRAINING; the heartbeat goes on until the queues are empty
  const auto end = Clock::now() + std::chrono::duration_cast<Clock::duration>(
                                      std::chrono::duration<double, std::milli>(timeout_ms));
  auto empty = [&](auto& lane) {
    std::lock_guard<std::mutex> lock(lane.mutex);
    return lane.queue.empty() && lane.in_model == 0;
  };
  while (Clock::now() < end && !(empty(policy_) && empty(advantage_))) {
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  announcements_.reset();
  // Workers stop; what is still queued after the timeout is told so while the
  // repliers exist (a handle whose replier is gone cannot answer).
  for (auto* stop : {&policy_.stop, &advantage_.stop}) {
    std::lock_guard<std::mutex> lock(stop == &policy_.stop ? policy_.mutex : advantage_.mutex);
    *stop = true;
  }
  policy_.wake.notify_all();
  advantage_.wake.notify_all();
  if (policy_.worker.joinable()) policy_.worker.join();
  if (advantage_.worker.joinable()) advantage_.worker.join();
  auto refuse_rest = [&](auto& lane) {
    std::lock_guard<std::mutex> lock(lane.mutex);
    for (auto& job : lane.queue) {
      lane.causes.unavailable->Increment();
      (void)job.handle.Fail(msg::REPLY_UNAVAILABLE,
                            "server " + options_.server_id + " stopped before running it");
    }
    lane.queue.clear();
  };
  if (policy_.causes.unavailable) refuse_rest(policy_);
  if (advantage_.causes.unavailable) refuse_rest(advantage_);
  // The repliers stay until the destructor: requests that still come are
  // answered UNAVAILABLE (draining_), and stats() can read their counters.
  stopped_ = true;
  loader_wake_.notify_all();
  heartbeat_wake_.notify_all();
  if (loader_.joinable()) loader_.join();
  if (heartbeat_.joinable()) heartbeat_.join();
  if (status_pub_) {
    // Replies and the status travel on different writers, with no order
    // between them: give the last replies a heartbeat to arrive before
    // clients hear that this server is gone (they would fail over a request
    // that was in fact answered).
    std::this_thread::sleep_for(
        std::chrono::milliseconds(std::min<uint32_t>(options_.heartbeat_ms, 200)));
    const msg::ServerStatus last = MakeStatus();
    (void)status_pub_->Publish(last);
    (void)status_pub_->Unregister(last);
  }
  http_.reset();
}

ServerStats Server::Impl::stats() const {
  ServerStats s;
  for (const Causes* c : {&policy_.causes, &advantage_.causes}) {
    if (!c->ok) continue;
    s.answered += c->ok->value();
    s.invalid += c->invalid->value();
    s.wrong_model += c->wrong_model->value();
    s.unavailable += c->unavailable->value();
    s.expired += c->expired->value();
    s.internal += c->internal->value();
  }
  if (policy_.replier) {
    s.exhausted += policy_.replier->stats().rejected_full;
    s.expired += policy_.replier->stats().expired;
  }
  if (advantage_.replier) {
    s.exhausted += advantage_.replier->stats().rejected_full;
    s.expired += advantage_.replier->stats().expired;
  }
  if (policy_.batches) s.batches = policy_.batches->value() + advantage_.batches->value();
  if (loads_) {
    s.models_loaded = loads_->value();
    s.models_retired = retired_->value();
    s.load_failures = load_failures_->value();
  }
  s.policy_versions = Versions(msg::MODEL_POLICY);
  s.advantage_versions = Versions(msg::MODEL_ADVANTAGE);
  return s;
}

Result<std::unique_ptr<Server>> Server::Create(transport::Participant& participant,
                                               std::unique_ptr<Backend> backend,
                                               ServerOptions options) {
  if (!backend) return InvalidArgumentError("server: no backend");
  auto impl = std::make_unique<Impl>(participant, std::move(backend), std::move(options));
  HILUMI_RETURN_IF_ERROR(impl->Start());
  return std::unique_ptr<Server>(new Server(std::move(impl)));
}

Server::Server(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
Server::~Server() = default;
void Server::Drain(double timeout_ms) { impl_->Drain(timeout_ms); }
ServerStats Server::stats() const { return impl_->stats(); }
std::string Server::MetricsText() const { return impl_->MetricsText(); }
std::string Server::metrics_url() const { return impl_->metrics_url(); }
const std::string& Server::server_id() const { return impl_->server_id(); }

}  // namespace hilumi::inference
