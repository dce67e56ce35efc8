#include <algorithm>
#include <cstring>
#include <functional>

#include "backends.h"
#include "hilumi/transport/inproc.h"

namespace hilumi::transport {

WriterId InProcessBus::IdOf(uint64_t writer) {
  WriterId id;
  std::memcpy(id.bytes.data(), &writer, sizeof(writer));
  return id;
}

bool InProcessBus::Matches(const TopicSpec& a, const TopicSpec& b) {
  if (a.topic_name != b.topic_name || a.type_name != b.type_name) return false;
  // No partition list means the default partition "", as in DDS.
  static const std::vector<std::string> kDefault = {""};
  const auto& pa = a.partitions.empty() ? kDefault : a.partitions;
  const auto& pb = b.partitions.empty() ? kDefault : b.partitions;
  for (const std::string& x : pa) {
    if (std::find(pb.begin(), pb.end(), x) != pb.end()) return true;
  }
  return false;
}

size_t InProcessBus::Capacity(const TopicSpec& topic) {
  const QosSettings s = SettingsFor(topic.qos);
  if (s.keep_all) return s.max_samples > 0 ? static_cast<size_t>(s.max_samples) : SIZE_MAX;
  return static_cast<size_t>(std::max(1, s.reader_depth));
}

void InProcessBus::Append(std::deque<Item>& history, Item item, size_t depth) {
  const KeyHash key = item.info.key;
  history.push_back(std::move(item));
  if (depth == 0) return;
  size_t same = 0;
  for (const Item& i : history) same += i.info.key == key;
  for (auto it = history.begin(); same > depth && it != history.end();) {
    if (it->info.key == key) {
      it = history.erase(it);
      --same;
    } else {
      ++it;
    }
  }
}

void InProcessBus::DeliverGone(const TopicSpec& topic, uint64_t writer, const KeyHash& key,
                               InstanceState state, std::vector<std::function<void()>>& notify) {
  SampleInfo info{IdOf(writer), UnixNanos(), SteadyNanos()};
  info.state = state;
  info.key = key;
  for (auto& [reader_id, reader] : readers_) {
    if (!Matches(reader.topic, topic)) continue;
    reader.queue.push_back(Item{nullptr, info});
    if (reader.listener.on_data_available) notify.push_back(reader.listener.on_data_available);
  }
}

size_t InProcessBus::MatchedReadersLocked(const TopicSpec& topic) const {
  size_t n = 0;
  for (const auto& [id, reader] : readers_) n += Matches(reader.topic, topic);
  return n;
}

size_t InProcessBus::MatchedWritersLocked(const TopicSpec& topic) const {
  size_t n = 0;
  for (const auto& [id, writer] : writers_) n += Matches(writer.topic, topic);
  return n;
}

uint64_t InProcessBus::AddWriter(const TopicSpec& topic, RawWriterListener listener) {
  std::vector<std::function<void()>> notify;
  uint64_t id;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    id = next_id_++;
    writers_.emplace(id, WriterEntry{topic, listener, {}, {}});
    for (auto& [reader_id, reader] : readers_) {
      if (!Matches(reader.topic, topic)) continue;
      if (reader.listener.on_writer_alive) {
        notify.push_back([fn = reader.listener.on_writer_alive, id] { fn(IdOf(id)); });
      }
    }
    const size_t matched = MatchedReadersLocked(topic);
    if (matched > 0 && listener.on_matched) {
      notify.push_back([fn = listener.on_matched, matched] { fn(matched); });
    }
  }
  for (auto& fn : notify) fn();
  return id;
}

void InProcessBus::RemoveWriter(uint64_t writer) {
  std::vector<std::function<void()>> notify;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    auto it = writers_.find(writer);
    if (it == writers_.end()) return;
    for (const KeyHash& key : it->second.instances) {
      DeliverGone(it->second.topic, writer, key, InstanceState::kNoWriters, notify);
    }
    for (auto& [reader_id, reader] : readers_) {
      if (!Matches(reader.topic, it->second.topic)) continue;
      if (reader.listener.on_writer_lost) {
        notify.push_back([fn = reader.listener.on_writer_lost, writer] { fn(IdOf(writer)); });
      }
    }
    writers_.erase(it);
  }
  for (auto& fn : notify) fn();
}

void InProcessBus::FailWrites(const std::string& topic_name, uint64_t skip, uint64_t count) {
  std::lock_guard<std::mutex> lock(mutex_);
  fault_ = WriteFault{topic_name, skip, count};
}

