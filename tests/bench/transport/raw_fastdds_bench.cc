// hilumi_raw_fastdds_bench: the raw Fast DDS 2.9 baseline of
// hilumi_transport_bench. It is built only from what fastddsgen generates
// from idl/ (the C++ types and their PubSubTypes) and the Fast DDS DDS API:
// no hilumi transport code. Same topics, type names, payloads and QoS as
// hilumi (RELIABLE, VOLATILE, writer KEEP_LAST 16, reader KEEP_LAST 256 for
// request/reply; the sensor and bulk profiles for throughput), so it also
// talks to hilumi_transport_bench and hilumi_raw_cyclone_bench processes.
//
// The transport knobs are what the baselines and what-ifs vary:
//   --publish-mode sync|async   DataWriter publish mode
//   --transport udp|shm         UDPv4 on loopback only | that + shared memory
//                               (never Fast DDS's built-in set: it binds every
//                               interface and discovers by multicast)
//   --sockbuf BYTES             UDP socket send/receive buffers (0 = OS default)
//   --heartbeat-ms MS           reliable writers' heartbeat period
//   --shm-segment BYTES         shared-memory segment size (0 = Fast DDS default, 512 KiB)
//
// The replier answers from its DataReaderListener (the lowest-latency raw
// design); the requester waits on a condition variable that the reply
// reader's listener signals.
#include <fastdds/rtps/transport/UDPv4TransportDescriptor.h>
#include <fastdds/rtps/transport/shared_mem/SharedMemTransportDescriptor.h>
#include <fastrtps/utils/IPLocator.h>

#include <CLI/CLI.hpp>
#include <condition_variable>
#include <cstdio>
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
#include <fastdds/dds/topic/TypeSupport.hpp>
#include <mutex>
#include <string>

#include "bench_payload.h"
#include "bench_util.h"
#include "hilumi/inferencePubSubTypes.h"

