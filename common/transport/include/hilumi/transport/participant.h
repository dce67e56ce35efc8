// Typed publish/subscribe over one DDS participant of either vendor.
//
//   auto participant = Participant::Create({.vendor = Vendor::kCycloneDds, .domain_id = 7});
//   auto pub = (*participant)->CreatePublisher<msg::Observation>(topics::kObservation);
//   auto sub = (*participant)->CreateSubscriber<msg::Observation>(topics::kObservation,
//       {.on_sample = [](const msg::Observation& o, const SampleInfo&) { ... }});
//
// Samples are serialised once to XCDR1 with fastcdr (cdr.h), directly into
// the buffer the middleware sends; what arrives is decoded the same way. A
// sample that does not decode is reported through on_invalid (with the
// reason) and never reaches on_sample.
//
// Ownership: publishers and subscribers keep their participant's DDS
// entities and executor alive, so they may outlive the Participant object.
// Threading: Create*/Publish may be called from any thread. Every subscriber
// callback runs on the participant's executor (executor.h), never on a DDS
// middleware thread and never inside Publish(); callbacks of one subscriber
// never overlap. With executor_threads = 1 (the default) no two callbacks of
// the participant overlap at all. Callbacks should be short: a slow one
// delays every endpoint of its participant (hand heavy work to your own
// thread). A subscriber may be destroyed from any thread, including from its
// own callback; after its destructor returns none of its callbacks runs.
#ifndef HILUMI_TRANSPORT_PARTICIPANT_H_
#define HILUMI_TRANSPORT_PARTICIPANT_H_

#include <functional>
#include <map>
#include <memory>
#include <set>
#include <string>
#include <vector>

#include "hilumi/base/status.h"
#include "hilumi/msg/message_traits.h"
#include "hilumi/transport/backend.h"
#include "hilumi/transport/cdr.h"
#include "hilumi/transport/core.h"
#include "hilumi/transport/qos.h"

namespace hilumi::transport {

// A topic: its name and the QoS profile every endpoint of it uses.
struct TopicDef {
  const char* name;
  QosProfile qos;
};

template <typename T>
TopicSpec SpecFor(const TopicDef& topic, std::vector<std::string> partitions = {}) {
  return TopicSpec{topic.name, msg::MessageTraits<T>::kTypeName, topic.qos, std::move(partitions),
                   msg::MessageTraits<T>::kKeyStrings};
}

// Keyed types (leading @key string fields): one instance per key value.
template <typename T>
inline constexpr bool kIsKeyed = msg::MessageTraits<T>::kKeyStrings > 0;

template <typename T>
class Publisher {
 public:
  Publisher(std::shared_ptr<ParticipantCore> participant, std::unique_ptr<RawWriter> writer)
      : participant_(std::move(participant)), writer_(std::move(writer)) {}
  ~Publisher() { writer_.reset(); }  // before the participant reference
  Publisher(const Publisher&) = delete;
  Publisher& operator=(const Publisher&) = delete;

  [[nodiscard]] Status Publish(const T& message) {
    if constexpr (kIsKeyed<T>) {
      // The key hash must be known before the middleware lays the sample
      // out; keyed topics are small presence samples, so serialise first.
      const std::vector<uint8_t> bytes = SerializeCdr(message);
      HILUMI_ASSIGN_OR_RETURN(KeyHash key, KeyHashOfCdr(bytes, msg::MessageTraits<T>::kKeyStrings));
      const std::span<const uint8_t> view(bytes);  // the sample points at it
      OutgoingSample sample = OutgoingSample::FromBytes(view);
      sample.key = key;
      return writer_->Write(sample);
    } else {
      return writer_->Write(CdrSample(message));
    }
  }

