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
#include <memory>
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
  return TopicSpec{topic.name, msg::MessageTraits<T>::kTypeName, topic.qos, std::move(partitions)};
}

template <typename T>
class Publisher {
 public:
  Publisher(std::shared_ptr<ParticipantCore> participant, std::unique_ptr<RawWriter> writer)
      : participant_(std::move(participant)), writer_(std::move(writer)) {}
  ~Publisher() { writer_.reset(); }  // before the participant reference
  Publisher(const Publisher&) = delete;
  Publisher& operator=(const Publisher&) = delete;

  [[nodiscard]] Status Publish(const T& message) { return writer_->Write(CdrSample(message)); }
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
    handlers.on_sample = [cb = callbacks](std::span<const uint8_t> bytes, const SampleInfo& info) {
      T message;
      Status status = DeserializeCdr(bytes, &message);
      if (!status.ok()) {
        if (cb.on_invalid) cb.on_invalid(status, info);
        return false;
      }
      if (cb.on_sample) cb.on_sample(message, info);
      return true;
    };
    handlers.on_writer_alive = callbacks.on_writer_alive;
    handlers.on_writer_lost = callbacks.on_writer_lost;
    HILUMI_ASSIGN_OR_RETURN(auto core, ReaderCore::Create(p, spec, std::move(handlers)));
    return std::unique_ptr<Subscriber>(new Subscriber(std::move(participant), std::move(core)));
  }

 private:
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
