#include <cstring>

#include "backends.h"
#include "hilumi/transport/inproc.h"
#include "hilumi/transport/request_reply.h"

namespace hilumi::transport {

InProcessBus::InProcessBus() : dispatcher_([this] { DispatchLoop(); }) {}

InProcessBus::~InProcessBus() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stopping_ = true;
  }
  cv_.notify_all();
  dispatcher_.join();
}

WriterId InProcessBus::IdOf(uint64_t writer) {
  WriterId id;
  std::memcpy(id.bytes.data(), &writer, sizeof(writer));
  return id;
}

bool InProcessBus::Matches(const TopicSpec& a, const TopicSpec& b) {
  return a.topic_name == b.topic_name && a.type_name == b.type_name;
}

void InProcessBus::Enqueue(std::function<void()> task) {
  queue_.push_back(std::move(task));
  cv_.notify_all();
}

void InProcessBus::DispatchLoop() {
  std::unique_lock<std::mutex> lock(mutex_);
  while (true) {
    cv_.wait(lock, [this] { return stopping_ || !queue_.empty(); });
    if (queue_.empty()) return;  // stopping and drained
    auto task = std::move(queue_.front());
    queue_.pop_front();
    busy_ = true;
    lock.unlock();
    task();
    lock.lock();
    busy_ = false;
    cv_.notify_all();
  }
}

void InProcessBus::Drain() {
  std::unique_lock<std::mutex> lock(mutex_);
  cv_.wait(lock, [this] { return queue_.empty() && !busy_; });
}

void InProcessBus::WithReader(uint64_t id, const std::function<void(ReaderEntry&)>& fn) {
  std::lock_guard<std::recursive_mutex> delivery(delivery_mutex_);
  std::shared_ptr<ReaderEntry> reader;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    auto it = readers_.find(id);
    if (it == readers_.end()) return;
    reader = it->second;
  }
  fn(*reader);
}

uint64_t InProcessBus::AddWriter(const TopicSpec& topic) {
  std::lock_guard<std::mutex> lock(mutex_);
  const uint64_t id = next_id_++;
  writers_.emplace(id, WriterEntry{topic, {}});
  for (auto& [reader_id, reader] : readers_) {
    if (!Matches(reader->topic, topic)) continue;
    Enqueue([this, rid = reader_id, id] {
      WithReader(rid, [id](ReaderEntry& r) {
        if (r.callbacks.on_writer_alive) r.callbacks.on_writer_alive(IdOf(id));
      });
    });
  }
  return id;
}

void InProcessBus::RemoveWriter(uint64_t writer) {
  std::lock_guard<std::mutex> lock(mutex_);
  auto it = writers_.find(writer);
  if (it == writers_.end()) return;
  for (auto& [reader_id, reader] : readers_) {
    if (!Matches(reader->topic, it->second.topic)) continue;
    Enqueue([this, rid = reader_id, writer] {
      WithReader(rid, [writer](ReaderEntry& r) {
        if (r.callbacks.on_writer_lost) r.callbacks.on_writer_lost(IdOf(writer));
      });
    });
  }
  writers_.erase(it);
}

void InProcessBus::Write(uint64_t writer, std::span<const uint8_t> sample) {
  std::lock_guard<std::mutex> lock(mutex_);
  auto it = writers_.find(writer);
  if (it == writers_.end()) return;
  auto bytes = std::make_shared<std::vector<uint8_t>>(sample.begin(), sample.end());
  const QosSettings qos = SettingsFor(it->second.topic.qos);
  if (qos.transient_local) {
    it->second.history.push_back(*bytes);
    while (!qos.keep_all && it->second.history.size() > static_cast<size_t>(qos.writer_depth)) {
      it->second.history.pop_front();
    }
  }
  const int64_t now = UnixNanos();
  for (auto& [reader_id, reader] : readers_) {
    if (!Matches(reader->topic, it->second.topic)) continue;
    Enqueue([this, rid = reader_id, writer, bytes, now] {
      WithReader(rid, [&](ReaderEntry& r) {
        if (r.callbacks.on_data) r.callbacks.on_data(*bytes, SampleInfo{IdOf(writer), now});
      });
    });
  }
}

