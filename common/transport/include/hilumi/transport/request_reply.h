// Request/reply over a pair of topics: correlation, addressing, time budgets
// and backpressure, with an exact contract.
//
// Request types carry a msg::RequestHeader `header` and reply types a
// msg::ReplyHeader `header` (idl/hilumi/common.idl). The Requester fills the
// request header; the Replier copies the correlation fields into the reply.
//
// Addressing: a request to server S is published in the DDS partition
// "hilumi.server.S" ("hilumi.any" when S is ""), which only S's reader (and,
// for "", every replier that accepts untargeted requests) shares, so only S's
// process receives its bytes. Each participant has one reply reader per reply
// topic, in its own partition "hilumi.reply.<incarnation>", named in the
// request's reply_to; a reply reaches only the requester's process.
//
// The Requester's contract: every Send() ends in exactly one callback, later,
// on the participant's executor (never inside Send()): the reply; the reply's
// error code as a Status (see StatusFromReply); DEADLINE_EXCEEDED when no
// reply came within the timeout; the publish error if the request could not
// be sent; INVALID_ARGUMENT for a bad timeout or server id; or UNAVAILABLE if
// the Requester is destroyed first (that callback runs on the destroying
// thread, before the destructor returns). A reply is taken only if its
// request id, incarnation and client id match a request still waiting; late,
// duplicate and stale replies are dropped and counted.
//
// The Replier's contract: requests addressed elsewhere are never seen. A
// request whose budget ran out before its handler could start is dropped
// (counted; the requester has already given up). When `capacity` requests are
// already with the handler and unanswered, a new one is answered
// REPLY_RESOURCE_EXHAUSTED at once, without calling the handler. The handler
// gets a ReplyHandle, which may be kept and answered later from any thread
// (micro-batching); a handle destroyed unanswered answers REPLY_INTERNAL, and
// a handle that outlives its Replier does nothing harmful.
//
// Ownership: requesters and repliers keep their participant's DDS entities
// and executor alive.
// Threading: Send/Call and ReplyHandle::Send are thread-safe. Callbacks and
// handlers run on the participant's executor. Call() blocks; from a callback
// of the same participant it returns FAILED_PRECONDITION at once (the reply
// could only be delivered by the thread that would be waiting).
#ifndef HILUMI_TRANSPORT_REQUEST_REPLY_H_
#define HILUMI_TRANSPORT_REQUEST_REPLY_H_

#include <atomic>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <future>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <unordered_map>
#include <vector>

#include "hilumi/base/status.h"
#include "hilumi/transport/addressed_writers.h"
#include "hilumi/transport/participant.h"

namespace hilumi::transport {

// Status for a non-OK reply code; OK for REPLY_OK.
Status StatusFromReply(const msg::ReplyHeader& header);

// Ids of servers and clients become DDS partition names: 1..64 characters of
// [A-Za-z0-9._/-] (no DDS partition wildcards). INVALID_ARGUMENT otherwise.
Status ValidateEndpointId(std::string_view id, std::string_view what);

// "hilumi.server.<id>", or "hilumi.any" for "".
std::string ServerPartition(std::string_view server_id);
// "hilumi.reply.<incarnation as 16 lowercase hex digits>".
std::string ReplyPartition(uint64_t incarnation);

// The probe an addressed writer sends before its first real sample
// (addressed_writers.h): request_id 0 and incarnation 0, which no real request
// or reply has. Receivers ignore it.
template <typename T>
std::vector<uint8_t> ProbeSample() {
  T probe;
  probe.header().request_id(0);
  probe.header().incarnation(0);
  return SerializeCdr(probe);
}

template <typename Header>
bool IsProbe(const Header& h) {
  return h.request_id() == 0 && h.incarnation() == 0;
}

// Shared by every Requester of one participant and reply topic: the reply
// reader and the table of requests waiting for their replies. A service of
// the participant (core.h): its tasks refer to it by plain pointer.
template <typename Rep>
class ReplyRouter final : public ParticipantService {
 public:
  using Callback = std::function<void(Result<Rep>)>;
  using Clock = Executor::Clock;

