// Fast DDS 2.9 backend. Samples travel as opaque bytes through a
// TopicDataType that copies the caller's serialisation (encapsulation header
// included) into the RTPS payload and back, registered under the IDL type
// name, so Fast DDS never re-encodes what fastcdr produced.
#include <fastdds/rtps/transport/UDPv4TransportDescriptor.h>
#include <fastdds/rtps/transport/shared_mem/SharedMemTransportDescriptor.h>
#include <fastrtps/utils/IPLocator.h>

#include <algorithm>
#include <atomic>
#include <cstring>
#include <fastdds/dds/domain/DomainParticipant.hpp>
#include <fastdds/dds/domain/DomainParticipantFactory.hpp>
#include <fastdds/dds/publisher/DataWriter.hpp>
#include <fastdds/dds/publisher/Publisher.hpp>
#include <fastdds/dds/publisher/qos/DataWriterQos.hpp>
#include <fastdds/dds/subscriber/DataReader.hpp>
#include <fastdds/dds/subscriber/DataReaderListener.hpp>
#include <fastdds/dds/subscriber/SampleInfo.hpp>
#include <fastdds/dds/subscriber/Subscriber.hpp>
#include <fastdds/dds/subscriber/qos/DataReaderQos.hpp>
#include <fastdds/dds/topic/Topic.hpp>
#include <fastdds/dds/topic/TopicDataType.hpp>
#include <fastdds/dds/topic/TypeSupport.hpp>
#include <map>
#include <mutex>
#include <set>

#include "backends.h"

namespace hilumi::transport {
namespace {

namespace dds = eprosima::fastdds::dds;
namespace rtps = eprosima::fastrtps::rtps;
using eprosima::fastrtps::types::ReturnCode_t;

struct RawSample {
  std::vector<uint8_t> bytes;
};

// A TopicDataType whose "sample" is already-serialised CDR bytes.
class RawType final : public dds::TopicDataType {
 public:
  explicit RawType(const std::string& type_name) {
    setName(type_name.c_str());
    // Initial payload allocation; payloads grow as needed (DYNAMIC_RESERVE).
    m_typeSize = 1024;
    m_isGetKeyDefined = false;
  }

  bool serialize(void* data, rtps::SerializedPayload_t* payload) override {
    const auto* sample = static_cast<const RawSample*>(data);
    if (sample->bytes.size() > payload->max_size) return false;
    std::memcpy(payload->data, sample->bytes.data(), sample->bytes.size());
    payload->length = static_cast<uint32_t>(sample->bytes.size());
    payload->encapsulation = sample->bytes.size() >= 2 && sample->bytes[1] == 0 ? CDR_BE : CDR_LE;
    return true;
  }

  bool deserialize(rtps::SerializedPayload_t* payload, void* data) override {
    auto* sample = static_cast<RawSample*>(data);
    sample->bytes.assign(payload->data, payload->data + payload->length);
    return true;
  }

  std::function<uint32_t()> getSerializedSizeProvider(void* data) override {
    const auto* sample = static_cast<const RawSample*>(data);
    return [sample] { return static_cast<uint32_t>(sample->bytes.size()); };
  }

  void* createData() override { return new RawSample(); }
  void deleteData(void* data) override { delete static_cast<RawSample*>(data); }

  bool getKey(void*, rtps::InstanceHandle_t*, bool) override { return false; }
};

WriterId ToWriterId(const rtps::InstanceHandle_t& handle) {
  WriterId id;
  std::memcpy(id.bytes.data(), handle.value, 16);
  return id;
}

void ApplyQos(const QosSettings& s, dds::ReliabilityQosPolicy& reliability,
              dds::DurabilityQosPolicy& durability, dds::HistoryQosPolicy& history,
              dds::LivelinessQosPolicy& liveliness, int32_t depth) {
  reliability.kind = s.reliable ? dds::RELIABLE_RELIABILITY_QOS : dds::BEST_EFFORT_RELIABILITY_QOS;
  reliability.max_blocking_time =
      eprosima::fastrtps::Duration_t(static_cast<int32_t>(s.max_blocking_ms / 1000),
                                     static_cast<uint32_t>((s.max_blocking_ms % 1000) * 1000000));
  durability.kind =
      s.transient_local ? dds::TRANSIENT_LOCAL_DURABILITY_QOS : dds::VOLATILE_DURABILITY_QOS;
  history.kind = s.keep_all ? dds::KEEP_ALL_HISTORY_QOS : dds::KEEP_LAST_HISTORY_QOS;
  history.depth = s.keep_all ? 1 : depth;
  if (s.liveliness_lease_ms > 0) {
    liveliness.kind = dds::AUTOMATIC_LIVELINESS_QOS;
    const double lease = static_cast<double>(s.liveliness_lease_ms) / 1000.0;
    liveliness.lease_duration = eprosima::fastrtps::Duration_t(lease);
    liveliness.announcement_period = eprosima::fastrtps::Duration_t(lease / 4.0);
  }
}

class FastDdsBackend;

class FastDdsWriter final : public RawWriter {
 public:
  FastDdsWriter(dds::Publisher* publisher, dds::DataWriter* writer)
      : publisher_(publisher), writer_(writer) {}
  ~FastDdsWriter() override { publisher_->delete_datawriter(writer_); }

