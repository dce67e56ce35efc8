// ServerDirectory and PoolClient (pool_client.h).
#include "hilumi/inference/pool_client.h"

#include <algorithm>
#include <condition_variable>
#include <map>
#include <mutex>
#include <random>
#include <set>
#include <thread>
#include <unordered_map>

#include "hilumi/transport/request_reply.h"
#include "hilumi/transport/topics.h"

namespace hilumi::inference {
namespace {

using Clock = std::chrono::steady_clock;
namespace topics = transport::topics;

double Ms(Clock::duration d) { return std::chrono::duration<double, std::milli>(d).count(); }

bool Lists(const msg::ServerStatus& s, msg::ModelKind kind, const std::string& version) {
  const auto& v = kind == msg::MODEL_POLICY ? s.policy_versions() : s.advantage_versions();
  return std::find(v.begin(), v.end(), version) != v.end();
}

}  // namespace

// ---------------------------------------------------------------- directory

class ServerDirectory::Impl : public std::enable_shared_from_this<ServerDirectory::Impl> {
 public:
  Impl(transport::Participant& participant, Options options)
      : participant_(participant), options_(options) {}

  Status Start() {
    std::weak_ptr<Impl> weak = weak_from_this();
    transport::SubscriberCallbacks<msg::ServerStatus> cb;
    cb.on_sample = [weak](const msg::ServerStatus& s, const transport::SampleInfo&) {
      if (auto self = weak.lock()) self->OnStatus(s);
    };
    cb.on_instance_gone = [weak](const msg::ServerStatus& last, transport::InstanceState) {
      if (auto self = weak.lock()) self->Lose(last.server_id(), "its status instance is gone");
    };
    HILUMI_ASSIGN_OR_RETURN(
        subscriber_, participant_.CreateSubscriber<msg::ServerStatus>(topics::kServerStatus, cb));
    ScheduleSweep();
    return Status::Ok();
  }

  void Shutdown() {
    std::lock_guard<std::mutex> lock(mutex_);
    stopped_ = true;
    participant_.executor().Cancel(sweep_timer_);
  }

  void ScheduleSweep() {
    std::weak_ptr<Impl> weak = weak_from_this();
    std::lock_guard<std::mutex> lock(mutex_);
    if (stopped_) return;
    sweep_timer_ = participant_.executor().ScheduleAt(
        Clock::now() + std::chrono::milliseconds(options_.sweep_ms), [weak] {
          if (auto self = weak.lock()) {
            self->Sweep();
            self->ScheduleSweep();
          }
        });
  }

  void OnStatus(const msg::ServerStatus& s) {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      Entry& e = servers_[s.server_id()];
      e.status = s;
      e.heard = Clock::now();
      e.alive = true;
    }
    changed_.notify_all();
    for (const auto& l : Listeners()) {
      if (l.second->on_change) l.second->on_change();
    }
  }