  struct Stats {
    size_t pending = 0;
    uint64_t replies = 0;  // replies handed to their callback
    uint64_t late = 0;     // replies for requests no longer waiting (timed out, duplicate)
    uint64_t stale = 0;    // replies for another incarnation or client id
  };

  static Result<std::unique_ptr<ReplyRouter>> Create(ParticipantCore& participant,
                                                     const TopicDef& reply_topic) {
    std::unique_ptr<ReplyRouter> self(new ReplyRouter(participant));
    ReplyRouter* raw = self.get();
    ReaderCore::Handlers handlers;
    handlers.on_sample = [raw](std::span<const uint8_t> bytes, const SampleInfo&) {
      Rep reply;
      if (!DeserializeCdr(bytes, &reply).ok()) return false;
      raw->OnReply(std::move(reply));
      return true;
    };
    HILUMI_ASSIGN_OR_RETURN(
        self->reader_,
        ReaderCore::Create(participant,
                           SpecFor<Rep>(reply_topic, {ReplyPartition(participant.incarnation())}),
                           std::move(handlers)));
    return self;
  }

  ~ReplyRouter() override { Close(); }
  void Close() override {
    if (reader_) reader_->Close();
  }

  std::string partition() const { return ReplyPartition(participant_->incarnation()); }

  // Registers a request of `owner` that waits for a reply until `deadline`
  // and returns its id. If `failure` is not OK (or the owner already has
  // max_pending requests waiting) the request is registered as failed and
  // its callback is posted to the executor.
  uint64_t Register(uint64_t owner, const std::string& client_id, size_t max_pending,
                    Callback callback, Clock::time_point deadline, std::string description,
                    Status failure = Status::Ok()) {
    uint64_t id;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      size_t& count = pending_per_owner_[owner];
      if (failure.ok() && count >= max_pending) {
        failure = ResourceExhaustedError(std::to_string(max_pending) +
                                         " requests already wait for replies");
      }
      id = next_id_++;
      pending_.emplace(
          id, Pending{owner, client_id, std::move(callback), 0, std::move(description), failure});
      ++count;
    }
    if (!failure.ok()) {
      participant_->executor().Post([this, id] { Complete(id); });
      return id;
    }
    const auto timer = participant_->executor().ScheduleAt(deadline, [this, id] { Expire(id); });
    std::lock_guard<std::mutex> lock(mutex_);
    auto it = pending_.find(id);
    if (it != pending_.end()) it->second.timer = timer;
    return id;
  }

