// Fast DDS 2.9 backend. Samples travel as opaque bytes through a
// TopicDataType registered under the IDL type name: on write, the typed
// layer serialises straight into the RTPS payload Fast DDS allocated; on
// read, the payload is copied once into a reusable buffer and handed out.
// Fast DDS never re-encodes what fastcdr produced.
#include <fastdds/rtps/transport/UDPv4TransportDescriptor.h>
#include <fastdds/rtps/transport/shared_mem/SharedMemTransportDescriptor.h>
#include <fastrtps/utils/IPLocator.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstring>
#include <fastdds/dds/domain/DomainParticipant.hpp>
#include <fastdds/dds/domain/DomainParticipantFactory.hpp>
#include <fastdds/dds/publisher/DataWriter.hpp>
#include <fastdds/dds/publisher/DataWriterListener.hpp>
#include <fastdds/dds/publisher/Publisher.hpp>
#include <fastdds/dds/publisher/qos/DataWriterQos.hpp>
#include <fastdds/dds/publisher/qos/PublisherQos.hpp>
#include <fastdds/dds/subscriber/DataReader.hpp>
#include <fastdds/dds/subscriber/DataReaderListener.hpp>
#include <fastdds/dds/subscriber/SampleInfo.hpp>
#include <fastdds/dds/subscriber/Subscriber.hpp>
#include <fastdds/dds/subscriber/qos/DataReaderQos.hpp>
#include <fastdds/dds/subscriber/qos/SubscriberQos.hpp>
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

// Fast DDS hands the type both what the application writes and what a reader
// deserialises (to compute a key), as void*: a tag says which it is.
enum class SampleTag : uint32_t { kWrite = 0x57524954, kRead = 0x52454144 };

// What DataWriter::write() gets: the sample to lay out.
struct WriteSample {
  SampleTag tag = SampleTag::kWrite;
  const OutgoingSample* sample;
};

// What a reader's take() deserialises into: the payload bytes, buffer reused.
struct RawSample {
  SampleTag tag = SampleTag::kRead;
  std::vector<uint8_t> bytes;
};

// A TopicDataType whose written "sample" is a WriteSample and whose read
// sample is a RawSample.
class RawType final : public dds::TopicDataType {
 public:
  RawType(const std::string& type_name, int key_strings) : key_strings_(key_strings) {
    setName(type_name.c_str());
    m_typeSize = 1024;  // initial payload guess; DYNAMIC memory grows per sample
    m_isGetKeyDefined = key_strings > 0;
    auto_fill_type_object(false);
    auto_fill_type_information(false);
  }

  bool serialize(void* data, rtps::SerializedPayload_t* payload) override {
    const OutgoingSample* sample = static_cast<const WriteSample*>(data)->sample;
    if (sample->max_size > payload->max_size) return false;
    const size_t written = sample->write(sample->context, payload->data, payload->max_size);
    if (written < 4 || written > payload->max_size) return false;
    payload->length = static_cast<uint32_t>(written);
    payload->encapsulation = payload->data[1] == 0 ? CDR_BE : CDR_LE;
    return true;
  }

  bool deserialize(rtps::SerializedPayload_t* payload, void* data) override {
    auto* sample = static_cast<RawSample*>(data);
    sample->bytes.assign(payload->data, payload->data + payload->length);
    return true;
  }

  std::function<uint32_t()> getSerializedSizeProvider(void* data) override {
    const OutgoingSample* sample = static_cast<const WriteSample*>(data)->sample;
    return [sample] { return static_cast<uint32_t>(sample->max_size); };
  }

  void* createData() override { return new RawSample(); }
  void deleteData(void* data) override { delete static_cast<RawSample*>(data); }

  bool getKey(void* data, rtps::InstanceHandle_t* handle, bool) override {
    if (key_strings_ == 0) return false;
    KeyHash key;
    if (*static_cast<const SampleTag*>(data) == SampleTag::kWrite) {
      key = static_cast<const WriteSample*>(data)->sample->key;
    } else {
      auto computed = KeyHashOfCdr(static_cast<const RawSample*>(data)->bytes, key_strings_);
      if (!computed.ok()) return false;
      key = *computed;
    }
    std::memcpy(handle->value, key.data(), 16);
    return true;
  }

