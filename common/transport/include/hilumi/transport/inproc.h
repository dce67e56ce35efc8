// An in-process stand-in for a DDS domain, for unit tests of everything above
// the transport layer. Participants created with Vendor::kInProcess and the
// same InProcessBus see each other like DDS participants on one domain:
// topics match by name and type name, TRANSIENT_LOCAL writers replay their
// last writer_depth samples to late readers, destroying a writer reports it
// lost to its readers (as liveliness loss would), and delivery is
// asynchronous on the bus's own dispatch thread, like a middleware thread.
//
// What it does not model: loss, reordering, QoS mismatch, bandwidth.
//
// Ownership: the bus must outlive every participant using it (they hold a
// shared_ptr, so this is automatic).
// Threading: all methods are thread-safe. Reader callbacks run on the bus's
// dispatch thread, one at a time for the whole bus.
#ifndef HILUMI_TRANSPORT_INPROC_H_
#define HILUMI_TRANSPORT_INPROC_H_

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <thread>
#include <vector>

#include "hilumi/transport/backend.h"

namespace hilumi::transport {

class InProcessBus {
 public:
  InProcessBus();
  ~InProcessBus();
  InProcessBus(const InProcessBus&) = delete;
  InProcessBus& operator=(const InProcessBus&) = delete;

  // Blocks until every sample and event queued so far has been delivered.
  void Drain();

  // --- used by the in-process backend ---
  uint64_t AddWriter(const TopicSpec& topic);
  void RemoveWriter(uint64_t writer);
  void Write(uint64_t writer, std::span<const uint8_t> sample);
  uint64_t AddReader(const TopicSpec& topic, RawReaderCallbacks callbacks);
  void RemoveReader(uint64_t reader);
  size_t MatchedReaders(uint64_t writer) const;
  size_t MatchedWriters(uint64_t reader) const;

  static WriterId IdOf(uint64_t writer);

 private:
  struct WriterEntry {
    TopicSpec topic;
    std::deque<std::vector<uint8_t>> history;  // kept for TRANSIENT_LOCAL replay
  };
  struct ReaderEntry {
    TopicSpec topic;
    RawReaderCallbacks callbacks;
  };

  static bool Matches(const TopicSpec& a, const TopicSpec& b);
  void Enqueue(std::function<void()> task);  // requires mutex_ held
  void DispatchLoop();
  // Runs `fn` on reader `id` if it still exists; called on the dispatch thread.
  void WithReader(uint64_t id, const std::function<void(ReaderEntry&)>& fn);

  mutable std::mutex mutex_;  // guards everything below except delivery
  std::condition_variable cv_;
  std::deque<std::function<void()>> queue_;
  bool busy_ = false;
  bool stopping_ = false;
  uint64_t next_id_ = 1;
  std::map<uint64_t, WriterEntry> writers_;
  std::map<uint64_t, std::shared_ptr<ReaderEntry>> readers_;
  // Held while a reader callback runs, so RemoveReader() waits for it to
  // finish. Recursive: a callback may remove readers itself.
  std::recursive_mutex delivery_mutex_;
  std::thread dispatcher_;
};

}  // namespace hilumi::transport

#endif  // HILUMI_TRANSPORT_INPROC_H_