  void Lose(const std::string& id, const char* why) {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      auto it = servers_.find(id);
      if (it == servers_.end() || !it->second.alive) return;
      it->second.alive = false;
      ++lost_;
    }
    (void)why;
    changed_.notify_all();
    for (const auto& l : Listeners()) {
      if (l.second->on_lost) l.second->on_lost(id);
    }
  }

  void Sweep() {
    std::vector<std::string> silent;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      const auto now = Clock::now();
      for (auto it = servers_.begin(); it != servers_.end();) {
        const Entry& e = it->second;
        const double period = std::max<uint32_t>(e.status.heartbeat_ms(), 10);
        if (e.alive && Ms(now - e.heard) > options_.lost_after_heartbeats * period) {
          silent.push_back(it->first);
        }
        // Servers come and go in a long-lived pool: the list stays bounded.
        if (!e.alive && Ms(now - e.heard) > options_.forget_after_ms) {
          it = servers_.erase(it);
        } else {
          ++it;
        }
      }
    }
    for (const auto& id : silent) Lose(id, "silent");
  }

  std::vector<ServerView> Servers() const {
    std::lock_guard<std::mutex> lock(mutex_);
    std::vector<ServerView> out;
    const auto now = Clock::now();
    for (const auto& [id, e] : servers_) out.push_back({e.status, Ms(now - e.heard), e.alive});
    return out;
  }

  std::vector<ServerView> Serving(msg::ModelKind kind, const std::string& version) const {
    std::vector<ServerView> out;
    for (auto& v : Servers()) {
      if (v.alive && v.status.state() == msg::SERVER_SERVING && Lists(v.status, kind, version)) {
        out.push_back(std::move(v));
      }
    }
    return out;
  }

  bool WaitFor(msg::ModelKind kind, const std::string& version, size_t count,
               std::chrono::milliseconds timeout) const {
    const auto end = Clock::now() + timeout;
    std::unique_lock<std::mutex> lock(mutex_);
    while (true) {
      lock.unlock();
      const size_t n = Serving(kind, version).size();
      lock.lock();
      if (n >= count) return true;
      if (changed_.wait_until(lock, std::min(end, Clock::now() + std::chrono::milliseconds(50))) ==
              std::cv_status::timeout &&
          Clock::now() >= end) {
        lock.unlock();
        return Serving(kind, version).size() >= count;
      }
    }
  }

  struct Listener {
    std::function<void(const std::string&)> on_lost;
    std::function<void()> on_change;
  };

  ListenerId Listen(Listener l) {
    std::lock_guard<std::mutex> lock(listeners_mutex_);
    const ListenerId id = next_listener_++;
    listeners_[id] = std::make_shared<Listener>(std::move(l));
    return id;
  }

  void Unlisten(ListenerId id) {
    std::unique_lock<std::mutex> lock(listeners_mutex_);
    listeners_.erase(id);
    // Wait for callbacks of `id` running on other threads (not our own).
    listeners_idle_.wait(lock, [&] {
      for (const auto& [lid, thread] : running_) {
        if (lid == id && thread != std::this_thread::get_id()) return false;
      }
      return true;
    });
  }

  uint64_t lost() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return lost_;
  }

 private:
  struct Entry {
    msg::ServerStatus status;
    Clock::time_point heard;
    bool alive = false;
  };

  // A snapshot of the listeners, each marked running on this thread until the
  // returned guard goes (so that Unlisten can wait for it).
  class Running {
   public:
    Running(Impl* impl, std::vector<std::pair<ListenerId, std::shared_ptr<Listener>>> l)
        : impl_(impl), listeners_(std::move(l)) {}
    ~Running() {
      {
        std::lock_guard<std::mutex> lock(impl_->listeners_mutex_);
        for (const auto& [id, _] : listeners_) {
          auto range = impl_->running_.equal_range(id);
          for (auto it = range.first; it != range.second; ++it) {
            if (it->second == std::this_thread::get_id()) {
              impl_->running_.erase(it);
              break;
            }
          }
        }
      }
      impl_->listeners_idle_.notify_all();
    }
    using List = std::vector<std::pair<ListenerId, std::shared_ptr<Listener>>>;
    List::const_iterator begin() const { return listeners_.begin(); }
    List::const_iterator end() const { return listeners_.end(); }

   private:
    Impl* impl_;
    std::vector<std::pair<ListenerId, std::shared_ptr<Listener>>> listeners_;
  };

  Running Listeners() {
    std::vector<std::pair<ListenerId, std::shared_ptr<Listener>>> out;
    std::lock_guard<std::mutex> lock(listeners_mutex_);
    for (const auto& [id, l] : listeners_) {
      out.emplace_back(id, l);
      running_.emplace(id, std::this_thread::get_id());
    }
    return Running(this, std::move(out));
  }

  transport::Participant& participant_;
  Options options_;
  std::unique_ptr<transport::Subscriber<msg::ServerStatus>> subscriber_;
  mutable std::mutex mutex_;
  mutable std::condition_variable changed_;
  std::map<std::string, Entry> servers_;
  uint64_t lost_ = 0;
  bool stopped_ = false;
  transport::Executor::TimerId sweep_timer_ = 0;

  std::mutex listeners_mutex_;
  std::condition_variable listeners_idle_;
  std::map<ListenerId, std::shared_ptr<Listener>> listeners_;
  std::multimap<ListenerId, std::thread::id> running_;
  ListenerId next_listener_ = 1;
};