 private:
  int key_strings_;
};

WriterId ToWriterId(const rtps::InstanceHandle_t& handle) {
  WriterId id;
  std::memcpy(id.bytes.data(), handle.value, 16);
  return id;
}

eprosima::fastrtps::Duration_t Millis(int64_t ms) {
  return eprosima::fastrtps::Duration_t(static_cast<int32_t>(ms / 1000),
                                        static_cast<uint32_t>((ms % 1000) * 1000000));
}

// Instances a keyed reader or writer may hold (stations of a load-test
// process, servers of a pool); Fast DDS's default is 10.
constexpr int32_t kMaxInstances = 4096;

template <typename Qos>
void ApplyCommonQos(const QosSettings& s, int32_t depth, bool keyed, Qos& qos) {
  qos.reliability().kind =
      s.reliable ? dds::RELIABLE_RELIABILITY_QOS : dds::BEST_EFFORT_RELIABILITY_QOS;
  qos.reliability().max_blocking_time = Millis(s.max_blocking_ms);
  qos.durability().kind =
      s.transient_local ? dds::TRANSIENT_LOCAL_DURABILITY_QOS : dds::VOLATILE_DURABILITY_QOS;
  qos.history().kind = s.keep_all ? dds::KEEP_ALL_HISTORY_QOS : dds::KEEP_LAST_HISTORY_QOS;
  qos.history().depth = s.keep_all ? 1 : depth;
  if (s.keep_all && s.max_samples > 0) {
    qos.resource_limits().max_samples = s.max_samples;
    qos.resource_limits().max_instances = 1;
    qos.resource_limits().max_samples_per_instance = s.max_samples;
    qos.resource_limits().allocated_samples = std::min(s.max_samples, 16);
  } else if (keyed) {
    qos.resource_limits().max_instances = kMaxInstances;
    qos.resource_limits().max_samples_per_instance = depth;
    qos.resource_limits().max_samples = kMaxInstances * depth;
    qos.resource_limits().allocated_samples = std::min(64, kMaxInstances * depth);
  }
  // Keyed topics receive key-only changes (an unregister has no payload);
  // Fast DDS 2.9 cannot store an empty payload in DYNAMIC_* memory ("Problem
  // copying CacheChange, received data is: 0 bytes"), drops the change and
  // never acknowledges it, so the writer resends it forever. Presence
  // samples are small: preallocate them.
  qos.endpoint().history_memory_policy =
      keyed ? rtps::PREALLOCATED_WITH_REALLOC_MEMORY_MODE : rtps::DYNAMIC_REUSABLE_MEMORY_MODE;
}

dds::PartitionQosPolicy Partitions(const std::vector<std::string>& names) {
  dds::PartitionQosPolicy policy;
  for (const std::string& name : names) policy.push_back(name.c_str());
  return policy;
}

// Fast DDS numbers participants with a process-wide counter that never goes
// down, and derives each one's discovery port from that number: after 32
// participants in one process (tests, load tests) the ports lie beyond what
// unicast peers probe, and discovery fails. So hilumi picks the number itself:
// the lowest one free in this process for the domain. (If another process
// holds that port, Fast DDS moves on to the next free one by itself.) The
// number is also part of the participant's GUID, so a number given back is
// not handed out again for a while: peers still remember the GUID of the
// participant that had it (Cyclone ignores a GUID it saw deleted for 10 s).
class ParticipantIds {
 public:
  static constexpr std::chrono::seconds kCooldown{30};

  static int32_t Acquire(uint32_t domain) {
    std::lock_guard<std::mutex> lock(mutex());
    Domain& d = domains()[domain];
    const auto now = std::chrono::steady_clock::now();
    int32_t id = 0;
    while (d.used.count(id) > 0 || (d.released.count(id) > 0 && now - d.released[id] < kCooldown)) {
      ++id;
    }
    d.used.insert(id);
    d.released.erase(id);
    return id;
  }
  static void Release(uint32_t domain, int32_t id) {
    std::lock_guard<std::mutex> lock(mutex());
    Domain& d = domains()[domain];
    d.used.erase(id);
    d.released[id] = std::chrono::steady_clock::now();
  }