  Status Write(std::span<const uint8_t> sample) override {
    RawSample raw{std::vector<uint8_t>(sample.begin(), sample.end())};
    if (!writer_->write(&raw)) {
      return UnavailableError("fastdds: write on '" + writer_->get_topic()->get_name() +
                              "' failed (history full past max_blocking_time, or sample of " +
                              std::to_string(sample.size()) + " bytes too large)");
    }
    return Status::Ok();
  }

  Status WaitForAcknowledgments(std::chrono::milliseconds timeout) override {
    const double seconds = static_cast<double>(timeout.count()) / 1000.0;
    if (writer_->wait_for_acknowledgments(eprosima::fastrtps::Duration_t(seconds)) !=
        ReturnCode_t::RETCODE_OK) {
      return DeadlineExceededError("fastdds: readers of '" + writer_->get_topic()->get_name() +
                                   "' did not acknowledge within " +
                                   std::to_string(timeout.count()) + " ms");
    }
    return Status::Ok();
  }

  size_t MatchedReaders() const override {
    // get_matched_subscriptions() is unsupported in Fast DDS 2.9; the status
    // works, and no listener of ours consumes its change counters.
    dds::PublicationMatchedStatus status;
    if (writer_->get_publication_matched_status(status) != ReturnCode_t::RETCODE_OK) return 0;
    return static_cast<size_t>(status.current_count);
  }

  WriterId id() const override { return ToWriterId(writer_->get_instance_handle()); }

 private:
  dds::Publisher* publisher_;
  dds::DataWriter* writer_;
};

class FastDdsReader final : public RawReader, public dds::DataReaderListener {
 public:
  explicit FastDdsReader(RawReaderCallbacks callbacks) : callbacks_(std::move(callbacks)) {}
  ~FastDdsReader() override {
    if (reader_ != nullptr) {
      reader_->set_listener(nullptr);
      subscriber_->delete_datareader(reader_);
    }
  }

  void Attach(dds::Subscriber* subscriber, dds::DataReader* reader) {
    subscriber_ = subscriber;
    reader_ = reader;
  }

  // Tracked from on_subscription_matched (get_matched_publications() is
  // unsupported in Fast DDS 2.9, and reading the status would reset the
  // change counters the listener relies on).
  size_t MatchedWriters() const override { return matched_.load(); }

  void on_data_available(dds::DataReader* reader) override {
    RawSample sample;
    dds::SampleInfo info;
    while (reader->take_next_sample(&sample, &info) == ReturnCode_t::RETCODE_OK) {
      if (!info.valid_data) continue;
      SampleInfo meta;
      meta.writer = ToWriterId(info.publication_handle);
      meta.source_timestamp_ns =
          static_cast<int64_t>(info.source_timestamp.seconds()) * 1000000000LL +
          info.source_timestamp.nanosec();
      if (callbacks_.on_data) callbacks_.on_data(sample.bytes, meta);
    }
  }

  void on_subscription_matched(dds::DataReader*,
                               const dds::SubscriptionMatchedStatus& status) override {
    matched_.store(static_cast<size_t>(std::max(0, status.current_count)));
    if (status.current_count_change > 0) {
      Alive(status.last_publication_handle);
    } else if (status.current_count_change < 0) {
      Lost(status.last_publication_handle);
    }
  }

  void on_liveliness_changed(dds::DataReader*,
                             const dds::LivelinessChangedStatus& status) override {
    if (status.alive_count_change > 0) Alive(status.last_publication_handle);
    if (status.not_alive_count_change > 0) Lost(status.last_publication_handle);
  }