  // Ends request `id` with `status` (called back from the executor) if it
  // still waits and has no outcome yet.
  void Fail(uint64_t id, const Status& status) {
    Executor::TimerId timer = 0;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      auto it = pending_.find(id);
      if (it == pending_.end() || !it->second.failure.ok()) return;
      it->second.failure = status;
      timer = it->second.timer;
    }
    participant_->executor().Cancel(timer);
    participant_->executor().Post([this, id] { Complete(id); });
  }

  // No more requests of `owner` will come. Each one still waiting is called
  // back on this thread (with its failure, or UNAVAILABLE); returns after
  // every callback of `owner` running on another thread has finished.
  void CloseOwner(uint64_t owner) {
    std::vector<Pending> orphans;
    {
      std::unique_lock<std::mutex> lock(mutex_);
      for (auto it = pending_.begin(); it != pending_.end();) {
        if (it->second.owner == owner) {
          orphans.push_back(std::move(it->second));
          it = pending_.erase(it);
        } else {
          ++it;
        }
      }
      pending_per_owner_.erase(owner);
      const auto self_thread = std::this_thread::get_id();
      idle_.wait(lock, [&] {
        auto range = running_.equal_range(owner);
        for (auto it = range.first; it != range.second; ++it) {
          if (it->second != self_thread) return false;
        }
        return true;
      });
    }
    for (Pending& p : orphans) {
      participant_->executor().Cancel(p.timer);
      p.callback(p.failure.ok()
                     ? UnavailableError(p.description + ": requester destroyed before a reply")
                     : p.failure.WithContext(p.description));
    }
  }

  size_t pending(uint64_t owner) const {
    std::lock_guard<std::mutex> lock(mutex_);
    auto it = pending_per_owner_.find(owner);
    return it == pending_per_owner_.end() ? 0 : it->second;
  }

  Stats stats() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return Stats{pending_.size(), replies_, late_, stale_};
  }

  size_t MatchedWriters() const { return reader_->MatchedWriters(); }

 private:
  struct Pending {
    uint64_t owner;
    std::string client_id;
    Callback callback;
    Executor::TimerId timer;
    std::string description;
    Status failure;  // set once the outcome is a local failure
  };

  explicit ReplyRouter(ParticipantCore& participant) : participant_(&participant) {}

  // Removes request `id` and marks its callback as running on this thread,
  // in one step, so that CloseOwner() cannot miss it.
  std::optional<Pending> Take(uint64_t id) {
    std::lock_guard<std::mutex> lock(mutex_);
    auto it = pending_.find(id);
    if (it == pending_.end()) return std::nullopt;
    Pending p = std::move(it->second);
    pending_.erase(it);
    auto count = pending_per_owner_.find(p.owner);
    if (count != pending_per_owner_.end() && --count->second == 0) pending_per_owner_.erase(count);
    running_.emplace(p.owner, std::this_thread::get_id());
    return p;
  }

  // Calls back a request that Take() returned, then clears its running mark.
  void Invoke(Pending& p, Result<Rep> result) {
    p.callback(std::move(result));
    {
      std::lock_guard<std::mutex> lock(mutex_);
      auto range = running_.equal_range(p.owner);
      for (auto it = range.first; it != range.second; ++it) {
        if (it->second == std::this_thread::get_id()) {
          running_.erase(it);
          break;
        }
      }
    }
    idle_.notify_all();
  }

  void Expire(uint64_t id) {
    auto taken = Take(id);
    if (!taken) return;
    Invoke(*taken, DeadlineExceededError(taken->description + ": no reply within the timeout"));
  }

  void Complete(uint64_t id) {
    auto taken = Take(id);
    if (!taken) return;
    Invoke(*taken, taken->failure.WithContext(taken->description));
  }

  void OnReply(Rep reply) {
    const msg::ReplyHeader& h = reply.header();
    if (IsProbe(h)) return;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      if (h.incarnation() != participant_->incarnation()) {
        ++stale_;
        return;
      }
      auto it = pending_.find(h.request_id());
      if (it == pending_.end() || !it->second.failure.ok()) {
        ++late_;
        return;
      }
      if (it->second.client_id != h.client_id()) {
        ++stale_;
        return;
      }
      ++replies_;
    }
    auto taken = Take(h.request_id());
    if (!taken) return;  // expired between the two locks
    participant_->executor().Cancel(taken->timer);
    Status status = StatusFromReply(h);
    if (status.ok()) {
      Invoke(*taken, std::move(reply));
    } else {
      Invoke(*taken, status.WithContext(taken->description));
    }
  }

  ParticipantCore* participant_;
  std::shared_ptr<ReaderCore> reader_;
  mutable std::mutex mutex_;
  std::condition_variable idle_;
  std::unordered_map<uint64_t, Pending> pending_;
  std::unordered_map<uint64_t, size_t> pending_per_owner_;
  std::multimap<uint64_t, std::thread::id> running_;  // callbacks in progress, per owner
  uint64_t next_id_ = 1;
  uint64_t replies_ = 0, late_ = 0, stale_ = 0;
};

namespace internal {
// A process-wide source of Requester owner ids (never 0).
uint64_t NextOwnerId();
}  // namespace internal

template <typename Req, typename Rep>
class Requester {
 public:
  using Callback = std::function<void(Result<Rep>)>;