namespace hilumi::bench {
namespace {

namespace dds = eprosima::fastdds::dds;
namespace rtps = eprosima::fastrtps::rtps;
using eprosima::fastrtps::types::ReturnCode_t;

struct Flags {
  std::string role, peer_dds, payload = "jpeg20k", rate = "max", profile = "sensor";
  std::string config = "default", publish_mode = "sync", transport = "udp";
  int count = 2000, warmup = 20, timeout_ms = 2000, heartbeat_ms = 100;
  int bulk_max_samples = 64, bulk_extra = -1;  // -1 = Fast DDS's default extra_samples
  uint32_t domain = 220;
  int64_t sockbuf = 4 << 20, shm_segment = 0;
  double max_seconds = 60, duration = 10, lifetime = 600, pub_rate = 0;
  int reader_depth = 0;  // sensor profile: reader KEEP_LAST depth (0 = hilumi's, 4)
  bool take_thread = false;
};

eprosima::fastrtps::Duration_t Millis(int64_t ms) {
  return eprosima::fastrtps::Duration_t(static_cast<int32_t>(ms / 1000),
                                        static_cast<uint32_t>((ms % 1000) * 1000000));
}

// Discovery as hilumi does it on one host (unicast to the well-known ports of
// 32 participant indexes on 127.0.0.1), so that only the data path differs.
dds::DomainParticipantQos ParticipantQos(const Flags& f) {
  dds::DomainParticipantQos qos = dds::PARTICIPANT_QOS_DEFAULT;
  qos.name("raw-fastdds-" + f.role);
  const uint32_t sockbuf = static_cast<uint32_t>(f.sockbuf);
  qos.transport().use_builtin_transports = false;
  auto udp = std::make_shared<eprosima::fastdds::rtps::UDPv4TransportDescriptor>();
  udp->interfaceWhiteList = {"127.0.0.1"};
  udp->sendBufferSize = sockbuf;
  udp->receiveBufferSize = sockbuf;
  qos.transport().user_transports.push_back(udp);
  if (f.transport == "shm") {
    auto shm = std::make_shared<eprosima::fastdds::rtps::SharedMemTransportDescriptor>();
    if (f.shm_segment > 0) shm->segment_size(static_cast<uint32_t>(f.shm_segment));
    qos.transport().user_transports.push_back(shm);
  }
  rtps::Locator_t any;
  eprosima::fastrtps::rtps::IPLocator::setIPv4(any, "127.0.0.1");
  any.port = 0;
  qos.wire_protocol().builtin.metatrafficUnicastLocatorList.push_back(any);
  qos.transport().send_socket_buffer_size = sockbuf;
  qos.transport().listen_socket_buffer_size = sockbuf;
  for (uint32_t index = 0; index < 32; ++index) {
    rtps::Locator_t locator;
    eprosima::fastrtps::rtps::IPLocator::setIPv4(locator, "127.0.0.1");
    locator.port = 7400 + 250 * f.domain + 10 + 2 * index;
    qos.wire_protocol().builtin.initialPeersList.push_back(locator);
  }
  return qos;
}

// The QoS of hilumi's profiles (common/transport/src/qos.cc), spelled out.
struct Profile {
  bool reliable = true, keep_all = false;
  int32_t writer_depth = 16, reader_depth = 256, max_samples = 0;
  int64_t max_blocking_ms = 1000;
};
Profile RequestReply() { return {}; }
Profile Sensor() { return {false, false, 1, 4, 0, 1000}; }
Profile Bulk() { return {true, true, 1, 1, 64, 5000}; }
int g_extra_samples = -1;

template <typename Qos>
void Apply(const Profile& p, int32_t depth, Qos& qos) {
  qos.reliability().kind =
      p.reliable ? dds::RELIABLE_RELIABILITY_QOS : dds::BEST_EFFORT_RELIABILITY_QOS;
  qos.reliability().max_blocking_time = Millis(p.max_blocking_ms);
  qos.durability().kind = dds::VOLATILE_DURABILITY_QOS;
  qos.history().kind = p.keep_all ? dds::KEEP_ALL_HISTORY_QOS : dds::KEEP_LAST_HISTORY_QOS;
  qos.history().depth = p.keep_all ? 1 : depth;
  if (p.keep_all && p.max_samples > 0) {
    qos.resource_limits().max_samples = p.max_samples;
    qos.resource_limits().max_instances = 1;
    qos.resource_limits().max_samples_per_instance = p.max_samples;
    qos.resource_limits().allocated_samples = std::min(p.max_samples, 16);
    if (g_extra_samples >= 0) qos.resource_limits().extra_samples = g_extra_samples;
  }
}

class Node {
 public:
  explicit Node(const Flags& f) : flags_(f) {
    participant_ = dds::DomainParticipantFactory::get_instance()->create_participant(
        f.domain, ParticipantQos(f));
    if (participant_ == nullptr) Die("cannot create the participant");
    publisher_ = participant_->create_publisher(dds::PUBLISHER_QOS_DEFAULT);
    subscriber_ = participant_->create_subscriber(dds::SUBSCRIBER_QOS_DEFAULT);
  }
  ~Node() {
    participant_->delete_contained_entities();
    dds::DomainParticipantFactory::get_instance()->delete_participant(participant_);
  }

  template <typename PubSubType>
  dds::Topic* Topic(const std::string& name) {
    dds::TypeSupport type(new PubSubType());
    type.register_type(participant_);
    dds::Topic* t = participant_->create_topic(name, type.get_type_name(), dds::TOPIC_QOS_DEFAULT);
    if (t == nullptr) Die("cannot create topic " + name);
    return t;
  }

  dds::DataWriter* Writer(dds::Topic* topic, const Profile& p) {
    dds::DataWriterQos qos = dds::DATAWRITER_QOS_DEFAULT;
    Apply(p, p.writer_depth, qos);
    qos.reliable_writer_qos().times.heartbeatPeriod = Millis(flags_.heartbeat_ms);
    qos.publish_mode().kind = flags_.publish_mode == "async" ? dds::ASYNCHRONOUS_PUBLISH_MODE
                                                             : dds::SYNCHRONOUS_PUBLISH_MODE;
    dds::DataWriter* w = publisher_->create_datawriter(topic, qos);
    if (w == nullptr) Die("cannot create a writer");
    return w;
  }

