// Typed publish/subscribe over one DDS participant of either vendor.
//
//   auto participant = Participant::Create({.vendor = Vendor::kCycloneDds, .domain_id = 7});
//   auto pub = (*participant)->CreatePublisher<msg::Observation>(topics::kObservation);
//   auto sub = (*participant)->CreateSubscriber<msg::Observation>(topics::kObservation,
//       {.on_sample = [](const msg::Observation& o, const SampleInfo&) { ... }});
//
// Samples are serialised once to XCDR1 with fastcdr (cdr.h) and handed to the
// vendor backend as bytes; what arrives is decoded the same way. A sample that
// does not decode is reported through on_invalid (with the reason) and never
// reaches on_sample.
//
// Ownership: the Participant must outlive its Publishers and Subscribers.
// Threading: Create*/Publish may be called from any thread. Subscriber
// callbacks run on a middleware thread, never concurrently for one
// subscriber; keep them short (hand work to your own thread).
#ifndef HILUMI_TRANSPORT_PARTICIPANT_H_
#define HILUMI_TRANSPORT_PARTICIPANT_H_

#include <functional>
#include <memory>
#include <mutex>
#include <string>

#include "hilumi/base/status.h"
#include "hilumi/msg/message_traits.h"
#include "hilumi/transport/backend.h"
#include "hilumi/transport/cdr.h"
#include "hilumi/transport/qos.h"

namespace hilumi::transport {

// A topic: its name and the QoS profile every endpoint of it uses.
struct TopicDef {
  const char* name;
  QosProfile qos;
};

template <typename T>
class Publisher {
 public:
  explicit Publisher(std::unique_ptr<RawWriter> writer) : writer_(std::move(writer)) {}
  Publisher(const Publisher&) = delete;
  Publisher& operator=(const Publisher&) = delete;

  [[nodiscard]] Status Publish(const T& message) {
    const std::vector<uint8_t> bytes = SerializeCdr(message);
    return writer_->Write(bytes);
  }
  [[nodiscard]] Status WaitForAcknowledgments(std::chrono::milliseconds timeout) {
    return writer_->WaitForAcknowledgments(timeout);
  }
  size_t MatchedReaders() const { return writer_->MatchedReaders(); }
  WriterId id() const { return writer_->id(); }

 private:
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
  ~Subscriber() {
    // Destroy the reader first: no callback may run into a dead state_.
    reader_.reset();
  }

  size_t MatchedWriters() const { return reader_->MatchedWriters(); }

  // Number of samples that failed to decode so far.
  uint64_t invalid_samples() const {
    std::lock_guard<std::mutex> lock(state_->mutex);
    return state_->invalid;
  }

  static Result<std::unique_ptr<Subscriber>> Create(Backend& backend, const TopicSpec& spec,
                                                    SubscriberCallbacks<T> callbacks) {
    auto state = std::make_shared<State>();
    state->callbacks = std::move(callbacks);
    RawReaderCallbacks raw;
    raw.on_data = [state](std::span<const uint8_t> bytes, const SampleInfo& info) {
      std::lock_guard<std::mutex> lock(state->mutex);
      T message;
      Status status = DeserializeCdr(bytes, &message);
      if (!status.ok()) {
        ++state->invalid;
        if (state->callbacks.on_invalid) state->callbacks.on_invalid(status, info);
        return;
      }
      if (state->callbacks.on_sample) state->callbacks.on_sample(message, info);
    };
    raw.on_writer_alive = [state](const WriterId& id) {
      std::lock_guard<std::mutex> lock(state->mutex);
      if (state->callbacks.on_writer_alive) state->callbacks.on_writer_alive(id);
    };
    raw.on_writer_lost = [state](const WriterId& id) {
      std::lock_guard<std::mutex> lock(state->mutex);
      if (state->callbacks.on_writer_lost) state->callbacks.on_writer_lost(id);
    };
    HILUMI_ASSIGN_OR_RETURN(auto reader, backend.CreateReader(spec, std::move(raw)));
    return std::unique_ptr<Subscriber>(new Subscriber(std::move(reader), std::move(state)));
  }

 private:
  struct State {
    mutable std::mutex mutex;  // serialises callbacks of this subscriber
    SubscriberCallbacks<T> callbacks;
    uint64_t invalid = 0;
  };

  Subscriber(std::unique_ptr<RawReader> reader, std::shared_ptr<State> state)
      : state_(std::move(state)), reader_(std::move(reader)) {}

  std::shared_ptr<State> state_;
  std::unique_ptr<RawReader> reader_;
};

class Participant {
 public:
  static Result<std::unique_ptr<Participant>> Create(const ParticipantOptions& options);

  Participant(const Participant&) = delete;
  Participant& operator=(const Participant&) = delete;

  template <typename T>
  Result<std::unique_ptr<Publisher<T>>> CreatePublisher(const TopicDef& topic) {
    HILUMI_ASSIGN_OR_RETURN(auto writer, backend_->CreateWriter(Spec<T>(topic)));
    return std::make_unique<Publisher<T>>(std::move(writer));
  }

  template <typename T>
  Result<std::unique_ptr<Subscriber<T>>> CreateSubscriber(const TopicDef& topic,
                                                          SubscriberCallbacks<T> callbacks) {
    return Subscriber<T>::Create(*backend_, Spec<T>(topic), std::move(callbacks));
  }

  Vendor vendor() const { return backend_->vendor(); }
  const ParticipantOptions& options() const { return options_; }
  Backend& backend() { return *backend_; }

 private:
  Participant(ParticipantOptions options, std::unique_ptr<Backend> backend)
      : options_(std::move(options)), backend_(std::move(backend)) {}

  template <typename T>
  static TopicSpec Spec(const TopicDef& topic) {
    return TopicSpec{topic.name, msg::MessageTraits<T>::kTypeName, topic.qos};
  }

  ParticipantOptions options_;
  std::unique_ptr<Backend> backend_;
};

}  // namespace hilumi::transport

#endif  // HILUMI_TRANSPORT_PARTICIPANT_H_