  struct Options {
    std::string client_id;  // shown to servers and in their logs; ValidateEndpointId rules
    TopicDef request_topic;
    TopicDef reply_topic;
    size_t max_pending = 1024;  // requests of this requester waiting at once
  };

  static Result<std::unique_ptr<Requester>> Create(Participant& participant, Options options) {
    HILUMI_RETURN_IF_ERROR(ValidateEndpointId(options.client_id, "requester client_id"));
    if (options.max_pending == 0) return InvalidArgumentError("requester: max_pending is 0");
    std::shared_ptr<ParticipantCore> core = participant.core();
    HILUMI_ASSIGN_OR_RETURN(
        auto router, core->Service<ReplyRouter<Rep>>(std::string(options.reply_topic.name), [&] {
          return ReplyRouter<Rep>::Create(*core, options.reply_topic);
        }));
    HILUMI_ASSIGN_OR_RETURN(
        auto writers, core->Service<AddressedWriters>(std::string(options.request_topic.name), [&] {
          AddressedWriters::Options o;
          o.probe = ProbeSample<Req>();
          return AddressedWriters::Create(*core, SpecFor<Req>(options.request_topic), o);
        }));
    return std::unique_ptr<Requester>(
        new Requester(std::move(core), std::move(options), router, writers));
  }

  Requester(const Requester&) = delete;
  Requester& operator=(const Requester&) = delete;
  ~Requester() { router_->CloseOwner(owner_); }

  // Longest timeout Send() and Call() accept (one day; longer ones are
  // refused with INVALID_ARGUMENT rather than overflowing the clock).
  static constexpr std::chrono::milliseconds kMaxTimeout{24 * 3600 * 1000};

  // Sends `request` to `target_server` ("" = any server) and calls `callback`
  // exactly once (see the contract above). Returns the request id. A null
  // callback is a programming error: the request is not sent (there would be
  // nobody to tell its outcome).
  uint64_t Send(Req request, const std::string& target_server, std::chrono::milliseconds timeout,
                Callback callback) {
    const std::string what =
        std::string(msg::MessageTraits<Req>::kShortName) + " to server '" + target_server + "'";
    Status bad =
        timeout.count() <= 0 || timeout > kMaxTimeout
            ? InvalidArgumentError("timeout must be 1.." + std::to_string(kMaxTimeout.count()) +
                                   " ms, got " + std::to_string(timeout.count()))
            : Status::Ok();
    if (!callback) {
      callback = [](Result<Rep>) {};
      bad = InvalidArgumentError(what + ": no callback");
    }
    if (bad.ok() && !target_server.empty()) bad = ValidateEndpointId(target_server, "server id");
    const auto deadline = Executor::Clock::now() + timeout;
    const uint64_t id = router_->Register(owner_, options_.client_id, options_.max_pending,
                                          std::move(callback), deadline, what, bad);
    if (!bad.ok()) return id;
    msg::RequestHeader& header = request.header();
    header.request_id(id);
    header.incarnation(core_->incarnation());
    header.client_id(options_.client_id);
    header.target_server(target_server);
    header.reply_to(router_->partition());
    header.sent_ns(UnixNanos());
    header.budget_ms(static_cast<double>(timeout.count()));
    Status status = writers_->Publish(ServerPartition(target_server), CdrSample(request), deadline);
    if (!status.ok()) router_->Fail(id, status);
    return id;
  }