 private:
  // Match and liveliness events both report the same writer; report each
  // transition once.
  void Alive(const rtps::InstanceHandle_t& handle) {
    const WriterId id = ToWriterId(handle);
    bool inserted;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      inserted = alive_.insert(id.bytes).second;
    }
    if (inserted && callbacks_.on_writer_alive) callbacks_.on_writer_alive(id);
  }
  void Lost(const rtps::InstanceHandle_t& handle) {
    const WriterId id = ToWriterId(handle);
    bool erased;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      erased = alive_.erase(id.bytes) > 0;
    }
    if (erased && callbacks_.on_writer_lost) callbacks_.on_writer_lost(id);
  }

  RawReaderCallbacks callbacks_;
  dds::Subscriber* subscriber_ = nullptr;
  dds::DataReader* reader_ = nullptr;
  std::atomic<size_t> matched_{0};
  std::mutex mutex_;
  std::set<std::array<uint8_t, 16>> alive_;
};

class FastDdsBackend final : public Backend {
 public:
  static Result<std::unique_ptr<Backend>> Create(const ParticipantOptions& options) {
    auto* factory = dds::DomainParticipantFactory::get_instance();
    dds::DomainParticipant* participant = nullptr;
    if (!options.vendor_config.empty()) {
      // A lab's own profile (discovery server, TCP/WAN, security) replaces ours.
      if (factory->load_XML_profiles_file(options.vendor_config) != ReturnCode_t::RETCODE_OK) {
        return InvalidArgumentError("fastdds: cannot load XML profiles from '" +
                                    options.vendor_config + "'");
      }
      participant = factory->create_participant_with_profile(options.domain_id, "hilumi");
      if (participant == nullptr) {
        return InvalidArgumentError("fastdds: '" + options.vendor_config +
                                    "' has no usable participant profile named 'hilumi'");
      }
    } else {
      participant = factory->create_participant(options.domain_id, ParticipantQos(options));
      if (participant == nullptr) {
        return UnavailableError("fastdds: cannot create a participant on domain " +
                                std::to_string(options.domain_id));
      }
    }
    std::unique_ptr<FastDdsBackend> backend(new FastDdsBackend(participant));
    backend->publisher_ = participant->create_publisher(dds::PUBLISHER_QOS_DEFAULT);
    backend->subscriber_ = participant->create_subscriber(dds::SUBSCRIBER_QOS_DEFAULT);
    if (backend->publisher_ == nullptr || backend->subscriber_ == nullptr) {
      return InternalError("fastdds: cannot create publisher/subscriber");
    }
    return std::unique_ptr<Backend>(std::move(backend));
  }

  ~FastDdsBackend() override {
    participant_->delete_contained_entities();
    dds::DomainParticipantFactory::get_instance()->delete_participant(participant_);
  }

  Vendor vendor() const override { return Vendor::kFastDds; }

  Result<std::unique_ptr<RawWriter>> CreateWriter(const TopicSpec& spec) override {
    HILUMI_ASSIGN_OR_RETURN(dds::Topic * topic, GetTopic(spec));
    const QosSettings s = SettingsFor(spec.qos);
    dds::DataWriterQos qos = dds::DATAWRITER_QOS_DEFAULT;
    ApplyQos(s, qos.reliability(), qos.durability(), qos.history(), qos.liveliness(),
             s.writer_depth);
    qos.endpoint().history_memory_policy = rtps::DYNAMIC_RESERVE_MEMORY_MODE;
    // Large samples (two camera images) are fragmented and sent from a
    // background thread so write() never blocks on the socket.
    qos.publish_mode().kind = dds::ASYNCHRONOUS_PUBLISH_MODE;
    dds::DataWriter* writer = publisher_->create_datawriter(topic, qos);
    if (writer == nullptr) {
      return InternalError("fastdds: cannot create a writer on '" + spec.topic_name + "'");
    }
    return std::unique_ptr<RawWriter>(new FastDdsWriter(publisher_, writer));
  }

  Result<std::unique_ptr<RawReader>> CreateReader(const TopicSpec& spec,
                                                  RawReaderCallbacks callbacks) override {
    HILUMI_ASSIGN_OR_RETURN(dds::Topic * topic, GetTopic(spec));
    const QosSettings s = SettingsFor(spec.qos);
    dds::DataReaderQos qos = dds::DATAREADER_QOS_DEFAULT;
    ApplyQos(s, qos.reliability(), qos.durability(), qos.history(), qos.liveliness(),
             s.reader_depth);
    // A reader accepts any offered lease; liveliness loss is reported per writer.
    qos.liveliness().lease_duration = eprosima::fastrtps::c_TimeInfinite;
    qos.endpoint().history_memory_policy = rtps::DYNAMIC_RESERVE_MEMORY_MODE;
    auto reader = std::make_unique<FastDdsReader>(std::move(callbacks));
    dds::DataReader* dr =
        subscriber_->create_datareader(topic, qos, reader.get(), dds::StatusMask::all());
    if (dr == nullptr) {
      return InternalError("fastdds: cannot create a reader on '" + spec.topic_name + "'");
    }
    reader->Attach(subscriber_, dr);
    return std::unique_ptr<RawReader>(std::move(reader));
  }