Result<std::shared_ptr<ServerDirectory>> ServerDirectory::Create(
    transport::Participant& participant, Options options) {
  if (!(options.lost_after_heartbeats >= 1) || options.sweep_ms < 1) {
    return InvalidArgumentError("server directory: lost_after_heartbeats >= 1, sweep_ms >= 1");
  }
  auto impl = std::make_shared<Impl>(participant, options);
  HILUMI_RETURN_IF_ERROR(impl->Start());
  return std::shared_ptr<ServerDirectory>(new ServerDirectory(std::move(impl)));
}

ServerDirectory::~ServerDirectory() { impl_->Shutdown(); }
std::vector<ServerView> ServerDirectory::Servers() const { return impl_->Servers(); }
std::vector<ServerView> ServerDirectory::Serving(msg::ModelKind kind,
                                                 const std::string& version) const {
  return impl_->Serving(kind, version);
}
bool ServerDirectory::WaitFor(msg::ModelKind kind, const std::string& version, size_t count,
                              std::chrono::milliseconds timeout) const {
  return impl_->WaitFor(kind, version, count, timeout);
}
uint64_t ServerDirectory::lost_count() const { return impl_->lost(); }
ServerDirectory::ListenerId ServerDirectory::Listen(std::function<void(const std::string&)> on_lost,
                                                    std::function<void()> on_change) {
  return impl_->Listen({std::move(on_lost), std::move(on_change)});
}
void ServerDirectory::Unlisten(ListenerId id) { impl_->Unlisten(id); }

// ---------------------------------------------------------------- client

class PoolClient::Impl : public std::enable_shared_from_this<PoolClient::Impl> {
 public:
  Impl(transport::Participant& participant, PoolClientOptions options,
       std::shared_ptr<ServerDirectory> directory)
      : participant_(participant),
        options_(std::move(options)),
        directory_(std::move(directory)),
        rng_(options_.seed != 0 ? options_.seed
                                : static_cast<uint64_t>(Clock::now().time_since_epoch().count())) {}

  Status Start() {
    HILUMI_RETURN_IF_ERROR(transport::ValidateEndpointId(options_.client_id, "client id"));
    if (options_.max_attempts < 1 || options_.max_attempts > 8) {
      return InvalidArgumentError("pool client: max_attempts must be 1..8");
    }
    if (!(options_.first_attempt_share > 0 && options_.first_attempt_share <= 1)) {
      return InvalidArgumentError("pool client: first_attempt_share must be in (0, 1]");
    }
    HILUMI_RETURN_IF_ERROR(policy_.Create(participant_, options_.client_id, topics::kPolicyRequest,
                                          topics::kPolicySamples));
    HILUMI_RETURN_IF_ERROR(advantage_.Create(participant_, options_.client_id,
                                             topics::kAdvantageRequest, topics::kAdvantageScore));
    std::weak_ptr<Impl> weak = weak_from_this();
    listener_ = directory_->Listen(
        [weak](const std::string& id) {
          if (auto self = weak.lock()) self->OnServerLost(id);
        },
        [weak] {
          if (auto self = weak.lock()) self->RetryParked();
        });
    return Status::Ok();
  }