  // Keyed types: stop publishing the instance of `message` (its key fields
  // count); readers are told it is gone (disposed).
  [[nodiscard]] Status Unregister(const T& message) requires kIsKeyed<T> {
    const std::vector<uint8_t> bytes = SerializeCdr(message);
    HILUMI_ASSIGN_OR_RETURN(KeyHash key, KeyHashOfCdr(bytes, msg::MessageTraits<T>::kKeyStrings));
    const std::span<const uint8_t> view(bytes);  // the sample points at it
    OutgoingSample sample = OutgoingSample::FromBytes(view);
    sample.key = key;
    return writer_->Unregister(sample);
  }
  [[nodiscard]] Status WaitForAcknowledgments(std::chrono::milliseconds timeout) {
    return writer_->WaitForAcknowledgments(timeout);
  }
  size_t MatchedReaders() const { return writer_->MatchedReaders(); }
  WriterId id() const { return writer_->id(); }

 private:
  std::shared_ptr<ParticipantCore> participant_;
  std::unique_ptr<RawWriter> writer_;
};

template <typename T>
struct SubscriberCallbacks {
  std::function<void(const T& message, const SampleInfo& info)> on_sample = nullptr;
  // A sample that failed to decode (foreign or buggy writer).
  std::function<void(const Status& reason, const SampleInfo& info)> on_invalid = nullptr;
  std::function<void(const WriterId& writer)> on_writer_alive = nullptr;
  std::function<void(const WriterId& writer)> on_writer_lost = nullptr;
  // Keyed types: an instance was disposed or lost its last writer; `last` is
  // the last sample of it that this subscriber received.
  std::function<void(const T& last, InstanceState state)> on_instance_gone = nullptr;
};

template <typename T>
class Subscriber {
 public:
  Subscriber(const Subscriber&) = delete;
  Subscriber& operator=(const Subscriber&) = delete;
  ~Subscriber() { core_->Close(); }

  size_t MatchedWriters() const { return core_->MatchedWriters(); }
  ReaderStats stats() const { return core_->stats(); }
  // Number of samples that failed to decode so far.
  uint64_t invalid_samples() const { return core_->stats().invalid; }

  static Result<std::unique_ptr<Subscriber>> Create(std::shared_ptr<ParticipantCore> participant,
                                                    const TopicSpec& spec,
                                                    SubscriberCallbacks<T> callbacks) {
    ParticipantCore& p = *participant;
    ReaderCore::Handlers handlers;
    // Keyed types: the last sample of each live instance and the writers that
    // wrote it, for on_instance_gone. An instance is gone when DDS says so
    // (dispose, unregister) or when the last of its writers is lost; both
    // vendors report writer loss, not both report the instance states that
    // follow from it. Only this reader's handlers touch the table, and they
    // never overlap. Bounded like the reader history (4096 instances).
    auto instances = std::make_shared<InstanceTable>();
    handlers.on_sample = [cb = callbacks, instances](std::span<const uint8_t> bytes,
                                                     const SampleInfo& info) {
      T message;
      Status status = DeserializeCdr(bytes, &message);
      if (!status.ok()) {
        if (cb.on_invalid) cb.on_invalid(status, info);
        return false;
      }
      if constexpr (kIsKeyed<T>) {
        if (cb.on_instance_gone) instances->Seen(info.key, info.writer, message);
      }
      if (cb.on_sample) cb.on_sample(message, info);
      return true;
    };
    if constexpr (kIsKeyed<T>) {
      handlers.on_instance_gone = [cb = callbacks, instances](const SampleInfo& info) {
        T last;
        if (instances->Gone(info.key, &last) && cb.on_instance_gone) {
          cb.on_instance_gone(last, info.state);
        }
      };
      handlers.on_writer_lost = [cb = callbacks, instances](const WriterId& writer) {
        if (cb.on_writer_lost) cb.on_writer_lost(writer);
        for (const T& last : instances->WriterLost(writer)) {
          if (cb.on_instance_gone) cb.on_instance_gone(last, InstanceState::kNoWriters);
        }
      };
    } else {
      handlers.on_writer_lost = callbacks.on_writer_lost;
    }
    handlers.on_writer_alive = callbacks.on_writer_alive;
    HILUMI_ASSIGN_OR_RETURN(auto core, ReaderCore::Create(p, spec, std::move(handlers)));
    return std::unique_ptr<Subscriber>(new Subscriber(std::move(participant), std::move(core)));
  }

