// Request/reply over a pair of topics, with correlation ids, deadlines and
// addressing of one server.
//
// Request types carry a msg::RequestHeader `header` and reply types a
// msg::ReplyHeader `header` (see idl/hilumi/common.idl). The Requester fills
// the request header (request_id, client_id, target_server, sent_ns,
// deadline_ns); a Replier answers only requests addressed to it (or to "" =
// any server) and copies the correlation fields into the reply. Replies are
// seen by every requester on the topic; each keeps only its own (client_id).
//
// Every Send() ends in exactly one callback: the reply, the reply's error
// (REPLY_OVERLOADED -> UNAVAILABLE, REPLY_WRONG_MODEL -> FAILED_PRECONDITION,
// ...), DEADLINE_EXCEEDED when no reply came in time, or UNAVAILABLE when the
// Requester is destroyed first. A late reply after the deadline is dropped.
//
// Ownership: the Participant must outlive Requesters and Repliers.
// Threading: Send/Call are thread-safe. Callbacks run on a middleware thread
// or the Requester's deadline thread, never while a lock of the Requester is
// held, so a callback may call Send() again (e.g. to resend elsewhere).
// Replier handlers run on a middleware thread, one at a time; a handler may
// keep the ReplyFn and call it later from any thread (micro-batching), but
// must call it before the Participant is destroyed.
#ifndef HILUMI_TRANSPORT_REQUEST_REPLY_H_
#define HILUMI_TRANSPORT_REQUEST_REPLY_H_

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <future>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "hilumi/base/status.h"
#include "hilumi/transport/participant.h"

namespace hilumi::transport {

// Wall-clock time in Unix nanoseconds (the time base of every *_ns field).
int64_t UnixNanos();

// Status for a non-OK reply code; OK for REPLY_OK.
Status StatusFromReply(const msg::ReplyHeader& header);

template <typename Req, typename Rep>
class Requester {
 public:
  using Callback = std::function<void(Result<Rep>)>;

  struct Options {
    std::string client_id;  // identifies this requester's replies; unique on the domain
    TopicDef request_topic;
    TopicDef reply_topic;
  };

  static Result<std::unique_ptr<Requester>> Create(Participant& participant, Options options) {
    if (options.client_id.empty()) {
      return InvalidArgumentError("requester: client_id is empty, expected a unique id");
    }
    std::unique_ptr<Requester> self(new Requester(std::move(options)));
    HILUMI_ASSIGN_OR_RETURN(self->publisher_,
                            participant.CreatePublisher<Req>(self->options_.request_topic));
    Requester* raw = self.get();
    SubscriberCallbacks<Rep> callbacks;
    callbacks.on_sample = [raw](const Rep& reply, const SampleInfo&) { raw->OnReply(reply); };
    HILUMI_ASSIGN_OR_RETURN(self->subscriber_, participant.CreateSubscriber<Rep>(
                                                   self->options_.reply_topic, callbacks));
    self->timer_ = std::thread([raw] { raw->TimerLoop(); });
    return self;
  }

  Requester(const Requester&) = delete;
  Requester& operator=(const Requester&) = delete;

  ~Requester() {
    subscriber_.reset();  // no more OnReply calls after this
    std::map<uint64_t, Pending> orphans;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      stopping_ = true;
      orphans.swap(pending_);
    }
    cv_.notify_all();
    if (timer_.joinable()) timer_.join();
    for (auto& [id, pending] : orphans) {
      pending.callback(UnavailableError("request " + std::to_string(id) +
                                        ": requester shut down before a reply"));
    }
  }