  // Blocking convenience: Send() and wait for its outcome.
  Result<Rep> Call(Req request, const std::string& target_server,
                   std::chrono::milliseconds timeout) {
    if (core_->executor().InExecutorThread()) {
      return FailedPreconditionError(
          "Requester::Call() from a callback of the same participant would wait for a reply "
          "that only this thread can deliver; use Send() with a callback");
    }
    if (timeout.count() <= 0 || timeout > kMaxTimeout) {
      return InvalidArgumentError("timeout must be 1.." + std::to_string(kMaxTimeout.count()) +
                                  " ms, got " + std::to_string(timeout.count()));
    }
    auto done = std::make_shared<std::promise<Result<Rep>>>();
    auto future = done->get_future();
    Send(std::move(request), target_server, timeout,
         [done](Result<Rep> r) { done->set_value(std::move(r)); });
    // The callback always comes by the deadline; the margin covers a busy executor.
    if (future.wait_for(timeout + std::chrono::seconds(5)) != std::future_status::ready) {
      return InternalError("request/reply: no outcome 5 s past the deadline (executor stalled?)");
    }
    return future.get();
  }

  // Requests of this requester waiting for replies.
  size_t pending() const { return router_->pending(owner_); }
  // Writers (servers' reply writers) matched by this participant's reply reader.
  size_t reply_writers_matched() const { return router_->MatchedWriters(); }
  typename ReplyRouter<Rep>::Stats router_stats() const { return router_->stats(); }

  // Creates the writer to `target_server` now (so that discovery runs ahead)
  // and waits until the server's reader is matched and in sync with it.
  bool WaitForServer(const std::string& target_server, std::chrono::milliseconds timeout) {
    const std::string partition = ServerPartition(target_server);
    if (!writers_->Prepare(partition).ok()) return false;
    const auto end = std::chrono::steady_clock::now() + timeout;
    while (!writers_->Ready(partition)) {
      if (std::chrono::steady_clock::now() >= end) return false;
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    return true;
  }

 private:
  Requester(std::shared_ptr<ParticipantCore> core, Options options, ReplyRouter<Rep>* router,
            AddressedWriters* writers)
      : core_(std::move(core)),
        options_(std::move(options)),
        router_(router),
        writers_(writers),
        owner_(internal::NextOwnerId()) {}

  std::shared_ptr<ParticipantCore> core_;  // keeps the services below alive
  Options options_;
  ReplyRouter<Rep>* router_;
  AddressedWriters* writers_;
  uint64_t owner_;
};

// Counters of a Replier, since it was created.
struct ReplierStats {
  uint64_t accepted = 0;            // handed to the handler
  uint64_t for_others = 0;          // addressed to another server (a misrouted foreign writer)
  uint64_t expired = 0;             // budget ran out before the handler could start: dropped
  uint64_t rejected_full = 0;       // answered RESOURCE_EXHAUSTED: capacity reached
  uint64_t invalid = 0;             // undecodable or with an unusable header
  uint64_t replies = 0;             // replies published
  uint64_t late_suppressed = 0;     // answered after the budget ran out: not published
  uint64_t dropped_by_handler = 0;  // handles destroyed unanswered (answered INTERNAL)
  size_t outstanding = 0;           // with the handler now, unanswered
};

namespace internal {

// The part of a Replier that outstanding ReplyHandles refer to.
struct ReplierState {
  std::shared_ptr<ParticipantCore> core;  // a handle answering keeps it alive
  std::string server_id;
  AddressedWriters* writers = nullptr;  // a service of `core`
  std::atomic<uint64_t> accepted{0}, for_others{0}, expired{0}, rejected_full{0}, invalid{0},
      replies{0}, late_suppressed{0}, dropped_by_handler{0};
  std::atomic<size_t> outstanding{0};
};

}  // namespace internal

// The right and duty to answer one request. Move-only.
template <typename Rep>
class ReplyHandle {
 public:
  using Clock = Executor::Clock;

  ReplyHandle() = default;
  ReplyHandle(ReplyHandle&& other) noexcept { *this = std::move(other); }
  ReplyHandle& operator=(ReplyHandle&& other) noexcept {
    if (this != &other) {
      Abandon();
      state_ = std::move(other.state_);
      request_ = std::move(other.request_);
      received_ns_ = other.received_ns_;
      deadline_ = other.deadline_;
      done_ = other.done_;
      counted_ = other.counted_;
      other.done_ = true;
    }
    return *this;
  }
  ReplyHandle(const ReplyHandle&) = delete;
  ReplyHandle& operator=(const ReplyHandle&) = delete;
  ~ReplyHandle() { Abandon(); }