  dds::DataReader* Reader(dds::Topic* topic, const Profile& p, dds::DataReaderListener* listener) {
    dds::DataReaderQos qos = dds::DATAREADER_QOS_DEFAULT;
    Apply(p, p.reader_depth, qos);
    dds::DataReader* r = subscriber_->create_datareader(topic, qos, listener);
    if (r == nullptr) Die("cannot create a reader");
    return r;
  }

  [[noreturn]] static void Die(const std::string& what) {
    std::fprintf(stderr, "raw fastdds: %s\n", what.c_str());
    std::exit(1);
  }

 private:
  const Flags& flags_;
  dds::DomainParticipant* participant_ = nullptr;
  dds::Publisher* publisher_ = nullptr;
  dds::Subscriber* subscriber_ = nullptr;
};

bool WaitMatched(dds::DataWriter* w, double seconds) {
  const auto end = Clock::now() + std::chrono::duration<double>(seconds);
  dds::PublicationMatchedStatus st;
  while (Clock::now() < end) {
    w->get_publication_matched_status(st);
    if (st.current_count > 0) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  return false;
}

// -------------------------------------------------------------- replier --

class Responder : public dds::DataReaderListener {
 public:
  explicit Responder(dds::DataWriter* writer) : writer_(writer), reply_(MakePolicySamples()) {}
  void on_data_available(dds::DataReader* reader) override {
    dds::SampleInfo info;
    while (reader->take_next_sample(&request_, &info) == ReturnCode_t::RETCODE_OK) {
      if (!info.valid_data) continue;
      const msg::RequestHeader& h = request_.header();
      reply_.header().request_id(h.request_id());
      reply_.header().incarnation(h.incarnation());
      reply_.header().client_id(h.client_id());
      reply_.header().server_id("bench-server");
      ++served;
      if (!writer_->write(&reply_)) ++errors;
    }
  }
  std::atomic<uint64_t> served{0}, errors{0};

 private:
  dds::DataWriter* writer_;
  msg::PolicyRequest request_;
  msg::PolicySamples reply_;
};

int RunReplier(const Flags& f) {
  Node node(f);
  dds::DataWriter* writer = node.Writer(
      node.Topic<msg::PolicySamplesPubSubType>("hilumi/policy_samples"), RequestReply());
  Responder responder(writer);
  dds::DataReader* reader =
      node.Reader(node.Topic<msg::PolicyRequestPubSubType>("hilumi/policy_request"), RequestReply(),
                  &responder);
  std::fprintf(stderr, "raw fastdds replier ready (domain %u)\n", f.domain);
  WaitForStop(f.lifetime);
  reader->set_listener(nullptr);
  std::fprintf(stderr, "raw fastdds replier: served %llu write errors %llu\n",
               (unsigned long long)responder.served.load(),
               (unsigned long long)responder.errors.load());
  return 0;
}

// ------------------------------------------------------------ requester --

class ReplyWaiter : public dds::DataReaderListener {
 public:
  void on_data_available(dds::DataReader* reader) override {
    dds::SampleInfo info;
    while (reader->take_next_sample(&reply_, &info) == ReturnCode_t::RETCODE_OK) {
      if (!info.valid_data) continue;
      std::lock_guard<std::mutex> lock(mutex_);
      if (reply_.header().request_id() == expected_ && reply_.chunks().size() == kReplyChunks) {
        done_ = true;
        cv_.notify_one();
      } else {
        ++late;
      }
    }
  }
  void Expect(uint64_t sequence) {
    std::lock_guard<std::mutex> lock(mutex_);
    expected_ = sequence;
    done_ = false;
  }
  bool Wait(std::chrono::milliseconds timeout) {
    std::unique_lock<std::mutex> lock(mutex_);
    return cv_.wait_for(lock, timeout, [this] { return done_; });
  }
  uint64_t late = 0;

 private:
  msg::PolicySamples reply_;
  std::mutex mutex_;
  std::condition_variable cv_;
  uint64_t expected_ = 0;
  bool done_ = false;
};

int RunRequester(const Flags& f) {
  Node node(f);
  ReplyWaiter waiter;
  dds::DataReader* reader = node.Reader(
      node.Topic<msg::PolicySamplesPubSubType>("hilumi/policy_samples"), RequestReply(), &waiter);
  dds::DataWriter* writer = node.Writer(
      node.Topic<msg::PolicyRequestPubSubType>("hilumi/policy_request"), RequestReply());
  if (!WaitMatched(writer, 20)) std::fprintf(stderr, "raw fastdds requester: no replier matched\n");
  msg::PolicyRequest request = MakePolicyRequest(ImageBytes(f.payload));
  RoundTripOptions o;
  o.payload = f.payload;
  o.rate_hz = f.rate == "max" ? 0 : std::stod(f.rate);
  o.count = f.count;
  o.warmup = f.warmup;
  o.max_seconds = f.max_seconds;
  o.timeout_ms = f.timeout_ms;
  auto once = [&](uint64_t sequence, std::chrono::milliseconds timeout) {
    request.header().request_id(sequence);
    request.observation().id().frame(sequence);
    waiter.Expect(sequence);
    Trip t;
    const int64_t t0 = NowNs();
    if (!writer->write(&request)) {
      t.outcome = Outcome::kError;
      return t;
    }
    const bool ok = waiter.Wait(timeout);
    t.rtt_ns = NowNs() - t0;
    t.outcome = ok ? Outcome::kOk : Outcome::kTimeout;
    return t;
  };
  RoundTripResult r = RoundTripLoop(o, once);
  reader->set_listener(nullptr);
  PrintRoundTripCsv("raw", "fastdds", f.peer_dds, f.config, o, r);
  return r.ok > 0 ? 0 : 1;
}

// ----------------------------------------------------------- throughput --

Profile ThroughputProfile(const Flags& f) {
  if (f.profile != "bulk") {
    Profile p = Sensor();
    if (f.reader_depth > 0) p.reader_depth = f.reader_depth;
    return p;
  }
  Profile p = Bulk();
  p.max_samples = f.bulk_max_samples;
  g_extra_samples = f.bulk_extra;
  return p;
}

int RunPublisher(const Flags& f) {
  Node node(f);
  dds::DataWriter* writer = node.Writer(
      node.Topic<msg::ObservationPubSubType>("hilumi/bench_observation"), ThroughputProfile(f));
  WaitMatched(writer, 20);
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  msg::Observation sample = MakeObservation(ImageBytes(f.payload));
  const PublishResult r = PublishLoop(f.duration, f.pub_rate, [&](uint64_t frame) {
    sample.id().frame(frame);
    return static_cast<bool>(writer->write(&sample));
  });
  if (f.profile == "bulk") writer->wait_for_acknowledgments(Millis(10000));
  PrintPublisherCsv("raw", "fastdds", f.config, f.profile, r);
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  return 0;
}

// Takes in the listener (on Fast DDS's receive thread), or, with
// --take-thread, only signals a thread of its own that takes: the shape of
// hilumi's reader pump (a thread hop per wake-up), without hilumi.
class Counter : public dds::DataReaderListener {
 public:
  explicit Counter(bool take_thread) : take_thread_(take_thread) {}
  ~Counter() override { Stop(); }
  void on_data_available(dds::DataReader* reader) override {
    if (!take_thread_) {
      TakeAll(reader);
      return;
    }
    std::lock_guard<std::mutex> lock(mutex_);
    reader_ = reader;
    pending_ = true;
    cv_.notify_one();
  }
  void Start() {
    if (!take_thread_) return;
    worker_ = std::thread([this] {
      std::unique_lock<std::mutex> lock(mutex_);
      while (!stop_) {
        cv_.wait(lock, [this] { return pending_ || stop_; });
        if (stop_) break;
        pending_ = false;
        dds::DataReader* reader = reader_;
        lock.unlock();
        TakeAll(reader);
        lock.lock();
      }
    });
  }
  void Stop() {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      stop_ = true;
      cv_.notify_one();
    }
    if (worker_.joinable()) worker_.join();
  }
  ThroughputCounter counter;

 private:
  void TakeAll(dds::DataReader* reader) {
    dds::SampleInfo info;
    while (reader->take_next_sample(&sample_, &info) == ReturnCode_t::RETCODE_OK) {
      if (!info.valid_data) continue;
      counter.Record(sample_.id().frame(),
                     sample_.wrist().data().size() + sample_.third().data().size());
    }
  }
  const bool take_thread_;
  msg::Observation sample_;
  std::mutex mutex_;
  std::condition_variable cv_;
  dds::DataReader* reader_ = nullptr;
  bool pending_ = false, stop_ = false;
  std::thread worker_;
};

int RunSubscriber(const Flags& f) {
  Node node(f);
  Counter counter(f.take_thread);
  counter.Start();
  dds::DataReader* reader =
      node.Reader(node.Topic<msg::ObservationPubSubType>("hilumi/bench_observation"),
                  ThroughputProfile(f), &counter);
  std::fprintf(stderr, "raw fastdds subscriber ready (domain %u)\n", f.domain);
  const auto s = WaitForStreamEnd(counter.counter, 2.0, f.lifetime);
  reader->set_listener(nullptr);
  counter.Stop();
  dds::SampleLostStatus lost;
  reader->get_sample_lost_status(lost);
  PrintThroughputCsv("raw", f.peer_dds, "fastdds", f.config, f.profile, s,
                     static_cast<uint64_t>(std::max(0, lost.total_count)));
  return s.received > 0 ? 0 : 1;
}

}  // namespace
}  // namespace hilumi::bench