  void Shutdown() {
    directory_->Unlisten(listener_);
    std::vector<std::function<void()>> endings;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      stopped_ = true;
      policy_.TakeAll(endings, participant_);
      advantage_.TakeAll(endings, participant_);
    }
    for (auto& e : endings) e();
    // The requesters call back their pending attempts now; those find no call.
    policy_.requester.reset();
    advantage_.requester.reset();
  }

  template <typename Req, typename Rep>
  void Submit(msg::ModelKind kind, Req request, std::chrono::milliseconds budget,
              std::function<void(Outcome<Rep>)> done, const std::string& target);

  PoolClientStats stats() const {
    std::lock_guard<std::mutex> lock(mutex_);
    PoolClientStats s = stats_;
    s.in_flight = policy_.calls.size() + advantage_.calls.size();
    return s;
  }

  ServerDirectory& directory() { return *directory_; }

 private:
  template <typename Req, typename Rep>
  struct Call {
    uint64_t id = 0;
    msg::ModelKind kind = msg::MODEL_POLICY;
    Req request;
    Clock::time_point start, deadline;
    std::string target;
    int attempt = 0;     // current attempt number (1-based); 0 = parked
    std::string server;  // server of the current attempt
    std::vector<std::string> tried;
    Status last_error;
    CallMetrics metrics;
    std::function<void(Outcome<Rep>)> done;
    transport::Executor::TimerId park_timer = 0;
    bool refused = false;  // refused in Submit; only its Expire answers it, it is never sent
  };

  template <typename Req, typename Rep>
  struct Kind {
    std::unique_ptr<transport::Requester<Req, Rep>> requester;
    std::unordered_map<uint64_t, std::shared_ptr<Call<Req, Rep>>> calls;

    Status Create(transport::Participant& p, const std::string& client_id,
                  const transport::TopicDef& req, const transport::TopicDef& rep) {
      typename transport::Requester<Req, Rep>::Options o;
      o.client_id = client_id;
      o.request_topic = req;
      o.reply_topic = rep;
      HILUMI_ASSIGN_OR_RETURN(requester, (transport::Requester<Req, Rep>::Create(p, o)));
      return Status::Ok();
    }
    void TakeAll(std::vector<std::function<void()>>& endings, transport::Participant& p) {
      for (auto& [id, call] : calls) {
        p.executor().Cancel(call->park_timer);
        auto c = call;
        endings.push_back([c] {
          c->metrics.total_ms = Ms(Clock::now() - c->start);
          c->done(
              Outcome<Rep>{UnavailableError("pool client destroyed before an answer"), c->metrics});
        });
      }
      calls.clear();
    }
  };

  template <typename Req, typename Rep>
  Kind<Req, Rep>& KindOf() {
    if constexpr (std::is_same_v<Req, msg::PolicyRequest>) {
      return policy_;
    } else {
      return advantage_;
    }
  }

  // Picks a server for `call` (mutex_ held): "" if none serves its version.
  template <typename Req, typename Rep>
  std::string Choose(const Call<Req, Rep>& call) {
    std::vector<ServerView> candidates =
        directory_->Serving(call.kind, call.request.model_version());
    if (!call.target.empty()) {
      for (const auto& c : candidates) {
        if (c.status.server_id() == call.target) return call.target;
      }
      return "";
    }
    std::vector<ServerView> fresh;
    for (const auto& c : candidates) {
      if (std::find(call.tried.begin(), call.tried.end(), c.status.server_id()) ==
          call.tried.end()) {
        fresh.push_back(c);
      }
    }
    if (!fresh.empty()) candidates = std::move(fresh);
    if (candidates.empty()) return "";
    auto load = [&](const ServerView& v) {
      const auto it = in_flight_.find(v.status.server_id());
      const double mine = it == in_flight_.end() ? 0.0 : static_cast<double>(it->second);
      return (v.status.queue_depth() + mine) / std::max<double>(v.status.capacity(), 1.0);
    };
    if (candidates.size() == 1) return candidates[0].status.server_id();
    std::uniform_int_distribution<size_t> pick(0, candidates.size() - 1);
    const size_t a = pick(rng_);
    size_t b = pick(rng_);
    while (b == a) b = pick(rng_);
    return load(candidates[a]) <= load(candidates[b]) ? candidates[a].status.server_id()
                                                      : candidates[b].status.server_id();
  }

  // Starts the next attempt of `call`, or parks it, or ends it (mutex_ held).
  // Returns what must run after the lock is released.
  template <typename Req, typename Rep>
  std::function<void()> Advance(const std::shared_ptr<Call<Req, Rep>>& call, bool failover);

  template <typename Req, typename Rep>
  std::function<void()> Finish(const std::shared_ptr<Call<Req, Rep>>& call, Result<Rep> result) {
    KindOf<Req, Rep>().calls.erase(call->id);
    participant_.executor().Cancel(call->park_timer);
    call->metrics.total_ms = Ms(Clock::now() - call->start);
    if (result.ok()) {
      ++stats_.ok;
      call->metrics.queue_ms = result->queue_ms();
      call->metrics.model_ms = result->model_ms();
      call->metrics.batch_size = result->batch_size();
    } else {
      ++stats_.failed;
    }
    return [call, r = std::move(result)]() mutable {
      call->done(Outcome<Rep>{std::move(r), call->metrics});
    };
  }

  template <typename Req, typename Rep>
  void OnAttempt(uint64_t id, int attempt, const std::string& server, Result<Rep> result);

  void OnServerLost(const std::string& server);
  void RetryParked();
  // Advances every call of `kind` whose current server is `server` ("" = the
  // parked ones); `lost` says the server was lost (mutex_ held).
  template <typename Req, typename Rep>
  void AdvanceOn(Kind<Req, Rep>& kind, const std::string& server, bool lost,
                 std::vector<std::function<void()>>& afters);

  template <typename Req, typename Rep>
  void Expire(uint64_t id);
  template <typename Req, typename Rep>
  Status NoServer(const Call<Req, Rep>& call) const;

  transport::Participant& participant_;
  PoolClientOptions options_;
  std::shared_ptr<ServerDirectory> directory_;
  ServerDirectory::ListenerId listener_ = 0;
  mutable std::mutex mutex_;
  std::mt19937_64 rng_;
  Kind<msg::PolicyRequest, msg::PolicySamples> policy_;
  Kind<msg::AdvantageRequest, msg::AdvantageScore> advantage_;
  std::unordered_map<std::string, size_t> in_flight_;  // our attempts per server
  uint64_t next_id_ = 1;
  PoolClientStats stats_;
  bool stopped_ = false;
};