uint64_t InProcessBus::AddReader(const TopicSpec& topic, RawReaderCallbacks callbacks) {
  std::lock_guard<std::mutex> lock(mutex_);
  const uint64_t id = next_id_++;
  readers_.emplace(id, std::make_shared<ReaderEntry>(ReaderEntry{topic, std::move(callbacks)}));
  const bool replay = SettingsFor(topic.qos).transient_local;
  for (auto& [writer_id, writer] : writers_) {
    if (!Matches(writer.topic, topic)) continue;
    auto history = std::make_shared<std::deque<std::vector<uint8_t>>>();
    if (replay) *history = writer.history;
    Enqueue([this, id, wid = writer_id, history] {
      WithReader(id, [&](ReaderEntry& r) {
        if (r.callbacks.on_writer_alive) r.callbacks.on_writer_alive(IdOf(wid));
        for (const auto& sample : *history) {
          if (r.callbacks.on_data) r.callbacks.on_data(sample, SampleInfo{IdOf(wid), 0});
        }
      });
    });
  }
  return id;
}

void InProcessBus::RemoveReader(uint64_t reader) {
  std::lock_guard<std::recursive_mutex> delivery(delivery_mutex_);
  std::lock_guard<std::mutex> lock(mutex_);
  readers_.erase(reader);
}

size_t InProcessBus::MatchedReaders(uint64_t writer) const {
  std::lock_guard<std::mutex> lock(mutex_);
  auto it = writers_.find(writer);
  if (it == writers_.end()) return 0;
  size_t n = 0;
  for (const auto& [id, reader] : readers_) n += Matches(reader->topic, it->second.topic);
  return n;
}

size_t InProcessBus::MatchedWriters(uint64_t reader) const {
  std::lock_guard<std::mutex> lock(mutex_);
  auto it = readers_.find(reader);
  if (it == readers_.end()) return 0;
  size_t n = 0;
  for (const auto& [id, writer] : writers_) n += Matches(writer.topic, it->second->topic);
  return n;
}

namespace {

class InProcessWriter final : public RawWriter {
 public:
  InProcessWriter(std::shared_ptr<InProcessBus> bus, const TopicSpec& topic)
      : bus_(std::move(bus)), id_(bus_->AddWriter(topic)) {}
  ~InProcessWriter() override { bus_->RemoveWriter(id_); }

  Status Write(std::span<const uint8_t> sample) override {
    bus_->Write(id_, sample);
    return Status::Ok();
  }
  Status WaitForAcknowledgments(std::chrono::milliseconds) override {
    bus_->Drain();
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
                  RawReaderCallbacks callbacks)
      : bus_(std::move(bus)), id_(bus_->AddReader(topic, std::move(callbacks))) {}
  ~InProcessReader() override { bus_->RemoveReader(id_); }
  size_t MatchedWriters() const override { return bus_->MatchedWriters(id_); }

 private:
  std::shared_ptr<InProcessBus> bus_;
  uint64_t id_;
};

class InProcessBackend final : public Backend {
 public:
  explicit InProcessBackend(std::shared_ptr<InProcessBus> bus) : bus_(std::move(bus)) {}
  Vendor vendor() const override { return Vendor::kInProcess; }
  Result<std::unique_ptr<RawWriter>> CreateWriter(const TopicSpec& topic) override {
    return std::unique_ptr<RawWriter>(new InProcessWriter(bus_, topic));
  }
  Result<std::unique_ptr<RawReader>> CreateReader(const TopicSpec& topic,
                                                  RawReaderCallbacks callbacks) override {
    return std::unique_ptr<RawReader>(new InProcessReader(bus_, topic, std::move(callbacks)));
  }

 private:
  std::shared_ptr<InProcessBus> bus_;
};

}  // namespace

Result<std::unique_ptr<Backend>> CreateInProcessBackend(const ParticipantOptions& options) {
  return std::unique_ptr<Backend>(new InProcessBackend(options.bus));
}

}  // namespace hilumi::transport