  // Publishes `reply` (its header's code and error are kept; correlation
  // fields are filled in). Only the first Send of a handle counts.
  Status Send(Rep reply) {
    if (done_) return FailedPreconditionError("reply handle already answered");
    done_ = true;
    auto state = state_.lock();
    if (!state) return UnavailableError("replier destroyed before the reply");
    if (counted_) state->outstanding.fetch_sub(1);
    if (Clock::now() > deadline_) {
      state->late_suppressed.fetch_add(1);
      return DeadlineExceededError("request " + std::to_string(request_.request_id()) + " from '" +
                                   request_.client_id() + "': its budget ran out; reply not sent");
    }
    msg::ReplyHeader& out = reply.header();
    out.request_id(request_.request_id());
    out.incarnation(request_.incarnation());
    out.client_id(request_.client_id());
    out.server_id(state->server_id);
    out.received_ns(received_ns_);
    out.sent_ns(UnixNanos());
    Status status = state->writers->Publish(request_.reply_to(), CdrSample(reply), deadline_);
    if (status.ok()) state->replies.fetch_add(1);
    return status;
  }

  // Answers with an error code instead of a result.
  Status Fail(msg::ReplyCode code, const std::string& error) {
    Rep reply;
    reply.header().code(code);
    reply.header().error(error);
    return Send(std::move(reply));
  }

  bool answered() const { return done_; }
  const msg::RequestHeader& request() const { return request_; }
  // When the requester stops waiting, on this process's steady clock.
  Clock::time_point deadline() const { return deadline_; }

 private:
  template <typename, typename>
  friend class Replier;

  ReplyHandle(std::weak_ptr<internal::ReplierState> state, msg::RequestHeader request,
              int64_t received_ns, Clock::time_point deadline)
      : state_(std::move(state)),
        request_(std::move(request)),
        received_ns_(received_ns),
        deadline_(deadline),
        done_(false) {}

  void Abandon() {
    if (done_) return;
    if (auto state = state_.lock()) state->dropped_by_handler.fetch_add(1);
    (void)Fail(msg::REPLY_INTERNAL, "the server dropped the request without answering");
  }

  std::weak_ptr<internal::ReplierState> state_;
  msg::RequestHeader request_;
  int64_t received_ns_ = 0;
  Clock::time_point deadline_{};
  bool done_ = true;
  bool counted_ = false;  // counts in the replier's outstanding requests
};

template <typename Req, typename Rep>
class Replier {
 public:
  using Handler = std::function<void(const Req& request, ReplyHandle<Rep> reply)>;

  struct Options {
    std::string server_id;  // answers requests addressed to this id; ValidateEndpointId rules
    TopicDef request_topic;
    TopicDef reply_topic;
    bool accept_untargeted = true;  // also answer target_server == ""
    size_t capacity = 256;          // requests with the handler, unanswered, at most
  };

  static Result<std::unique_ptr<Replier>> Create(Participant& participant, Options options,
                                                 Handler handler) {
    HILUMI_RETURN_IF_ERROR(ValidateEndpointId(options.server_id, "replier server_id"));
    if (!handler) return InvalidArgumentError("replier: no handler given");
    if (options.capacity == 0) return InvalidArgumentError("replier: capacity is 0");
    std::shared_ptr<ParticipantCore> core = participant.core();
    auto state = std::make_shared<internal::ReplierState>();
    state->core = core;
    state->server_id = options.server_id;
    HILUMI_ASSIGN_OR_RETURN(
        state->writers, core->Service<AddressedWriters>(std::string(options.reply_topic.name), [&] {
          AddressedWriters::Options o;
          o.probe = ProbeSample<Rep>();
          return AddressedWriters::Create(*core, SpecFor<Rep>(options.reply_topic), o);
        }));
    std::unique_ptr<Replier> self(new Replier(options, std::move(handler), state));
    std::vector<std::string> partitions = {ServerPartition(options.server_id)};
    if (options.accept_untargeted) partitions.push_back(ServerPartition(""));
    Replier* raw = self.get();
    ReaderCore::Handlers handlers;
    handlers.on_sample = [raw](std::span<const uint8_t> bytes, const SampleInfo& info) {
      return raw->OnRequest(bytes, info);
    };
    HILUMI_ASSIGN_OR_RETURN(
        self->reader_,
        ReaderCore::Create(*core, SpecFor<Req>(options.request_topic, partitions), handlers));
    return self;
  }