int main(int argc, char** argv) {
  using hilumi::bench::Flags;
  Flags f;
  CLI::App app{"raw Fast DDS baseline of hilumi_transport_bench"};
  app.add_option("--role", f.role, "requester | replier | pub | sub")
      ->required()
      ->check(CLI::IsMember({"requester", "replier", "pub", "sub"}));
  app.add_option("--peer-dds", f.peer_dds, "the other process's vendor (a label in the CSV)");
  app.add_option("--payload", f.payload, "jpeg20k | raw224")
      ->check(CLI::IsMember({"jpeg20k", "raw224"}));
  app.add_option("--rate", f.rate, "requests per second or max");
  app.add_option("--count", f.count, "measured round trips");
  app.add_option("--warmup", f.warmup, "round trips before measuring");
  app.add_option("--max-seconds", f.max_seconds, "stop measuring after this long");
  app.add_option("--timeout-ms", f.timeout_ms, "deadline of one round trip");
  app.add_option("--domain", f.domain, "DDS domain id");
  app.add_option("--profile", f.profile, "sensor | bulk")->check(CLI::IsMember({"sensor", "bulk"}));
  app.add_option("--duration", f.duration, "publisher: seconds to publish");
  app.add_option("--pub-rate", f.pub_rate, "publisher: samples per second (0 = back-to-back)");
  app.add_option("--lifetime", f.lifetime, "replier/subscriber: exit after this long at most");
  app.add_option("--config", f.config, "a label for the CSV");
  app.add_option("--reader-depth", f.reader_depth,
                 "sensor: reader KEEP_LAST depth (0 = 4, as hilumi)");
  app.add_option("--publish-mode", f.publish_mode, "sync | async")
      ->check(CLI::IsMember({"sync", "async"}));
  app.add_option("--transport", f.transport, "udp | shm (both on 127.0.0.1 only)")
      ->check(CLI::IsMember({"udp", "shm"}));
  app.add_option("--sockbuf", f.sockbuf, "UDP socket buffer bytes (0 = OS default)");
  app.add_option("--heartbeat-ms", f.heartbeat_ms, "reliable writer heartbeat period");
  app.add_option("--bulk-max-samples", f.bulk_max_samples, "bulk: resource_limits.max_samples");
  app.add_option("--bulk-extra", f.bulk_extra,
                 "bulk: resource_limits.extra_samples (-1 = default)");
  app.add_flag("--take-thread", f.take_thread,
               "sub: take on a thread of its own, not in the listener");
  app.add_option("--shm-segment", f.shm_segment, "shared-memory segment bytes (0 = default)");
  CLI11_PARSE(app, argc, argv);
  hilumi::bench::InstallStopHandlers();
  if (f.role == "replier") return hilumi::bench::RunReplier(f);
  if (f.role == "requester") return hilumi::bench::RunRequester(f);
  if (f.role == "pub") return hilumi::bench::RunPublisher(f);
  return hilumi::bench::RunSubscriber(f);
}