template <typename Req, typename Rep>
void PoolClient::Impl::Submit(msg::ModelKind kind, Req request, std::chrono::milliseconds budget,
                              std::function<void(Outcome<Rep>)> done, const std::string& target) {
  auto call = std::make_shared<Call<Req, Rep>>();
  call->kind = kind;
  call->request = std::move(request);
  call->start = Clock::now();
  call->deadline = call->start + budget;
  call->target = target;
  call->done = std::move(done);
  std::function<void()> after;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    call->id = next_id_++;
    ++stats_.calls;
    auto& calls = KindOf<Req, Rep>().calls;
    if (stopped_ || budget.count() <= 0 || calls.size() >= options_.max_in_flight) {
      const Status why = stopped_ ? UnavailableError("pool client is shutting down")
                         : budget.count() <= 0
                             ? InvalidArgumentError("budget must be > 0 ms")
                             : ResourceExhaustedError(std::to_string(options_.max_in_flight) +
                                                      " requests of this client already wait");
      // Answered from the executor like every other outcome, through the
      // calls table, so that a client destroyed first still answers it once.
      call->last_error = why;
      call->refused = true;
      calls.emplace(call->id, call);
      std::weak_ptr<Impl> weak = weak_from_this();
      const uint64_t id = call->id;
      call->park_timer = participant_.executor().ScheduleAt(Clock::now(), [weak, id] {
        if (auto self = weak.lock()) self->Expire<Req, Rep>(id);
      });
      return;
    }
    calls.emplace(call->id, call);
    after = Advance(call, false);
  }
  if (after) after();
}