  Replier(const Replier&) = delete;
  Replier& operator=(const Replier&) = delete;
  ~Replier() { reader_->Close(); }  // no handler runs after this

  ReplierStats stats() const {
    const internal::ReplierState& s = *state_;
    return ReplierStats{s.accepted.load(),        s.for_others.load(),
                        s.expired.load(),         s.rejected_full.load(),
                        s.invalid.load(),         s.replies.load(),
                        s.late_suppressed.load(), s.dropped_by_handler.load(),
                        s.outstanding.load()};
  }
  ReaderStats reader_stats() const { return reader_->stats(); }
  size_t MatchedRequesters() const { return reader_->MatchedWriters(); }

 private:
  Replier(Options options, Handler handler, std::shared_ptr<internal::ReplierState> state)
      : options_(std::move(options)), handler_(std::move(handler)), state_(std::move(state)) {}

  // On the executor. Returns false for an undecodable sample.
  bool OnRequest(std::span<const uint8_t> bytes, const SampleInfo& info) {
    Req request;
    if (!DeserializeCdr(bytes, &request).ok()) {
      state_->invalid.fetch_add(1);
      return false;
    }
    const msg::RequestHeader& h = request.header();
    if (IsProbe(h)) return true;  // a requester's new writer getting in sync
    if (!h.target_server().empty() && h.target_server() != options_.server_id) {
      state_->for_others.fetch_add(1);
      return true;
    }
    const bool usable_reply_to = h.reply_to().rfind("hilumi.reply.", 0) == 0;
    if (!usable_reply_to) {
      state_->invalid.fetch_add(1);  // nowhere to send an answer
      return true;
    }
    const auto arrival =
        Executor::Clock::time_point(std::chrono::nanoseconds(info.arrival_steady_ns));
    const double budget_ms = h.budget_ms();
    const auto now = Executor::Clock::now();
    ReplyHandle<Rep> handle(state_, h, UnixNanos(), now + std::chrono::seconds(1));
    if (!(budget_ms > 0.0) || !std::isfinite(budget_ms)) {
      state_->invalid.fetch_add(1);
      (void)handle.Fail(
          msg::REPLY_INVALID_ARGUMENT,
          "header.budget_ms must be a finite number > 0, got " + std::to_string(budget_ms));
      return true;
    }
    handle.deadline_ = arrival + std::chrono::duration_cast<Executor::Clock::duration>(
                                     std::chrono::duration<double, std::milli>(budget_ms));
    if (now >= handle.deadline_) {
      state_->expired.fetch_add(1);
      handle.done_ = true;  // the requester gave up: say nothing
      return true;
    }
    if (state_->outstanding.load() >= options_.capacity) {
      state_->rejected_full.fetch_add(1);
      (void)handle.Fail(
          msg::REPLY_RESOURCE_EXHAUSTED,
          std::to_string(options_.capacity) + " requests already in progress on this server");
      return true;
    }
    state_->outstanding.fetch_add(1);
    handle.counted_ = true;
    state_->accepted.fetch_add(1);
    handler_(request, std::move(handle));
    return true;
  }

  const Options options_;
  Handler handler_;
  std::shared_ptr<internal::ReplierState> state_;
  std::shared_ptr<ReaderCore> reader_;
};

}  // namespace hilumi::transport

#endif  // HILUMI_TRANSPORT_REQUEST_REPLY_H_