 private:
  struct Domain {
    std::set<int32_t> used;
    std::map<int32_t, std::chrono::steady_clock::time_point> released;
  };
  // Never destroyed, like Cyclone's DomainRegistry: a participant released
  // on an executor thread while main() returns must not find them gone.
  static std::mutex& mutex() {
    static std::mutex* m = new std::mutex;
    return *m;
  }
  static std::map<uint32_t, Domain>& domains() {
    static auto* d = new std::map<uint32_t, Domain>;
    return *d;
  }
};

// The DDS participant and the publishers/subscribers/topics under it, shared
// by every writer and reader so that it outlives them all.
class FastDdsDomain {
 public:
  FastDdsDomain(dds::DomainParticipant* participant, uint32_t domain_id, int32_t participant_id)
      : participant_(participant), domain_id_(domain_id), participant_id_(participant_id) {}
  ~FastDdsDomain() {
    participant_->delete_contained_entities();
    dds::DomainParticipantFactory::get_instance()->delete_participant(participant_);
    if (participant_id_ >= 0) ParticipantIds::Release(domain_id_, participant_id_);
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
      dds::TypeSupport type(new RawType(spec.type_name, spec.key_strings));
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

  // Partition is a publisher/subscriber policy in DDS: one of each per
  // distinct partition list, created with its first endpoint and deleted
  // with its last (a server sees a new reply partition per client process).
  Result<dds::Publisher*> AcquirePublisher(const std::vector<std::string>& partitions) {
    std::lock_guard<std::mutex> lock(mutex_);
    auto& entry = publishers_[partitions];
    if (entry.refs == 0) {
      dds::PublisherQos qos = dds::PUBLISHER_QOS_DEFAULT;
      qos.partition(Partitions(partitions));
      entry.entity = participant_->create_publisher(qos);
      if (entry.entity == nullptr) {
        publishers_.erase(partitions);
        return InternalError("fastdds: cannot create a publisher");
      }
    }
    ++entry.refs;
    return entry.entity;
  }
  void ReleasePublisher(const std::vector<std::string>& partitions) {
    std::lock_guard<std::mutex> lock(mutex_);
    auto it = publishers_.find(partitions);
    if (it == publishers_.end() || --it->second.refs > 0) return;
    participant_->delete_publisher(it->second.entity);
    publishers_.erase(it);
  }

  Result<dds::Subscriber*> AcquireSubscriber(const std::vector<std::string>& partitions) {
    std::lock_guard<std::mutex> lock(mutex_);
    auto& entry = subscribers_[partitions];
    if (entry.refs == 0) {
      dds::SubscriberQos qos = dds::SUBSCRIBER_QOS_DEFAULT;
      qos.partition(Partitions(partitions));
      entry.entity = participant_->create_subscriber(qos);
      if (entry.entity == nullptr) {
        subscribers_.erase(partitions);
        return InternalError("fastdds: cannot create a subscriber");
      }
    }
    ++entry.refs;
    return entry.entity;
  }
  void ReleaseSubscriber(const std::vector<std::string>& partitions) {
    std::lock_guard<std::mutex> lock(mutex_);
    auto it = subscribers_.find(partitions);
    if (it == subscribers_.end() || --it->second.refs > 0) return;
    participant_->delete_subscriber(it->second.entity);
    subscribers_.erase(it);
  }

 private:
  template <typename E>
  struct Counted {
    E* entity = nullptr;
    int refs = 0;
  };
  dds::DomainParticipant* participant_;
  uint32_t domain_id_;
  int32_t participant_id_;  // ours to release; -1 if Fast DDS chose it
  std::mutex mutex_;
  std::map<std::string, dds::Topic*> topics_;
  std::map<std::vector<std::string>, Counted<dds::Publisher>> publishers_;
  std::map<std::vector<std::string>, Counted<dds::Subscriber>> subscribers_;
};

class FastDdsWriter final : public RawWriter, public dds::DataWriterListener {
 public:
  FastDdsWriter(std::shared_ptr<FastDdsDomain> domain, std::vector<std::string> partitions,
                RawWriterListener listener)
      : domain_(std::move(domain)),
        partitions_(std::move(partitions)),
        listener_(std::move(listener)) {}
  ~FastDdsWriter() override {
    if (writer_ != nullptr) {
      writer_->set_listener(nullptr);
      publisher_->delete_datawriter(writer_);
    }
    if (publisher_ != nullptr) domain_->ReleasePublisher(partitions_);
  }

