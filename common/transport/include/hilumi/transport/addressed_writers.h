// Writers of one topic, one per DDS partition, made on demand: how a request
// reaches only the process of its server and a reply only the process of its
// requester (a DDS writer sends a sample only to the readers it matched, and
// it matches only readers that share a partition with it).
//
// A new writer is not ready at once. Its side of the match comes first (it
// already knows the remote reader), but the remote reader only accepts data
// once it has discovered the new writer in turn, and a VOLATILE reader does
// not ask for what was written before that (Cyclone DDS drops it; measured:
// the first reply from a new Fast DDS writer to a Cyclone reader was lost).
// So each writer first publishes a probe sample (options.probe, which
// receivers recognise and ignore) and is ready once every matched reader has
// acknowledged it: a reader acknowledges only after it matched the writer.
// Samples published before that are kept (bounded) and sent when it is ready,
// or dropped and counted when their deadline passes first.
//
// Writers unused for `idle_ms` whose readers are gone (a client process that
// ended) are deleted by a sweep every few seconds; at most `max_writers` exist
// (the least recently used goes first). A writer whose reliable write fails
// on a full history (UNAVAILABLE) after blocking at least half the profile's
// max_blocking_ms is replaced by a new one on the next Publish (measured: a
// Fast DDS writer whose reader's participant left and came back in the same
// process never drained its history again); one that fails sooner is kept.
//
// Ownership: a service of its ParticipantCore (core.h), one per topic.
// Threading: all methods are thread-safe. Publish() may block like a DDS
// reliable write (up to the profile's max_blocking_ms) when a history is full.
#ifndef HILUMI_TRANSPORT_ADDRESSED_WRITERS_H_
#define HILUMI_TRANSPORT_ADDRESSED_WRITERS_H_

#include <atomic>
#include <chrono>
#include <cstdint>
#include <deque>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "hilumi/base/status.h"
#include "hilumi/transport/core.h"

namespace hilumi::transport {

class AddressedWriters final : public ParticipantService {
 public:
  using Clock = Executor::Clock;

  struct Options {
    size_t max_writers = 1024;              // partitions with a writer at once
    size_t max_waiting = 64;                // samples kept per partition while it has no reader
    std::chrono::milliseconds idle{30000};  // unused and unmatched this long: deleted
    std::chrono::milliseconds sweep_period{5000};
    std::chrono::milliseconds probe_poll{2};        // how often acknowledgement is checked
    std::chrono::milliseconds probe_give_up{5000};  // ready anyway after this long
    std::vector<uint8_t> probe;                     // serialised sample receivers ignore (required)
  };

  struct Stats {
    size_t writers = 0;    // partitions with a writer now
    size_t waiting = 0;    // samples waiting for a first matched reader
    uint64_t expired = 0;  // samples dropped: no reader matched before their deadline
    uint64_t evicted = 0;  // writers deleted to stay within max_writers
    uint64_t failed = 0;   // queued samples whose write failed, or lost with an evicted writer
    uint64_t retired = 0;  // writers replaced because a write failed on a full history
    uint64_t swept = 0;    // idle writers deleted
  };

  // `topic` names the topic, type and QoS; its partitions are ignored.
  static Result<std::unique_ptr<AddressedWriters>> Create(ParticipantCore& participant,
                                                          TopicSpec topic, Options options);
  ~AddressedWriters() override;
  // Deletes every writer (their listeners stop); Publish fails afterwards.
  void Close() override;

  // Publishes `sample` to the readers of `partition`: now if one is matched,
  // else once one matches before `deadline`. OK means sent or kept.
  [[nodiscard]] Status Publish(const std::string& partition, const OutgoingSample& sample,
                               Clock::time_point deadline);

  // Makes the writer of `partition` now, so that discovery runs ahead.
  [[nodiscard]] Status Prepare(const std::string& partition);
  // True if the writer of `partition` is ready: a reader matched it and
  // acknowledged its probe.
  bool Ready(const std::string& partition) const;
  Stats stats() const;

 private:
  struct Waiting {
    std::vector<uint8_t> bytes;
    Clock::time_point deadline;
  };
  struct Entry {
    std::mutex mutex;  // guards writer, waiting and probe_started
    std::unique_ptr<RawWriter> writer;
    std::deque<Waiting> waiting;
    std::atomic<size_t> matched{0};
    std::atomic<bool> ready{false};
    bool probing = false;
    Clock::time_point probe_started;
    Clock::time_point last_used;
  };

  AddressedWriters(ParticipantCore& participant, TopicSpec topic, Options options)
      : participant_(&participant),
        topic_(std::move(topic)),
        options_(std::move(options)),
        max_blocking_(std::chrono::milliseconds(SettingsFor(topic_.qos).max_blocking_ms)) {}
  Result<std::shared_ptr<Entry>> GetOrCreate(const std::string& partition);
  void Flush(const std::shared_ptr<Entry>& entry);
  void StartProbe(const std::shared_ptr<Entry>& entry);
  void PollProbe(const std::weak_ptr<Entry>& weak_entry);
  void PostStartProbe(const std::weak_ptr<Entry>& weak_entry);
  void Sweep();
  // Drops the writer of `partition` if it is still `entry` (a write on it
  // failed on a full history); its waiting samples are counted failed.
  void Retire(const std::string& partition, const std::shared_ptr<Entry>& entry);
  void ScheduleSweep();

  ParticipantCore* participant_;
  const TopicSpec topic_;
  const Options options_;
  mutable std::mutex mutex_;  // guards entries_ and closed_
  std::map<std::string, std::shared_ptr<Entry>> entries_;
  bool closed_ = false;
  std::atomic<uint64_t> expired_{0}, evicted_{0}, swept_{0}, failed_{0}, retired_{0};
  Clock::duration max_blocking_;  // of the topic's profile
};

}  // namespace hilumi::transport

#endif  // HILUMI_TRANSPORT_ADDRESSED_WRITERS_H_