 private:
  explicit FastDdsBackend(dds::DomainParticipant* participant) : participant_(participant) {}

  static dds::DomainParticipantQos ParticipantQos(const ParticipantOptions& o) {
    dds::DomainParticipantQos qos = dds::PARTICIPANT_QOS_DEFAULT;
    qos.name(o.name);
    qos.transport().use_builtin_transports = false;
    auto udp = std::make_shared<eprosima::fastdds::rtps::UDPv4TransportDescriptor>();
    udp->interfaceWhiteList = o.interfaces;
    udp->maxInitialPeersRange = o.max_participants_per_host;
    qos.transport().user_transports.push_back(udp);
    if (o.shared_memory) {
      auto shm = std::make_shared<eprosima::fastdds::rtps::SharedMemTransportDescriptor>();
      shm->segment_size(8 * 1024 * 1024);
      qos.transport().user_transports.push_back(shm);
    }
    auto& builtin = qos.wire_protocol().builtin;
    // Unicast discovery: probe the well-known port of every participant index
    // on every peer, exactly as Cyclone's Peers list does.
    for (const std::string& peer : o.peers) {
      for (uint32_t index = 0; index < o.max_participants_per_host; ++index) {
        rtps::Locator_t locator;
        eprosima::fastrtps::rtps::IPLocator::setIPv4(locator, peer);
        locator.port = DiscoveryUnicastPort(o.domain_id, index);
        builtin.initialPeersList.push_back(locator);
      }
    }
    if (!o.multicast) {
      // A non-empty unicast metatraffic list switches the default multicast
      // discovery locator off; port 0 lets Fast DDS pick the well-known port.
      rtps::Locator_t any;
      eprosima::fastrtps::rtps::IPLocator::setIPv4(
          any, o.interfaces.size() == 1 ? o.interfaces[0] : "0.0.0.0");
      any.port = 0;
      builtin.metatrafficUnicastLocatorList.push_back(any);
    }
    // A peer that vanishes without saying so (kill -9, cable cut) is dropped
    // after 3 s; announcements every second keep live peers well inside it.
    builtin.discovery_config.leaseDuration = eprosima::fastrtps::Duration_t(3, 0);
    builtin.discovery_config.leaseDuration_announcementperiod =
        eprosima::fastrtps::Duration_t(1, 0);
    return qos;
  }

  Result<dds::Topic*> GetTopic(const TopicSpec& spec) {
    std::lock_guard<std::mutex> lock(mutex_);
    auto it = topics_.find(spec.topic_name);
    if (it != topics_.end()) {
      if (it->second->get_type_name() != spec.type_name) {
        return InvalidArgumentError("fastdds: topic '" + spec.topic_name + "' already has type " +
                                    it->second->get_type_name() + ", not " + spec.type_name);
      }
      return it->second;
    }
    if (participant_->find_type(spec.type_name).empty()) {
      dds::TypeSupport type(new RawType(spec.type_name));
      if (type.register_type(participant_) != ReturnCode_t::RETCODE_OK) {
        return InternalError("fastdds: cannot register type " + spec.type_name);
      }
    }
    dds::Topic* topic =
        participant_->create_topic(spec.topic_name, spec.type_name, dds::TOPIC_QOS_DEFAULT);
    if (topic == nullptr) {
      return InternalError("fastdds: cannot create topic '" + spec.topic_name + "'");
    }
    topics_.emplace(spec.topic_name, topic);
    return topic;
  }

  dds::DomainParticipant* participant_;
  dds::Publisher* publisher_ = nullptr;
  dds::Subscriber* subscriber_ = nullptr;
  std::mutex mutex_;
  std::map<std::string, dds::Topic*> topics_;
};

}  // namespace

Result<std::unique_ptr<Backend>> CreateFastDdsBackend(const ParticipantOptions& options) {
  return FastDdsBackend::Create(options);
}

}  // namespace hilumi::transport