Status InProcessBus::Write(uint64_t writer, const OutgoingSample& sample) {
  auto bytes = std::make_shared<std::vector<uint8_t>>(sample.max_size);
  const size_t written = sample.write(sample.context, bytes->data(), bytes->size());
  if (written < 4 || written > bytes->size()) {
    return InternalError("inproc: a sample did not serialise");
  }
  bytes->resize(written);
  std::vector<std::function<void()>> notify;
  {
    std::unique_lock<std::mutex> lock(mutex_);
    auto it = writers_.find(writer);
    if (it == writers_.end()) return FailedPreconditionError("inproc: writer was removed");
    const TopicSpec topic = it->second.topic;
    const QosSettings qos = SettingsFor(topic.qos);
    if (fault_.count > 0 && fault_.topic_name == topic.topic_name) {
      if (fault_.skip > 0) {
        --fault_.skip;
      } else {
        --fault_.count;
        return UnavailableError("inproc: write on '" + topic.topic_name +
                                "' failed (injected by FailWrites)");
      }
    }
    if (qos.keep_all) {
      // A reliable KEEP_ALL writer waits for room in every matched history.
      const auto full = [&] {
        for (const auto& [id, reader] : readers_) {
          if (Matches(reader.topic, topic) && reader.queue.size() >= Capacity(reader.topic)) {
            return true;
          }
        }
        return false;
      };
      if (!space_.wait_for(lock, std::chrono::milliseconds(qos.max_blocking_ms),
                           [&] { return !full(); })) {
        return UnavailableError("inproc: write on '" + topic.topic_name +
                                "' blocked past max_blocking_ms on a full reader history");
      }
      it = writers_.find(writer);
      if (it == writers_.end()) return FailedPreconditionError("inproc: writer was removed");
    }
    SampleInfo info{IdOf(writer), UnixNanos(), SteadyNanos()};
    info.key = sample.key;
    if (topic.key_strings > 0) it->second.instances.insert(sample.key);
    if (qos.transient_local) {
      Append(it->second.history, Item{bytes, info},
             qos.keep_all ? 0 : static_cast<size_t>(qos.writer_depth));
    }
    for (auto& [reader_id, reader] : readers_) {
      if (!Matches(reader.topic, topic)) continue;
      Append(reader.queue, Item{bytes, info}, qos.keep_all ? 0 : Capacity(reader.topic));
      if (reader.listener.on_data_available) notify.push_back(reader.listener.on_data_available);
    }
  }
  for (auto& fn : notify) fn();
  return Status::Ok();
}

Status InProcessBus::Unregister(uint64_t writer, const OutgoingSample& sample) {
  std::vector<std::function<void()>> notify;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    auto it = writers_.find(writer);
    if (it == writers_.end()) return FailedPreconditionError("inproc: writer was removed");
    if (it->second.instances.erase(sample.key) == 0) {
      return FailedPreconditionError("inproc: unregister of an instance never written");
    }
    auto& history = it->second.history;
    for (auto h = history.begin(); h != history.end();) {
      h = h->info.key == sample.key ? history.erase(h) : h + 1;
    }
    // Unregistering auto-disposes, as with the DDS default writer QoS.
    DeliverGone(it->second.topic, writer, sample.key, InstanceState::kDisposed, notify);
  }
  for (auto& fn : notify) fn();
  return Status::Ok();
}

uint64_t InProcessBus::AddReader(const TopicSpec& topic, RawReaderListener listener) {
  std::vector<std::function<void()>> notify;
  uint64_t id;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    id = next_id_++;
    ReaderEntry& reader = readers_.emplace(id, ReaderEntry{topic, listener, {}}).first->second;
    const bool replay = SettingsFor(topic.qos).transient_local;
    bool any_data = false;
    for (auto& [writer_id, writer] : writers_) {
      if (!Matches(writer.topic, topic)) continue;
      if (listener.on_writer_alive) {
        notify.push_back([fn = listener.on_writer_alive, wid = writer_id] { fn(IdOf(wid)); });
      }
      if (writer.listener.on_matched) {
        const size_t matched = MatchedReadersLocked(writer.topic);
        notify.push_back([fn = writer.listener.on_matched, matched] { fn(matched); });
      }
      if (replay) {
        for (const Item& item : writer.history) {
          Append(reader.queue, item, Capacity(topic));
          any_data = true;
        }
      }
    }
    if (any_data && listener.on_data_available) notify.push_back(listener.on_data_available);
  }
  for (auto& fn : notify) fn();
  return id;
}

void InProcessBus::RemoveReader(uint64_t reader) {
  std::vector<std::function<void()>> notify;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    auto it = readers_.find(reader);
    if (it == readers_.end()) return;
    const TopicSpec topic = it->second.topic;
    readers_.erase(it);
    for (auto& [writer_id, writer] : writers_) {
      if (!Matches(writer.topic, topic) || !writer.listener.on_matched) continue;
      const size_t matched = MatchedReadersLocked(writer.topic);
      notify.push_back([fn = writer.listener.on_matched, matched] { fn(matched); });
    }
  }
  space_.notify_all();
  for (auto& fn : notify) fn();
}