 private:
  // Live instances of a keyed topic, with their last sample and writers.
  class InstanceTable {
   public:
    static constexpr size_t kMaxInstances = 4096;
    void Seen(const KeyHash& key, const WriterId& writer, const T& sample) {
      auto it = instances_.find(key);
      if (it == instances_.end()) {
        if (instances_.size() >= kMaxInstances) return;
        it = instances_.emplace(key, Instance{}).first;
      }
      it->second.last = sample;
      it->second.writers.insert(writer.bytes);
      by_writer_[writer.bytes].insert(key);
    }
    // True (and the last sample) if `key` was live here; it is not any more.
    bool Gone(const KeyHash& key, T* last) {
      auto it = instances_.find(key);
      if (it == instances_.end()) return false;
      *last = std::move(it->second.last);
      for (const auto& w : it->second.writers) by_writer_[w].erase(key);
      instances_.erase(it);
      return true;
    }
    // The last samples of the instances that no live writer has any more.
    std::vector<T> WriterLost(const WriterId& writer) {
      std::vector<T> gone;
      auto keys = by_writer_.find(writer.bytes);
      if (keys == by_writer_.end()) return gone;
      for (const KeyHash& key : keys->second) {
        auto it = instances_.find(key);
        if (it == instances_.end()) continue;
        it->second.writers.erase(writer.bytes);
        if (it->second.writers.empty()) {
          gone.push_back(std::move(it->second.last));
          instances_.erase(it);
        }
      }
      by_writer_.erase(keys);
      return gone;
    }

   private:
    struct Instance {
      T last;
      std::set<std::array<uint8_t, 16>> writers;
    };
    std::map<KeyHash, Instance> instances_;
    std::map<std::array<uint8_t, 16>, std::set<KeyHash>> by_writer_;
  };

  Subscriber(std::shared_ptr<ParticipantCore> participant, std::shared_ptr<ReaderCore> core)
      : participant_(std::move(participant)), core_(std::move(core)) {}
  std::shared_ptr<ParticipantCore> participant_;  // declared first: released last
  std::shared_ptr<ReaderCore> core_;
};

class Participant {
 public:
  static Result<std::unique_ptr<Participant>> Create(const ParticipantOptions& options);

  Participant(const Participant&) = delete;
  Participant& operator=(const Participant&) = delete;

  template <typename T>
  Result<std::unique_ptr<Publisher<T>>> CreatePublisher(const TopicDef& topic) {
    return CreatePublisher<T>(SpecFor<T>(topic));
  }
  template <typename T>
  Result<std::unique_ptr<Publisher<T>>> CreatePublisher(const TopicSpec& spec) {
    HILUMI_ASSIGN_OR_RETURN(auto writer, core_->backend().CreateWriter(spec, {}));
    return std::make_unique<Publisher<T>>(core_, std::move(writer));
  }

  template <typename T>
  Result<std::unique_ptr<Subscriber<T>>> CreateSubscriber(const TopicDef& topic,
                                                          SubscriberCallbacks<T> callbacks) {
    return Subscriber<T>::Create(core_, SpecFor<T>(topic), std::move(callbacks));
  }
  template <typename T>
  Result<std::unique_ptr<Subscriber<T>>> CreateSubscriber(const TopicSpec& spec,
                                                          SubscriberCallbacks<T> callbacks) {
    return Subscriber<T>::Create(core_, spec, std::move(callbacks));
  }

  Vendor vendor() const { return core_->backend().vendor(); }
  const ParticipantOptions& options() const { return core_->options(); }
  Backend& backend() { return core_->backend(); }
  Executor& executor() { return core_->executor(); }
  uint64_t incarnation() const { return core_->incarnation(); }
  const std::shared_ptr<ParticipantCore>& core() const { return core_; }

 private:
  explicit Participant(std::shared_ptr<ParticipantCore> core) : core_(std::move(core)) {}
  std::shared_ptr<ParticipantCore> core_;
};

}  // namespace hilumi::transport

#endif  // HILUMI_TRANSPORT_PARTICIPANT_H_
