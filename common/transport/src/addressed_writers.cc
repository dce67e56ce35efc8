#include "hilumi/transport/addressed_writers.h"

#include <algorithm>

namespace hilumi::transport {
namespace {
constexpr size_t kEncapsulationHeaderSizeForProbe = 4;
}  // namespace

Result<std::unique_ptr<AddressedWriters>> AddressedWriters::Create(ParticipantCore& participant,
                                                                   TopicSpec topic,
                                                                   Options options) {
  if (options.max_writers == 0 || options.max_waiting == 0) {
    return InvalidArgumentError("addressed writers: max_writers and max_waiting must be > 0");
  }
  if (options.probe.size() < kEncapsulationHeaderSizeForProbe) {
    return InvalidArgumentError("addressed writers: no probe sample given");
  }
  topic.partitions.clear();
  std::unique_ptr<AddressedWriters> self(
      new AddressedWriters(participant, std::move(topic), std::move(options)));
  self->ScheduleSweep();
  return self;
}

// Tasks posted by this service refer to it by plain pointer: it is closed
// before the executor stops and destroyed after (core.h).
AddressedWriters::~AddressedWriters() { Close(); }

void AddressedWriters::Close() {
  std::map<std::string, std::shared_ptr<Entry>> entries;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    closed_ = true;
    entries.swap(entries_);
  }
  for (auto& [partition, entry] : entries) {
    std::unique_ptr<RawWriter> writer;
    {
      std::lock_guard<std::mutex> lock(entry->mutex);
      writer = std::move(entry->writer);
    }
    writer.reset();  // waits for its listener calls to finish
  }
}

void AddressedWriters::ScheduleSweep() {
  participant_->executor().ScheduleAt(Clock::now() + options_.sweep_period, [this] {
    Sweep();
    ScheduleSweep();
  });
}

void AddressedWriters::PostStartProbe(const std::weak_ptr<Entry>& weak_entry) {
  participant_->executor().Post([this, weak_entry] {
    if (auto e = weak_entry.lock()) StartProbe(e);
  });
}

Result<std::shared_ptr<AddressedWriters::Entry>> AddressedWriters::GetOrCreate(
    const std::string& partition) {
  std::shared_ptr<Entry> evicted;  // deleted after the lock is released
  std::lock_guard<std::mutex> lock(mutex_);
  if (closed_) return UnavailableError("participant is shutting down");
  auto it = entries_.find(partition);
  if (it != entries_.end()) {
    it->second->last_used = Clock::now();
    return it->second;
  }
  if (entries_.size() >= options_.max_writers) {
    // Evict the least recently used, preferring one that has no reader.
    auto victim = entries_.end();
    for (auto e = entries_.begin(); e != entries_.end(); ++e) {
      if (victim == entries_.end()) {
        victim = e;
        continue;
      }
      const bool better_idle =
          (e->second->matched.load() == 0) > (victim->second->matched.load() == 0);
      const bool same_idle =
          (e->second->matched.load() == 0) == (victim->second->matched.load() == 0);
      if (better_idle || (same_idle && e->second->last_used < victim->second->last_used)) {
        victim = e;
      }
    }
    evicted = victim->second;
    entries_.erase(victim);
    evicted_.fetch_add(1);
    {
      std::lock_guard<std::mutex> entry_lock(evicted->mutex);
      failed_.fetch_add(evicted->waiting.size());  // its queued samples go with it: counted
    }
  }
  auto entry = std::make_shared<Entry>();
  entry->last_used = Clock::now();
  std::weak_ptr<Entry> weak_entry = entry;
  RawWriterListener listener;
  // On a middleware thread; the writer (and so this listener) is deleted
  // before this service, in Close() at the latest.
  listener.on_matched = [this, weak_entry](size_t matched) {
    auto e = weak_entry.lock();
    if (!e) return;
    e->matched.store(matched);
    if (matched == 0) {
      e->ready.store(false);  // the next reader must get in sync first
      return;
    }
    PostStartProbe(weak_entry);
  };
  TopicSpec spec = topic_;
  spec.partitions = {partition};
  HILUMI_ASSIGN_OR_RETURN(auto writer, participant_->backend().CreateWriter(spec, listener));
  bool matched_already;
  {
    std::lock_guard<std::mutex> entry_lock(entry->mutex);
    entry->matched.store(std::max(entry->matched.load(), writer->MatchedReaders()));
    entry->writer = std::move(writer);
    matched_already = entry->matched.load() > 0;
  }
  entries_.emplace(partition, entry);
  if (matched_already) PostStartProbe(weak_entry);
  return entry;
}

void AddressedWriters::StartProbe(const std::shared_ptr<Entry>& entry) {
  {
    std::lock_guard<std::mutex> lock(entry->mutex);
    if (entry->writer == nullptr || entry->probing) return;
    entry->probing = true;
    entry->probe_started = Clock::now();
    // Written even when the writer is ready already: a reader that matched
    // later (a second server on "hilumi.any") gets in sync the same way.
    (void)entry->writer->WriteBytes(options_.probe);
  }
  PollProbe(entry);
}

