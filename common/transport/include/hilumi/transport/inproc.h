// An in-process stand-in for a DDS domain, for unit tests of everything above
// the transport layer. Participants created with Vendor::kInProcess and the
// same InProcessBus see each other like DDS participants on one domain:
// topics match by name, type name and a shared partition; each reader has a
// bounded history (KEEP_LAST drops its oldest sample, KEEP_ALL makes the
// writer wait up to max_blocking_ms and then fail, as a reliable DDS writer
// does); TRANSIENT_LOCAL writers replay their last writer_depth samples to
// late readers; destroying a writer reports it lost to its readers (as
// liveliness loss would).
//
// Delivery runs on the writing thread, which plays the middleware thread: it
// puts the bytes into each matched reader's history and calls the reader's
// on_data_available, which (in the typed layer) only posts work to the
// reader's executor. So, as with DDS, user callbacks never run inside
// Publish().
//
// What it does not model: loss, reordering, QoS mismatch, bandwidth. For
// tests of what sits above, FailWrites() makes writes fail as a reliable DDS
// writer's do when its history stays full (Fast DDS 2.9 does so for about 1
// bulk write in 64, docs/performance.md).
//
// Ownership: the bus must outlive every participant using it (they hold a
// shared_ptr, so this is automatic).
// Threading: all methods are thread-safe. Listener functions are called with
// no lock of the bus held.
#ifndef HILUMI_TRANSPORT_INPROC_H_
#define HILUMI_TRANSPORT_INPROC_H_

#include <condition_variable>
#include <cstdint>
#include <deque>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <set>
#include <string>
#include <vector>

#include "hilumi/transport/backend.h"

namespace hilumi::transport {

class InProcessBus {
 public:
  InProcessBus() = default;
  InProcessBus(const InProcessBus&) = delete;
  InProcessBus& operator=(const InProcessBus&) = delete;

  // --- used by the in-process backend ---
  uint64_t AddWriter(const TopicSpec& topic, RawWriterListener listener);
  void RemoveWriter(uint64_t writer);
  Status Write(uint64_t writer, const OutgoingSample& sample);
  Status Unregister(uint64_t writer, const OutgoingSample& sample);
  uint64_t AddReader(const TopicSpec& topic, RawReaderListener listener);
  void RemoveReader(uint64_t reader);
  size_t Take(uint64_t reader, size_t max_samples, const RawReader::SampleFn& fn);
  size_t MatchedReaders(uint64_t writer) const;
  size_t MatchedWriters(uint64_t reader) const;
  bool WaitUntilTaken(uint64_t writer, std::chrono::milliseconds timeout);

  static WriterId IdOf(uint64_t writer);

  // --- fault injection for tests ---
  // Writes on `topic_name` that pass `skip` more writes on it fail, `count`
  // of them, with UNAVAILABLE and nothing delivered. Replaces an earlier call.
  void FailWrites(const std::string& topic_name, uint64_t skip, uint64_t count);

 private:
  struct Item {
    std::shared_ptr<const std::vector<uint8_t>> bytes;
    SampleInfo info;
  };
  struct WriterEntry {
    TopicSpec topic;
    RawWriterListener listener;
    std::deque<Item> history;     // TRANSIENT_LOCAL replay (per instance: writer_depth)
    std::set<KeyHash> instances;  // keyed topics: instances written and not unregistered
  };
  struct ReaderEntry {
    TopicSpec topic;
    RawReaderListener listener;
    std::deque<Item> queue;  // the reader history
  };

  struct WriteFault {
    std::string topic_name;
    uint64_t skip = 0;
    uint64_t count = 0;
  };
  WriteFault fault_;  // guarded by mutex_

  static bool Matches(const TopicSpec& a, const TopicSpec& b);
  size_t MatchedReadersLocked(const TopicSpec& topic) const;
  size_t MatchedWritersLocked(const TopicSpec& topic) const;
  static size_t Capacity(const TopicSpec& topic);  // of a reader history (per instance if keyed)
  // Appends to a history, dropping the oldest sample of the same instance
  // beyond `depth` (0 = unbounded).
  static void Append(std::deque<Item>& history, Item item, size_t depth);
  // Tells the readers matching `topic` that instance `key` is gone.
  void DeliverGone(const TopicSpec& topic, uint64_t writer, const KeyHash& key, InstanceState state,
                   std::vector<std::function<void()>>& notify);

  mutable std::mutex mutex_;
  std::condition_variable space_;  // a reader history shrank
  uint64_t next_id_ = 1;
  std::map<uint64_t, WriterEntry> writers_;
  std::map<uint64_t, ReaderEntry> readers_;
};

}  // namespace hilumi::transport

#endif  // HILUMI_TRANSPORT_INPROC_H_
