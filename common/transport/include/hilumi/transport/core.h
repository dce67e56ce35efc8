// The untyped machinery under Participant, Publisher<T>, Subscriber<T> and
// request/reply: what one participant shares among its endpoints, and the
// reader pump that moves samples from a DDS reader history to user callbacks
// on the participant's executor. Application code uses participant.h and
// request_reply.h; this header is public only because their templates use it.
//
// Lifetimes: every user-facing endpoint (Publisher, Subscriber, Requester,
// Replier) holds a shared_ptr to its ParticipantCore, so the DDS participant
// and the executor live until the last endpoint is gone, whatever order the
// application destroys things in. Objects shared by the endpoints of a
// participant (reply routers, addressed writers) are services owned by the
// core itself: they are closed, then the executor is stopped, then they are
// destroyed, so their executor tasks may refer to them by plain pointer.
// Executor tasks never own a ParticipantCore, so it is destroyed on an
// application thread (unless the application destroys its last endpoint
// from inside one of the participant's callbacks; then the executor thread
// is detached and ends after that callback).
// Threading: all methods are thread-safe unless a comment says otherwise.
#ifndef HILUMI_TRANSPORT_CORE_H_
#define HILUMI_TRANSPORT_CORE_H_

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <span>
#include <string>
#include <thread>
#include <typeindex>
#include <utility>

#include "hilumi/base/status.h"
#include "hilumi/transport/backend.h"
#include "hilumi/transport/executor.h"

namespace hilumi::transport {

// An object shared by the endpoints of one participant; see Service().
class ParticipantService {
 public:
  virtual ~ParticipantService() = default;
  // Stops taking input (closes readers); called before the executor stops.
  virtual void Close() = 0;
};

class ParticipantCore {
 public:
  static Result<std::shared_ptr<ParticipantCore>> Create(const ParticipantOptions& options);
  ParticipantCore(const ParticipantCore&) = delete;
  ParticipantCore& operator=(const ParticipantCore&) = delete;
  ~ParticipantCore();

  Backend& backend() { return *backend_; }
  Executor& executor() { return *executor_; }
  const ParticipantOptions& options() const { return options_; }
  // Random, non-zero, drawn when the participant is created: a restarted
  // process (or a re-created participant) never reuses one.
  uint64_t incarnation() const { return incarnation_; }

  // The one service of kind T for `key` (e.g. the reply router of a topic),
  // made by `make` the first time. It lives as long as the core.
  template <typename T>
  Result<T*> Service(const std::string& key,
                     const std::function<Result<std::unique_ptr<T>>()>& make) {
    std::lock_guard<std::mutex> lock(services_mutex_);
    auto& slot = services_[{std::type_index(typeid(T)), key}];
    if (!slot) {
      HILUMI_ASSIGN_OR_RETURN(std::unique_ptr<T> made, make());
      slot = std::move(made);
    }
    return static_cast<T*>(slot.get());
  }

 private:
  ParticipantCore(ParticipantOptions options, uint64_t incarnation)
      : options_(std::move(options)), incarnation_(incarnation) {}

  ParticipantOptions options_;
  uint64_t incarnation_;
  std::unique_ptr<Backend> backend_;
  std::unique_ptr<Executor> executor_;
  std::mutex services_mutex_;
  std::map<std::pair<std::type_index, std::string>, std::unique_ptr<ParticipantService>> services_;
};

// Counters of one reader, since it was created.
struct ReaderStats {
  uint64_t samples = 0;          // samples handed to on_sample
  uint64_t bytes = 0;            // their serialised bytes (as received)
  uint64_t invalid = 0;          // samples that did not decode
  uint64_t middleware_lost = 0;  // loss the DDS implementation reported (sequence gaps)
  uint64_t middleware_rejected = 0;
  uint64_t events_dropped = 0;  // writer alive/lost events beyond the bounded event queue
};

// Pumps one DDS reader: the middleware's on_data_available posts one drain
// task (at most one queued or running at a time), which takes up to
// kBatch samples on the executor and calls the handlers, then re-posts
// itself if more may be waiting, so one busy reader cannot starve others.
class ReaderCore : public std::enable_shared_from_this<ReaderCore> {
 public:
  static constexpr size_t kBatch = 32;
  static constexpr size_t kMaxQueuedEvents = 1024;

  struct Handlers {
    // Returns false if the sample did not decode (counted as invalid).
    std::function<bool(std::span<const uint8_t> sample, const SampleInfo& info)> on_sample;
    std::function<void(const WriterId& writer)> on_writer_alive;
    std::function<void(const WriterId& writer)> on_writer_lost;
    // Keyed topics: an instance was disposed or lost its last writer.
    std::function<void(const SampleInfo& info)> on_instance_gone;
  };

  // `participant` must outlive the reader (its owner holds the core).
  static Result<std::shared_ptr<ReaderCore>> Create(ParticipantCore& participant,
                                                    const TopicSpec& spec, Handlers handlers);
  ~ReaderCore();

  // After Close() returns no handler runs any more, except the one that
  // called Close(), if it was called from inside a handler of this reader.
  void Close();

  size_t MatchedWriters() const;
  ReaderStats stats() const;
  const TopicSpec& spec() const { return spec_; }

 private:
  ReaderCore(ParticipantCore& participant, TopicSpec spec, Handlers handlers)
      : participant_(&participant), spec_(std::move(spec)), handlers_(std::move(handlers)) {}
  void Schedule();
  void QueueEvent(const WriterId& writer, bool alive);
  void Drain();

  ParticipantCore* participant_;
  const TopicSpec spec_;
  Handlers handlers_;
  std::unique_ptr<RawReader> raw_;

  std::atomic<bool> scheduled_{false};
  std::atomic<bool> closed_{false};
  mutable std::mutex mutex_;
  std::condition_variable idle_;
  bool running_ = false;
  bool rerun_ = false;  // a drain was asked for while one ran
  std::thread::id running_thread_;
  std::deque<std::pair<WriterId, bool>> events_;  // (writer, alive)
  std::unique_ptr<RawReader> retired_;            // closed from its own handler: deleted after it
  std::atomic<uint64_t> samples_{0}, bytes_{0}, invalid_{0}, events_dropped_{0};
};

}  // namespace hilumi::transport

#endif  // HILUMI_TRANSPORT_CORE_H_
