#include "hilumi/transport/core.h"

#include <random>

namespace hilumi::transport {

Result<std::shared_ptr<ParticipantCore>> ParticipantCore::Create(
    const ParticipantOptions& options) {
  if (options.executor_threads < 1 || options.executor_threads > 64) {
    return InvalidArgumentError("participant executor_threads is " +
                                std::to_string(options.executor_threads) + ", expected 1..64");
  }
  std::random_device entropy;
  uint64_t incarnation = 0;
  while (incarnation == 0) {
    incarnation = (static_cast<uint64_t>(entropy()) << 32) ^ entropy();
  }
  std::shared_ptr<ParticipantCore> core(new ParticipantCore(options, incarnation));
  HILUMI_ASSIGN_OR_RETURN(core->backend_, CreateBackend(options));
  core->executor_ = std::make_unique<Executor>(options.executor_threads, "hl-" + options.name);
  return core;
}

ParticipantCore::~ParticipantCore() {
  {
    std::lock_guard<std::mutex> lock(services_mutex_);
    for (auto& [key, service] : services_) service->Close();  // no new work is posted
  }
  // Stop first, then destroy: a task still running (a sweep) may reach the
  // executor through this core until its thread is joined.
  if (executor_) executor_->Shutdown();  // joins; queued tasks are destroyed unrun
  executor_.reset();                     // (none if Create failed before making it)
  services_.clear();                     // nothing can call into them any more
  backend_.reset();
}

Result<std::shared_ptr<ReaderCore>> ReaderCore::Create(ParticipantCore& participant,
                                                       const TopicSpec& spec, Handlers handlers) {
  std::shared_ptr<ReaderCore> core(new ReaderCore(participant, spec, std::move(handlers)));
  // The listener runs on middleware threads and may outlive nothing: it only
  // touches the core through a weak reference and only posts work.
  std::weak_ptr<ReaderCore> weak = core;
  RawReaderListener listener;
  listener.on_data_available = [weak] {
    if (auto self = weak.lock()) self->Schedule();
  };
  listener.on_writer_alive = [weak](const WriterId& id) {
    if (auto self = weak.lock()) self->QueueEvent(id, true);
  };
  listener.on_writer_lost = [weak](const WriterId& id) {
    if (auto self = weak.lock()) self->QueueEvent(id, false);
  };
  HILUMI_ASSIGN_OR_RETURN(auto raw, participant.backend().CreateReader(spec, std::move(listener)));
  {
    std::lock_guard<std::mutex> lock(core->mutex_);
    core->raw_ = std::move(raw);
  }
  // Samples may have arrived (transient-local replay) before raw_ was set.
  core->Schedule();
  return core;
}

ReaderCore::~ReaderCore() { Close(); }

void ReaderCore::Schedule() {
  if (closed_.load() || scheduled_.exchange(true)) return;
  std::weak_ptr<ReaderCore> weak = weak_from_this();
  participant_->executor().Post([weak] {
    if (auto self = weak.lock()) self->Drain();
  });
}

void ReaderCore::QueueEvent(const WriterId& writer, bool alive) {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (events_.size() >= kMaxQueuedEvents) {
      events_.pop_front();
      events_dropped_.fetch_add(1);
    }
    events_.emplace_back(writer, alive);
  }
  Schedule();
}

void ReaderCore::Drain() {
  std::deque<std::pair<WriterId, bool>> events;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    // Cleared before taking: a sample arriving from now on posts a new drain.
    scheduled_.store(false);
    if (closed_.load() || raw_ == nullptr) return;
    if (running_) {  // another executor thread is draining: it goes round again
      rerun_ = true;
      return;
    }
    running_ = true;
    running_thread_ = std::this_thread::get_id();
    events.swap(events_);
  }
  for (const auto& [writer, alive] : events) {
    if (closed_.load()) break;
    const auto& fn = alive ? handlers_.on_writer_alive : handlers_.on_writer_lost;
    if (fn) fn(writer);
  }
  size_t taken = 0;
  if (!closed_.load()) {
    taken = raw_->Take(kBatch, [this](std::span<const uint8_t> sample, const SampleInfo& info) {
      if (closed_.load()) return;
      if (info.state != InstanceState::kAlive) {
        if (handlers_.on_instance_gone) handlers_.on_instance_gone(info);
        return;
      }
      if (handlers_.on_sample(sample, info)) {
        samples_.fetch_add(1);
        bytes_.fetch_add(sample.size());
      } else {
        invalid_.fetch_add(1);
      }
    });
  }
  std::unique_ptr<RawReader> retired;
  bool again;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    running_ = false;
    again = rerun_ || taken == kBatch;  // more may be waiting; let other readers run first
    rerun_ = false;
    retired = std::move(retired_);
  }
  idle_.notify_all();
  retired.reset();  // closed from inside a handler: delete the DDS reader now
  if (again) Schedule();
}

void ReaderCore::Close() {
  std::unique_ptr<RawReader> raw;
  {
    std::unique_lock<std::mutex> lock(mutex_);
    closed_.store(true);
    if (running_ && running_thread_ == std::this_thread::get_id()) {
      retired_ = std::move(raw_);  // we are inside our own handler: Drain deletes it
      return;
    }
    idle_.wait(lock, [this] { return !running_; });
    raw = std::move(raw_);
  }
  raw.reset();  // deletes the DDS reader; its listener holds only a weak reference
}

size_t ReaderCore::MatchedWriters() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return raw_ ? raw_->MatchedWriters() : 0;
}

ReaderStats ReaderCore::stats() const {
  ReaderStats s;
  s.samples = samples_.load();
  s.bytes = bytes_.load();
  s.invalid = invalid_.load();
  s.events_dropped = events_dropped_.load();
  std::lock_guard<std::mutex> lock(mutex_);
  if (raw_) {
    const ReaderLossCounts loss = raw_->loss();
    s.middleware_lost = loss.lost;
    s.middleware_rejected = loss.rejected;
  }
  return s;
}

}  // namespace hilumi::transport