size_t InProcessBus::Take(uint64_t reader, size_t max_samples, const RawReader::SampleFn& fn) {
  std::vector<Item> taken;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    auto it = readers_.find(reader);
    if (it == readers_.end()) return 0;
    auto& queue = it->second.queue;
    while (!queue.empty() && taken.size() < max_samples) {
      taken.push_back(std::move(queue.front()));
      queue.pop_front();
    }
  }
  if (!taken.empty()) space_.notify_all();
  for (const Item& item : taken) {
    if (item.bytes) {
      fn(*item.bytes, item.info);
    } else {
      fn({}, item.info);  // an instance went away
    }
  }
  return taken.size();
}

size_t InProcessBus::MatchedReaders(uint64_t writer) const {
  std::lock_guard<std::mutex> lock(mutex_);
  auto it = writers_.find(writer);
  return it == writers_.end() ? 0 : MatchedReadersLocked(it->second.topic);
}

size_t InProcessBus::MatchedWriters(uint64_t reader) const {
  std::lock_guard<std::mutex> lock(mutex_);
  auto it = readers_.find(reader);
  return it == readers_.end() ? 0 : MatchedWritersLocked(it->second.topic);
}

bool InProcessBus::WaitUntilTaken(uint64_t writer, std::chrono::milliseconds timeout) {
  std::unique_lock<std::mutex> lock(mutex_);
  auto it = writers_.find(writer);
  if (it == writers_.end()) return true;
  const TopicSpec topic = it->second.topic;
  return space_.wait_for(lock, timeout, [&] {
    for (const auto& [id, reader] : readers_) {
      if (Matches(reader.topic, topic) && !reader.queue.empty()) return false;
    }
    return true;
  });
}

namespace {

class InProcessWriter final : public RawWriter {
 public:
  InProcessWriter(std::shared_ptr<InProcessBus> bus, const TopicSpec& topic,
                  RawWriterListener listener)
      : bus_(std::move(bus)), id_(bus_->AddWriter(topic, std::move(listener))) {}
  ~InProcessWriter() override { bus_->RemoveWriter(id_); }

  Status Write(const OutgoingSample& sample) override { return bus_->Write(id_, sample); }
  Status Unregister(const OutgoingSample& sample) override { return bus_->Unregister(id_, sample); }
  Status WaitForAcknowledgments(std::chrono::milliseconds timeout) override {
    if (!bus_->WaitUntilTaken(id_, timeout)) {
      return DeadlineExceededError("inproc: readers did not take every sample within " +
                                   std::to_string(timeout.count()) + " ms");
    }
    return Status::Ok();
  }
  size_t MatchedReaders() const override { return bus_->MatchedReaders(id_); }
  WriterId id() const override { return InProcessBus::IdOf(id_); }

 private:
  std::shared_ptr<InProcessBus> bus_;
  uint64_t id_;
};

class InProcessReader final : public RawReader {
 public:
  InProcessReader(std::shared_ptr<InProcessBus> bus, const TopicSpec& topic,
                  RawReaderListener listener)
      : bus_(std::move(bus)), id_(bus_->AddReader(topic, std::move(listener))) {}
  ~InProcessReader() override { bus_->RemoveReader(id_); }
  size_t Take(size_t max_samples, const SampleFn& fn) override {
    return bus_->Take(id_, max_samples, fn);
  }
  size_t MatchedWriters() const override { return bus_->MatchedWriters(id_); }
  ReaderLossCounts loss() const override { return {}; }

 private:
  std::shared_ptr<InProcessBus> bus_;
  uint64_t id_;
};

class InProcessBackend final : public Backend {
 public:
  explicit InProcessBackend(std::shared_ptr<InProcessBus> bus) : bus_(std::move(bus)) {}
  Vendor vendor() const override { return Vendor::kInProcess; }
  Result<std::unique_ptr<RawWriter>> CreateWriter(const TopicSpec& topic,
                                                  RawWriterListener listener) override {
    return std::unique_ptr<RawWriter>(new InProcessWriter(bus_, topic, std::move(listener)));
  }
  Result<std::unique_ptr<RawReader>> CreateReader(const TopicSpec& topic,
                                                  RawReaderListener listener) override {
    return std::unique_ptr<RawReader>(new InProcessReader(bus_, topic, std::move(listener)));
  }

 private:
  std::shared_ptr<InProcessBus> bus_;
};

}  // namespace

Result<std::unique_ptr<Backend>> CreateInProcessBackend(const ParticipantOptions& options) {
  return std::unique_ptr<Backend>(new InProcessBackend(options.bus));
}

}  // namespace hilumi::transport