  Status Start(dds::Topic* topic, const dds::DataWriterQos& qos) {
    HILUMI_ASSIGN_OR_RETURN(publisher_, domain_->AcquirePublisher(partitions_));
    writer_ =
        publisher_->create_datawriter(topic, qos, this, dds::StatusMask::publication_matched());
    if (writer_ == nullptr) {
      return InternalError("fastdds: cannot create a writer on '" + topic->get_name() + "'");
    }
    return Status::Ok();
  }

  Status Write(const OutgoingSample& sample) override {
    WriteSample write{SampleTag::kWrite, &sample};
    if (!writer_->write(&write)) {
      return UnavailableError("fastdds: write on '" + writer_->get_topic()->get_name() +
                              "' failed (history full past max_blocking_time, or a sample of " +
                              std::to_string(sample.max_size) + " bytes that did not serialise)");
    }
    return Status::Ok();
  }

  Status Unregister(const OutgoingSample& sample) override {
    WriteSample write{SampleTag::kWrite, &sample};
    rtps::InstanceHandle_t handle;
    std::memcpy(handle.value, sample.key.data(), 16);
    const ReturnCode_t rc = writer_->unregister_instance(&write, handle);
    if (rc != ReturnCode_t::RETCODE_OK) {
      return FailedPreconditionError("fastdds: unregister on '" + writer_->get_topic()->get_name() +
                                     "' failed (code " + std::to_string(rc()) +
                                     "; was the instance ever written?)");
    }
    return Status::Ok();
  }

  Status WaitForAcknowledgments(std::chrono::milliseconds timeout) override {
    if (writer_->wait_for_acknowledgments(Millis(timeout.count())) != ReturnCode_t::RETCODE_OK) {
      return DeadlineExceededError("fastdds: readers of '" + writer_->get_topic()->get_name() +
                                   "' did not acknowledge within " +
                                   std::to_string(timeout.count()) + " ms");
    }
    return Status::Ok();
  }

  // Tracked from the listener: get_matched_subscriptions() is unsupported in
  // Fast DDS 2.9, and reading the status would reset its change counters.
  size_t MatchedReaders() const override { return matched_.load(); }

  WriterId id() const override { return ToWriterId(writer_->get_instance_handle()); }

  void on_publication_matched(dds::DataWriter*,
                              const dds::PublicationMatchedStatus& status) override {
    const size_t now = static_cast<size_t>(std::max(0, status.current_count));
    matched_.store(now);
    if (listener_.on_matched) listener_.on_matched(now);
  }

 private:
  std::shared_ptr<FastDdsDomain> domain_;
  std::vector<std::string> partitions_;
  RawWriterListener listener_;
  dds::Publisher* publisher_ = nullptr;
  dds::DataWriter* writer_ = nullptr;
  std::atomic<size_t> matched_{0};
};

class FastDdsReader final : public RawReader, public dds::DataReaderListener {
 public:
  FastDdsReader(std::shared_ptr<FastDdsDomain> domain, std::vector<std::string> partitions,
                RawReaderListener listener)
      : domain_(std::move(domain)),
        partitions_(std::move(partitions)),
        listener_(std::move(listener)) {}
  ~FastDdsReader() override {
    if (reader_ != nullptr) {
      reader_->set_listener(nullptr);
      subscriber_->delete_datareader(reader_);
    }
    if (subscriber_ != nullptr) domain_->ReleaseSubscriber(partitions_);
  }