template <typename Req, typename Rep>
std::function<void()> PoolClient::Impl::Advance(const std::shared_ptr<Call<Req, Rep>>& call,
                                                bool failover) {
  const auto now = Clock::now();
  const int max_attempts = call->target.empty() ? options_.max_attempts : 1;
  if (call->attempt >= max_attempts || now + std::chrono::milliseconds(2) >= call->deadline) {
    if (call->attempt == 0 && call->last_error.ok()) return Finish<Req, Rep>(call, NoServer(*call));
    Status why = call->last_error.ok() ? DeadlineExceededError("budget ended") : call->last_error;
    return Finish<Req, Rep>(
        call, why.WithContext("after " + std::to_string(call->attempt) + " attempt(s)"));
  }
  const std::string server = Choose(*call);
  if (server.empty()) {
    if (call->park_timer == 0) {
      if (call->attempt == 0) ++stats_.waited_for_server;
      std::weak_ptr<Impl> weak = weak_from_this();
      const uint64_t id = call->id;
      call->park_timer = participant_.executor().ScheduleAt(call->deadline, [weak, id] {
        if (auto self = weak.lock()) self->Expire<Req, Rep>(id);
      });
    }
    call->server.clear();
    return nullptr;
  }
  if (call->park_timer != 0) {
    participant_.executor().Cancel(call->park_timer);
    call->park_timer = 0;
  }
  if (failover || call->attempt > 0) ++stats_.failovers;
  ++call->attempt;
  call->server = server;
  call->tried.push_back(server);
  call->metrics.attempts = call->attempt;
  call->metrics.servers.push_back(server);
  ++in_flight_[server];
  const auto remaining = call->deadline - now;
  auto timeout = remaining;
  const int left = max_attempts - call->attempt + 1;
  if (left > 1) {
    timeout =
        call->attempt == 1
            ? std::chrono::duration_cast<Clock::duration>(remaining * options_.first_attempt_share)
            : remaining / left;
  }
  const auto timeout_ms = std::max<std::chrono::milliseconds>(
      std::chrono::milliseconds(1), std::chrono::duration_cast<std::chrono::milliseconds>(timeout));
  std::weak_ptr<Impl> weak = weak_from_this();
  const uint64_t id = call->id;
  const int attempt = call->attempt;
  auto* requester = KindOf<Req, Rep>().requester.get();
  Req copy = call->request;
  return [weak, requester, copy = std::move(copy), server, timeout_ms, id, attempt]() mutable {
    requester->Send(std::move(copy), server, timeout_ms,
                    [weak, id, attempt, server](Result<Rep> r) {
                      if (auto self = weak.lock())
                        self->OnAttempt<Req, Rep>(id, attempt, server, std::move(r));
                    });
  };
}

template <typename Req, typename Rep>
void PoolClient::Impl::OnAttempt(uint64_t id, int attempt, const std::string& server,
                                 Result<Rep> result) {
  std::function<void()> after;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    auto it_inflight = in_flight_.find(server);
    if (it_inflight != in_flight_.end() && it_inflight->second > 0 && --it_inflight->second == 0) {
      in_flight_.erase(it_inflight);
    }
    auto& calls = KindOf<Req, Rep>().calls;
    auto it = calls.find(id);
    if (it == calls.end() || it->second->attempt != attempt) {
      if (result.ok()) ++stats_.late_ignored;
      return;
    }
    auto call = it->second;
    if (result.ok()) {
      after = Finish<Req, Rep>(call, std::move(result));
    } else {
      const StatusCode code = result.status().code();
      const bool retry = code != StatusCode::kInvalidArgument;
      call->last_error = result.status();
      call->metrics.failover = result.status().message();
      after = retry ? Advance(call, true) : Finish<Req, Rep>(call, result.status());
    }
  }
  if (after) after();
}