  // Sends `request` to `target_server` ("" = any server). Returns the request id.
  Result<uint64_t> Send(Req request, const std::string& target_server,
                        std::chrono::milliseconds timeout, Callback callback) {
    if (timeout.count() <= 0) {
      return InvalidArgumentError("request timeout must be > 0 ms, got " +
                                  std::to_string(timeout.count()));
    }
    const auto now = std::chrono::steady_clock::now();
    const int64_t sent_ns = UnixNanos();
    uint64_t id;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      if (stopping_) return UnavailableError("requester is shutting down");
      id = next_id_++;
      pending_.emplace(id, Pending{now + timeout, std::move(callback)});
    }
    msg::RequestHeader& header = request.header();
    header.request_id(id);
    header.client_id(options_.client_id);
    header.target_server(target_server);
    header.sent_ns(sent_ns);
    header.deadline_ns(sent_ns + std::chrono::nanoseconds(timeout).count());
    cv_.notify_all();
    Status status = publisher_->Publish(request);
    if (!status.ok()) {
      std::lock_guard<std::mutex> lock(mutex_);
      pending_.erase(id);
      return status;
    }
    return id;
  }

  // Blocking convenience: Send() and wait for its outcome.
  Result<Rep> Call(Req request, const std::string& target_server,
                   std::chrono::milliseconds timeout) {
    auto done = std::make_shared<std::promise<Result<Rep>>>();
    auto future = done->get_future();
    auto sent = Send(std::move(request), target_server, timeout,
                     [done](Result<Rep> r) { done->set_value(std::move(r)); });
    if (!sent.ok()) return sent.status();
    return future.get();
  }

  size_t pending() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return pending_.size();
  }

  // Waits until at least one replier's reader matched our request writer.
  bool WaitForRepliers(std::chrono::milliseconds timeout) const {
    const auto end = std::chrono::steady_clock::now() + timeout;
    while (publisher_->MatchedReaders() == 0 || subscriber_->MatchedWriters() == 0) {
      if (std::chrono::steady_clock::now() >= end) return false;
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    return true;
  }

 private:
  struct Pending {
    std::chrono::steady_clock::time_point deadline;
    Callback callback;
  };

  explicit Requester(Options options) : options_(std::move(options)) {}

  void OnReply(const Rep& reply) {
    const msg::ReplyHeader& header = reply.header();
    if (header.client_id() != options_.client_id) return;  // someone else's reply
    Callback callback;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      auto it = pending_.find(header.request_id());
      if (it == pending_.end()) return;  // late (already timed out) or duplicate
      callback = std::move(it->second.callback);
      pending_.erase(it);
    }
    Status status = StatusFromReply(header);
    if (status.ok()) {
      callback(reply);
    } else {
      callback(status);
    }
  }

  void TimerLoop() {
    std::unique_lock<std::mutex> lock(mutex_);
    while (!stopping_) {
      const auto now = std::chrono::steady_clock::now();
      std::vector<std::pair<uint64_t, Callback>> expired;
      auto next = std::chrono::steady_clock::time_point::max();
      for (auto it = pending_.begin(); it != pending_.end();) {
        if (it->second.deadline <= now) {
          expired.emplace_back(it->first, std::move(it->second.callback));
          it = pending_.erase(it);
        } else {
          next = std::min(next, it->second.deadline);
          ++it;
        }
      }
      if (!expired.empty()) {
        lock.unlock();
        for (auto& [id, callback] : expired) {
          callback(DeadlineExceededError("request " + std::to_string(id) + " on " +
                                         options_.request_topic.name +
                                         ": no reply before the deadline"));
        }
        lock.lock();
        continue;
      }
      if (next == std::chrono::steady_clock::time_point::max()) {
        cv_.wait(lock);
      } else {
        cv_.wait_until(lock, next);
      }
    }
  }

  Options options_;
  std::unique_ptr<Publisher<Req>> publisher_;
  std::unique_ptr<Subscriber<Rep>> subscriber_;
  mutable std::mutex mutex_;
  std::condition_variable cv_;
  std::map<uint64_t, Pending> pending_;
  uint64_t next_id_ = 1;
  bool stopping_ = false;
  std::thread timer_;
};

template <typename Req, typename Rep>
class Replier {
 public:
  // Publishes the reply with its correlation fields filled from the request.
  using ReplyFn = std::function<Status(Rep)>;
  using Handler = std::function<void(const Req& request, ReplyFn reply)>;

  struct Options {
    std::string server_id;  // answers requests whose target_server is this id
    TopicDef request_topic;
    TopicDef reply_topic;
    bool accept_untargeted = true;  // also answer target_server == ""
  };

  static Result<std::unique_ptr<Replier>> Create(Participant& participant, Options options,
                                                 Handler handler) {
    if (options.server_id.empty()) {
      return InvalidArgumentError("replier: server_id is empty, expected a unique id");
    }
    if (!handler) return InvalidArgumentError("replier: no handler given");
    std::unique_ptr<Replier> self(new Replier(std::move(options), std::move(handler)));
    HILUMI_ASSIGN_OR_RETURN(auto publisher,
                            participant.CreatePublisher<Rep>(self->options_.reply_topic));
    self->publisher_ = std::shared_ptr<Publisher<Rep>>(std::move(publisher));
    Replier* raw = self.get();
    SubscriberCallbacks<Req> callbacks;
    callbacks.on_sample = [raw](const Req& request, const SampleInfo&) { raw->OnRequest(request); };
    HILUMI_ASSIGN_OR_RETURN(self->subscriber_, participant.CreateSubscriber<Req>(
                                                   self->options_.request_topic, callbacks));
    return self;
  }

  Replier(const Replier&) = delete;
  Replier& operator=(const Replier&) = delete;
  ~Replier() { subscriber_.reset(); }

  uint64_t requests_answered_to_us() const { return accepted_.load(); }
  uint64_t requests_for_others() const { return ignored_.load(); }

  size_t MatchedRequesters() const { return subscriber_->MatchedWriters(); }

 private:
  Replier(Options options, Handler handler)
      : options_(std::move(options)), handler_(std::move(handler)) {}

  void OnRequest(const Req& request) {
    const msg::RequestHeader& h = request.header();
    const bool for_us = h.target_server() == options_.server_id ||
                        (options_.accept_untargeted && h.target_server().empty());
    if (!for_us) {
      ignored_.fetch_add(1);
      return;
    }
    accepted_.fetch_add(1);
    const int64_t received_ns = UnixNanos();
    // The ReplyFn holds the publisher by shared_ptr: a handler may answer late.
    std::shared_ptr<Publisher<Rep>> publisher = publisher_;
    ReplyFn reply = [publisher, request_id = h.request_id(), client_id = h.client_id(),
                     server_id = options_.server_id, received_ns](Rep rep) {
      msg::ReplyHeader& out = rep.header();
      out.request_id(request_id);
      out.client_id(client_id);
      out.server_id(server_id);
      out.received_ns(received_ns);
      out.sent_ns(UnixNanos());
      return publisher->Publish(rep);
    };
    handler_(request, std::move(reply));
  }

  Options options_;
  Handler handler_;
  std::shared_ptr<Publisher<Rep>> publisher_;
  std::unique_ptr<Subscriber<Req>> subscriber_;
  std::atomic<uint64_t> accepted_{0};
  std::atomic<uint64_t> ignored_{0};
};

}  // namespace hilumi::transport

#endif  // HILUMI_TRANSPORT_REQUEST_REPLY_H_