  Status Start(dds::Topic* topic, const dds::DataReaderQos& qos) {
    HILUMI_ASSIGN_OR_RETURN(subscriber_, domain_->AcquireSubscriber(partitions_));
    dds::StatusMask mask = dds::StatusMask::data_available();
    mask << dds::StatusMask::subscription_matched() << dds::StatusMask::liveliness_changed();
    reader_ = subscriber_->create_datareader(topic, qos, this, mask);
    if (reader_ == nullptr) {
      return InternalError("fastdds: cannot create a reader on '" + topic->get_name() + "'");
    }
    return Status::Ok();
  }

  size_t Take(size_t max_samples, const SampleFn& fn) override {
    size_t taken = 0;
    dds::SampleInfo info;
    const int64_t steady_now = SteadyNanos();
    const int64_t unix_now = UnixNanos();
    while (taken < max_samples &&
           reader_->take_next_sample(&sample_, &info) == ReturnCode_t::RETCODE_OK) {
      ++taken;
      SampleInfo meta;
      std::memcpy(meta.key.data(), info.instance_handle.value, 16);
      if (!info.valid_data) {
        // An instance went away (keyed topics); no sample bytes.
        if (info.instance_state == dds::NOT_ALIVE_DISPOSED_INSTANCE_STATE) {
          meta.state = InstanceState::kDisposed;
        } else if (info.instance_state == dds::NOT_ALIVE_NO_WRITERS_INSTANCE_STATE) {
          meta.state = InstanceState::kNoWriters;
        } else {
          continue;
        }
        meta.arrival_steady_ns = steady_now;
        fn({}, meta);
        continue;
      }
      meta.writer = ToWriterId(info.publication_handle);
      meta.source_timestamp_ns = info.source_timestamp.to_ns();
      // reception_timestamp is this host's wall clock at arrival; move it to
      // the steady clock (both read just now, so no cross-host comparison).
      meta.arrival_steady_ns =
          std::min(steady_now, steady_now - (unix_now - info.reception_timestamp.to_ns()));
      fn(sample_.bytes, meta);
    }
    return taken;
  }

  // Tracked from on_subscription_matched (get_matched_publications() is
  // unsupported in Fast DDS 2.9, and reading the status would reset the
  // change counters the listener relies on).
  size_t MatchedWriters() const override { return matched_.load(); }

  ReaderLossCounts loss() const override {
    ReaderLossCounts counts;
    dds::SampleLostStatus lost;
    if (reader_->get_sample_lost_status(lost) == ReturnCode_t::RETCODE_OK) {
      counts.lost = static_cast<uint64_t>(std::max(0, lost.total_count));
    }
    dds::SampleRejectedStatus rejected;
    if (reader_->get_sample_rejected_status(rejected) == ReturnCode_t::RETCODE_OK) {
      counts.rejected = static_cast<uint64_t>(rejected.total_count);
    }
    return counts;
  }

  void on_data_available(dds::DataReader*) override {
    if (listener_.on_data_available) listener_.on_data_available();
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
    if (inserted && listener_.on_writer_alive) listener_.on_writer_alive(id);
  }
  void Lost(const rtps::InstanceHandle_t& handle) {
    const WriterId id = ToWriterId(handle);
    bool erased;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      erased = alive_.erase(id.bytes) > 0;
    }
    if (erased && listener_.on_writer_lost) listener_.on_writer_lost(id);
  }

  std::shared_ptr<FastDdsDomain> domain_;
  std::vector<std::string> partitions_;
  RawReaderListener listener_;
  dds::Subscriber* subscriber_ = nullptr;
  dds::DataReader* reader_ = nullptr;
  RawSample sample_;  // reused by every Take (callers never overlap)
  std::atomic<size_t> matched_{0};
  std::mutex mutex_;
  std::set<std::array<uint8_t, 16>> alive_;
};