template <typename Req, typename Rep>
void PoolClient::Impl::AdvanceOn(Kind<Req, Rep>& kind, const std::string& server, bool lost,
                                 std::vector<std::function<void()>>& afters) {
  std::vector<std::shared_ptr<Call<Req, Rep>>> moved;
  for (auto& [id, call] : kind.calls) {
    if (call->server == server && !call->refused) moved.push_back(call);
  }
  for (auto& call : moved) {
    if (lost) {
      call->last_error = UnavailableError("server '" + server + "' was lost");
      call->metrics.failover = "server '" + server + "' lost";
    }
    afters.push_back(Advance<Req, Rep>(call, lost));
  }
}

void PoolClient::Impl::OnServerLost(const std::string& server) {
  std::vector<std::function<void()>> afters;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    AdvanceOn(policy_, server, true, afters);
    AdvanceOn(advantage_, server, true, afters);
  }
  for (auto& f : afters) {
    if (f) f();
  }
}

void PoolClient::Impl::RetryParked() {
  std::vector<std::function<void()>> afters;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    AdvanceOn(policy_, "", false, afters);  // parked calls have no server
    AdvanceOn(advantage_, "", false, afters);
  }
  for (auto& f : afters) {
    if (f) f();
  }
}

template <typename Req, typename Rep>
Status PoolClient::Impl::NoServer(const Call<Req, Rep>& call) const {
  std::string seen;
  for (const auto& v : directory_->Servers()) {
    seen += (seen.empty() ? "" : "; ") + v.status.server_id() + (v.alive ? "" : " (lost)") + " [";
    const auto& versions =
        call.kind == msg::MODEL_POLICY ? v.status.policy_versions() : v.status.advantage_versions();
    for (size_t i = 0; i < versions.size(); ++i) seen += (i ? ", " : "") + versions[i];
    seen += "]";
  }
  const std::string kind = call.kind == msg::MODEL_POLICY ? "policy" : "advantage";
  const std::string what =
      call.target.empty() ? "no server serves " : "server '" + call.target + "' does not serve ";
  return DeadlineExceededError(
      what + kind + " version '" + call.request.model_version() +
      "'; waited the whole budget (servers: " + (seen.empty() ? "none" : seen) + ")");
}

template <typename Req, typename Rep>
void PoolClient::Impl::Expire(uint64_t id) {
  std::function<void()> after;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    auto& calls = KindOf<Req, Rep>().calls;
    auto it = calls.find(id);
    if (it == calls.end() || !it->second->server.empty()) return;
    auto call = it->second;
    call->park_timer = 0;
    after = Finish<Req, Rep>(call, call->last_error.ok() ? NoServer(*call) : call->last_error);
  }
  if (after) after();
}

Result<std::unique_ptr<PoolClient>> PoolClient::Create(transport::Participant& participant,
                                                       PoolClientOptions options,
                                                       std::shared_ptr<ServerDirectory> directory) {
  if (!directory) {
    HILUMI_ASSIGN_OR_RETURN(directory, ServerDirectory::Create(participant));
  }
  auto impl = std::make_shared<Impl>(participant, std::move(options), std::move(directory));
  HILUMI_RETURN_IF_ERROR(impl->Start());
  return std::unique_ptr<PoolClient>(new PoolClient(std::move(impl)));
}

PoolClient::~PoolClient() { impl_->Shutdown(); }

void PoolClient::SamplePolicy(msg::PolicyRequest request, std::chrono::milliseconds budget,
                              std::function<void(PolicyOutcome)> done, const std::string& target) {
  impl_->Submit<msg::PolicyRequest, msg::PolicySamples>(msg::MODEL_POLICY, std::move(request),
                                                        budget, std::move(done), target);
}

void PoolClient::ScoreAdvantage(msg::AdvantageRequest request, std::chrono::milliseconds budget,
                                std::function<void(AdvantageOutcome)> done,
                                const std::string& target) {
  impl_->Submit<msg::AdvantageRequest, msg::AdvantageScore>(
      msg::MODEL_ADVANTAGE, std::move(request), budget, std::move(done), target);
}

PoolClientStats PoolClient::stats() const { return impl_->stats(); }
ServerDirectory& PoolClient::directory() { return impl_->directory(); }

}  // namespace hilumi::inference