void AddressedWriters::PollProbe(const std::weak_ptr<Entry>& weak_entry) {
  auto entry = weak_entry.lock();
  if (!entry) return;
  bool done;
  {
    std::lock_guard<std::mutex> lock(entry->mutex);
    if (entry->writer == nullptr) return;  // closed
    done = entry->writer->WaitForAcknowledgments(std::chrono::milliseconds(0)).ok() ||
           Clock::now() - entry->probe_started > options_.probe_give_up;
    if (done) entry->probing = false;
  }
  if (done) {
    entry->ready.store(true);
    Flush(entry);
    return;
  }
  participant_->executor().ScheduleAt(Clock::now() + options_.probe_poll,
                                      [this, weak_entry] { PollProbe(weak_entry); });
}

Status AddressedWriters::Publish(const std::string& partition, const OutgoingSample& sample,
                                 Clock::time_point deadline) {
  HILUMI_ASSIGN_OR_RETURN(std::shared_ptr<Entry> entry, GetOrCreate(partition));
  // The caller holds the participant, so Close() (which deletes the writer)
  // cannot run during this write.
  if (entry->ready.load()) {
    const auto started = Clock::now();
    Status written = entry->writer->Write(sample);
    // A reliable history still full after max_blocking_time: measured with
    // Fast DDS when a reader's process left and came back in the same
    // process, its history never drained again. A new writer starts empty
    // (and probes its readers first); the next Publish makes it. A write
    // that failed well before max_blocking_time is not that: Fast DDS 2.9
    // fails about 1 bulk write in 64 within 15-110 ms and the next write
    // succeeds, and replacing the writer each time (a new match, samples
    // waiting for it) cost more than the failure (docs/performance.md).
    if (written.code() == StatusCode::kUnavailable && Clock::now() - started >= max_blocking_ / 2) {
      Retire(partition, entry);
    }
    return written;
  }
  Waiting waiting;
  waiting.bytes.resize(sample.max_size);
  const size_t n = sample.write(sample.context, waiting.bytes.data(), waiting.bytes.size());
  if (n == 0) return InternalError("topic '" + topic_.topic_name + "': sample did not serialise");
  waiting.bytes.resize(n);
  waiting.deadline = deadline;
  {
    std::lock_guard<std::mutex> lock(entry->mutex);
    if (entry->waiting.size() >= options_.max_waiting) {
      return ResourceExhaustedError("topic '" + topic_.topic_name + "' partition '" + partition +
                                    "': " + std::to_string(options_.max_waiting) +
                                    " samples already wait for a first matched reader");
    }
    entry->waiting.push_back(std::move(waiting));
  }
  // The writer may have become ready between the check and the push.
  if (entry->ready.load()) Flush(entry);
  return Status::Ok();
}

void AddressedWriters::Flush(const std::shared_ptr<Entry>& entry) {
  std::lock_guard<std::mutex> lock(entry->mutex);
  const auto now = Clock::now();
  while (!entry->waiting.empty() && entry->writer != nullptr) {
    Waiting w = std::move(entry->waiting.front());
    entry->waiting.pop_front();
    if (w.deadline <= now) {
      expired_.fetch_add(1);
      continue;
    }
    // A failure here has nobody to tell but the counter: the request's own
    // deadline reports it to its sender.
    if (!entry->writer->WriteBytes(w.bytes).ok()) failed_.fetch_add(1);
  }
}

void AddressedWriters::Retire(const std::string& partition, const std::shared_ptr<Entry>& entry) {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    auto it = entries_.find(partition);
    if (it == entries_.end() || it->second != entry) return;  // already replaced
    entries_.erase(it);
    retired_.fetch_add(1);
  }
  std::lock_guard<std::mutex> lock(entry->mutex);
  failed_.fetch_add(entry->waiting.size());
  entry->waiting.clear();
  // The writer goes with the last reference to the entry (this caller's).
}

void AddressedWriters::Sweep() {
  std::vector<std::shared_ptr<Entry>> doomed;
  const auto now = Clock::now();
  {
    std::lock_guard<std::mutex> lock(mutex_);
    for (auto it = entries_.begin(); it != entries_.end();) {
      Entry& e = *it->second;
      {
        std::lock_guard<std::mutex> entry_lock(e.mutex);
        while (!e.waiting.empty() && e.waiting.front().deadline <= now) {
          e.waiting.pop_front();
          expired_.fetch_add(1);
        }
      }
      if (e.matched.load() == 0 && now - e.last_used > options_.idle) {
        std::lock_guard<std::mutex> entry_lock(e.mutex);
        if (e.waiting.empty()) {
          doomed.push_back(it->second);
          it = entries_.erase(it);
          swept_.fetch_add(1);
          continue;
        }
      }
      ++it;
    }
  }
}

Status AddressedWriters::Prepare(const std::string& partition) {
  return GetOrCreate(partition).status();
}

bool AddressedWriters::Ready(const std::string& partition) const {
  std::lock_guard<std::mutex> lock(mutex_);
  auto it = entries_.find(partition);
  return it != entries_.end() && it->second->ready.load() && it->second->matched.load() > 0;
}

AddressedWriters::Stats AddressedWriters::stats() const {
  Stats s;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    s.writers = entries_.size();
    for (const auto& [name, entry] : entries_) {
      std::lock_guard<std::mutex> entry_lock(entry->mutex);
      s.waiting += entry->waiting.size();
    }
  }
  s.expired = expired_.load();
  s.evicted = evicted_.load();
  s.failed = failed_.load();
  s.retired = retired_.load();
  s.swept = swept_.load();
  return s;
}

}  // namespace hilumi::transport