class FastDdsBackend final : public Backend {
 public:
  static Result<std::unique_ptr<Backend>> Create(const ParticipantOptions& options) {
    auto* factory = dds::DomainParticipantFactory::get_instance();
    dds::DomainParticipant* participant = nullptr;
    int32_t participant_id = -1;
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
      participant_id = ParticipantIds::Acquire(options.domain_id);
      dds::DomainParticipantQos qos = ParticipantQos(options);
      qos.wire_protocol().participant_id = participant_id;
      participant = factory->create_participant(options.domain_id, qos);
      if (participant == nullptr) {
        ParticipantIds::Release(options.domain_id, participant_id);
        return UnavailableError("fastdds: cannot create a participant on domain " +
                                std::to_string(options.domain_id));
      }
    }
    return std::unique_ptr<Backend>(new FastDdsBackend(
        std::make_shared<FastDdsDomain>(participant, options.domain_id, participant_id)));
  }

  Vendor vendor() const override { return Vendor::kFastDds; }

  Result<std::unique_ptr<RawWriter>> CreateWriter(const TopicSpec& spec,
                                                  RawWriterListener listener) override {
    HILUMI_ASSIGN_OR_RETURN(dds::Topic * topic, domain_->GetTopic(spec));
    const QosSettings s = SettingsFor(spec.qos);
    dds::DataWriterQos qos = dds::DATAWRITER_QOS_DEFAULT;
    ApplyCommonQos(s, s.writer_depth, spec.key_strings > 0, qos);
    if (s.liveliness_lease_ms > 0) {
      qos.liveliness().kind = dds::AUTOMATIC_LIVELINESS_QOS;
      qos.liveliness().lease_duration = Millis(s.liveliness_lease_ms);
      qos.liveliness().announcement_period = Millis(s.liveliness_lease_ms / 4);
    }
    qos.reliable_writer_qos().times.heartbeatPeriod = Millis(s.heartbeat_ms);
    qos.publish_mode().kind =
        s.synchronous_publish ? dds::SYNCHRONOUS_PUBLISH_MODE : dds::ASYNCHRONOUS_PUBLISH_MODE;
    auto writer = std::make_unique<FastDdsWriter>(domain_, spec.partitions, std::move(listener));
    HILUMI_RETURN_IF_ERROR(writer->Start(topic, qos));
    return std::unique_ptr<RawWriter>(std::move(writer));
  }

  Result<std::unique_ptr<RawReader>> CreateReader(const TopicSpec& spec,
                                                  RawReaderListener listener) override {
    HILUMI_ASSIGN_OR_RETURN(dds::Topic * topic, domain_->GetTopic(spec));
    const QosSettings s = SettingsFor(spec.qos);
    dds::DataReaderQos qos = dds::DATAREADER_QOS_DEFAULT;
    ApplyCommonQos(s, s.reader_depth, spec.key_strings > 0, qos);
    // A reader accepts any offered lease; liveliness loss is reported per writer.
    qos.liveliness().lease_duration = eprosima::fastrtps::c_TimeInfinite;
    auto reader = std::make_unique<FastDdsReader>(domain_, spec.partitions, std::move(listener));
    HILUMI_RETURN_IF_ERROR(reader->Start(topic, qos));
    return std::unique_ptr<RawReader>(std::move(reader));
  }

 private:
  explicit FastDdsBackend(std::shared_ptr<FastDdsDomain> domain) : domain_(std::move(domain)) {}

  static dds::DomainParticipantQos ParticipantQos(const ParticipantOptions& o) {
    dds::DomainParticipantQos qos = dds::PARTICIPANT_QOS_DEFAULT;
    qos.name(o.name);
    qos.transport().use_builtin_transports = false;
    auto udp = std::make_shared<eprosima::fastdds::rtps::UDPv4TransportDescriptor>();
    udp->interfaceWhiteList = o.interfaces;
    udp->maxInitialPeersRange = o.max_participants_per_host;
    udp->sendBufferSize = o.socket_buffer_bytes;
    udp->receiveBufferSize = o.socket_buffer_bytes;
    qos.transport().user_transports.push_back(udp);
    qos.transport().send_socket_buffer_size = o.socket_buffer_bytes;
    qos.transport().listen_socket_buffer_size = o.socket_buffer_bytes;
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

  std::shared_ptr<FastDdsDomain> domain_;
};

}  // namespace

Result<std::unique_ptr<Backend>> CreateFastDdsBackend(const ParticipantOptions& options) {
  return FastDdsBackend::Create(options);
}

}  // namespace hilumi::transport
