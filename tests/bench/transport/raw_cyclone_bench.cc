// hilumi_raw_cyclone_bench: the raw Cyclone DDS 0.10 baseline of
// hilumi_transport_bench. It is built only from what idlc generates from
// idl/ (C structs and topic descriptors) and the Cyclone C API: no hilumi
// transport code, Cyclone's own serialiser. Same topics, type names,
// payloads and QoS as hilumi, so it also talks to the other two programs.
// (ddsperf does not fit: its ping and pong have one size, and it cannot
// carry hilumi's types to a Fast DDS peer.)
//
// The configuration knobs are what the baselines and what-ifs vary:
//   --sockbuf BYTES   SocketReceive/SendBufferSize max (0 = Cyclone's default)
//   --maxmsg BYTES    General/MaxMessageSize (0 = Cyclone's default, 14720 B)
//   --whc-high BYTES  Internal/Watermarks/WhcHigh (0 = default)
//   --heartbeat-ms MS Internal/HeartbeatInterval (0 = default, 100 ms)
//   --print-config    print the XML and exit (to hand the same configuration
//                     to hilumi_transport_bench --vendor-config)
//
// Both sides wait on a waitset (the replier answers from its waitset loop).
#include <dds/dds.h>

#include <CLI/CLI.hpp>
#include <cstdio>
#include <cstring>
#include <string>

#include "bench_util.h"
#include "hilumi/inference.h"

namespace hilumi::bench {
namespace {

struct Flags {
  std::string role, peer_dds, payload = "jpeg20k", rate = "max", profile = "sensor";
  std::string config = "default";
  int count = 2000, warmup = 20, timeout_ms = 2000;
  uint32_t domain = 220;  // the benchmarks keep to domains 220..232
  int64_t sockbuf = 0, maxmsg = 0, whc_high = 0, heartbeat_ms = 0;
  double max_seconds = 60, duration = 10, lifetime = 600, pub_rate = 0;
  int reader_depth = 0;  // sensor profile: reader KEEP_LAST depth (0 = hilumi's, 4)
  bool print_config = false;
};

// Discovery as hilumi does it on one host; only the data path differs.
std::string ConfigXml(const Flags& f) {
  std::string xml =
      "<CycloneDDS><Domain id=\"any\"><General><Interfaces><NetworkInterface "
      "address=\"127.0.0.1\"/></Interfaces><AllowMulticast>false</AllowMulticast>";
  if (f.maxmsg > 0) xml += "<MaxMessageSize>" + std::to_string(f.maxmsg) + "B</MaxMessageSize>";
  xml +=
      "</General><Discovery><ParticipantIndex>auto</ParticipantIndex>"
      "<MaxAutoParticipantIndex>31</MaxAutoParticipantIndex><Peers><Peer "
      "address=\"127.0.0.1\"/></Peers><LeaseDuration>3s</LeaseDuration></Discovery>";
  if (f.sockbuf > 0 || f.whc_high > 0 || f.heartbeat_ms > 0) {
    xml += "<Internal>";
    if (f.heartbeat_ms > 0) {
      xml += "<HeartbeatInterval>" + std::to_string(f.heartbeat_ms) + "ms</HeartbeatInterval>";
    }
    if (f.sockbuf > 0) {
      const std::string b = std::to_string(f.sockbuf) + "B";
      xml += "<SocketReceiveBufferSize min=\"default\" max=\"" + b +
             "\"/><SocketSendBufferSize min=\"default\" max=\"" + b + "\"/>";
    }
    if (f.whc_high > 0) {
      xml += "<Watermarks><WhcHigh>" + std::to_string(f.whc_high) + "B</WhcHigh></Watermarks>";
    }
    xml += "</Internal>";
  }
  xml += "</Domain></CycloneDDS>";
  return xml;
}

[[noreturn]] void Die(const std::string& what, dds_return_t rc = 0) {
  std::fprintf(stderr, "raw cyclone: %s%s%s\n", what.c_str(), rc < 0 ? ": " : "",
               rc < 0 ? dds_strretcode(rc) : "");
  std::exit(1);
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

dds_qos_t* Qos(const Profile& p, int32_t depth) {
  dds_qos_t* q = dds_create_qos();
  dds_qset_reliability(q, p.reliable ? DDS_RELIABILITY_RELIABLE : DDS_RELIABILITY_BEST_EFFORT,
                       DDS_MSECS(p.max_blocking_ms));
  dds_qset_durability(q, DDS_DURABILITY_VOLATILE);
  dds_qset_history(q, p.keep_all ? DDS_HISTORY_KEEP_ALL : DDS_HISTORY_KEEP_LAST,
                   p.keep_all ? 1 : depth);
  if (p.keep_all && p.max_samples > 0) dds_qset_resource_limits(q, p.max_samples, 1, p.max_samples);
  const dds_data_representation_id_t xcdr1 = DDS_DATA_REPRESENTATION_XCDR1;
  dds_qset_data_representation(q, 1, &xcdr1);
  return q;
}

class Node {
 public:
  explicit Node(const Flags& f) {
    const std::string xml = ConfigXml(f);
    domain_ = dds_create_domain(f.domain, xml.c_str());
    if (domain_ < 0) Die("cannot create domain " + std::to_string(f.domain), domain_);
    participant_ = dds_create_participant(f.domain, nullptr, nullptr);
    if (participant_ < 0) Die("cannot create the participant", participant_);
  }
  ~Node() { dds_delete(domain_); }

  dds_entity_t Topic(const dds_topic_descriptor_t* desc, const char* name) {
    const dds_entity_t t = dds_create_topic(participant_, desc, name, nullptr, nullptr);
    if (t < 0) Die(std::string("cannot create topic ") + name, t);
    return t;
  }
  dds_entity_t Writer(dds_entity_t topic, const Profile& p) {
    dds_qos_t* q = Qos(p, p.writer_depth);
    const dds_entity_t w = dds_create_writer(participant_, topic, q, nullptr);
    dds_delete_qos(q);
    if (w < 0) Die("cannot create a writer", w);
    return w;
  }
  dds_entity_t Reader(dds_entity_t topic, const Profile& p) {
    dds_qos_t* q = Qos(p, p.reader_depth);
    const dds_entity_t r = dds_create_reader(participant_, topic, q, nullptr);
    dds_delete_qos(q);
    if (r < 0) Die("cannot create a reader", r);
    return r;
  }
  // A waitset that triggers when `reader` has data.
  dds_entity_t WaitsetFor(dds_entity_t reader) {
    const dds_entity_t ws = dds_create_waitset(participant_);
    const dds_entity_t rc = dds_create_readcondition(reader, DDS_ANY_STATE);
    dds_waitset_attach(ws, rc, reader);
    return ws;
  }

 private:
  dds_entity_t domain_ = 0, participant_ = 0;
};

bool WaitMatched(dds_entity_t writer, double seconds) {
  const auto end = Clock::now() + std::chrono::duration<double>(seconds);
  while (Clock::now() < end) {
    dds_publication_matched_status_t st;
    if (dds_get_publication_matched_status(writer, &st) == DDS_RETCODE_OK && st.current_count > 0) {
      return true;
    }
    dds_sleepfor(DDS_MSECS(10));
  }
  return false;
}

char* Str(const char* s) { return const_cast<char*>(s); }

// The C sample's sequences point into these buffers (never freed by Cyclone:
// _release is false).
struct ObservationBuffers {
  std::vector<uint8_t> wrist, third;
};

void FillObservation(hilumi_msg_Observation* o, ObservationBuffers* b, size_t image_bytes) {
  std::memset(o, 0, sizeof *o);
  b->wrist = ImageData(image_bytes, 7);
  b->third = ImageData(image_bytes, 13);
  o->id.site = Str("site-a");
  o->id.station = Str("st-01");
  o->id.episode = Str("ep-0001");
  o->task = Str("stack-cube");
  o->capture_ns = 1;
  o->pose_ns = 1;
  const char* encoding = image_bytes == 224 * 224 * 3 ? "rgb8" : "jpeg";
  hilumi_msg_Image* images[2] = {&o->wrist, &o->third};
  std::vector<uint8_t>* data[2] = {&b->wrist, &b->third};
  const char* cameras[2] = {"wrist", "third"};
  for (int i = 0; i < 2; ++i) {
    images[i]->camera = Str(cameras[i]);
    images[i]->encoding = Str(encoding);
    images[i]->width = 224;
    images[i]->height = 224;
    images[i]->data._buffer = data[i]->data();
    images[i]->data._length = static_cast<uint32_t>(data[i]->size());
    images[i]->data._maximum = static_cast<uint32_t>(data[i]->size());
    images[i]->data._release = false;
  }
  o->state.position = {0.1, 0.2, 0.3};
  o->state.orientation = {1.0, 0, 0, 0};
  o->state.gripper = 0.5;
}

// -------------------------------------------------------------- replier --

int RunReplier(const Flags& f) {
  Node node(f);
  const dds_entity_t reply_writer = node.Writer(
      node.Topic(&hilumi_msg_PolicySamples_desc, "hilumi/policy_samples"), RequestReply());
  const dds_entity_t reader = node.Reader(
      node.Topic(&hilumi_msg_PolicyRequest_desc, "hilumi/policy_request"), RequestReply());
  const dds_entity_t ws = node.WaitsetFor(reader);

  // The reply: 10 chunks x 20 actions.
  std::vector<hilumi_msg_ActionPose> actions(kReplyChunks * kReplyChunkLength);
  double v = 0.001;
  for (auto& a : actions) {
    a.position = {v, v * 2, v * 3};
    a.orientation = {1.0, 0, 0, 0};
    a.gripper = 0.5;
    v += 0.001;
  }
  std::vector<hilumi_msg_ActionChunk> chunks(kReplyChunks);
  for (int i = 0; i < kReplyChunks; ++i) {
    chunks[i].actions._buffer = &actions[i * kReplyChunkLength];
    chunks[i].actions._length = chunks[i].actions._maximum = kReplyChunkLength;
    chunks[i].actions._release = false;
  }
  hilumi_msg_PolicySamples reply;
  std::memset(&reply, 0, sizeof reply);
  reply.header.server_id = Str("bench-server");
  reply.header.error = Str("");
  reply.model_version = Str("r3");
  reply.chunks._buffer = chunks.data();
  reply.chunks._length = reply.chunks._maximum = kReplyChunks;
  reply.chunks._release = false;
  reply.batch_size = 1;

  std::fprintf(stderr, "raw cyclone replier ready (domain %u)\n", f.domain);
  uint64_t served = 0, errors = 0;
  std::string client_id;
  const auto end = Clock::now() + std::chrono::duration<double>(f.lifetime);
  void* samples[16] = {nullptr};
  dds_sample_info_t infos[16];
  while (!StopFlag().load() && Clock::now() < end) {
    dds_waitset_wait(ws, nullptr, 0, DDS_MSECS(100));
    for (;;) {
      samples[0] = nullptr;
      const dds_return_t n = dds_take(reader, samples, infos, 16, 16);
      if (n <= 0) break;
      for (int i = 0; i < n; ++i) {
        if (!infos[i].valid_data) continue;
        const auto* request = static_cast<const hilumi_msg_PolicyRequest*>(samples[i]);
        reply.header.request_id = request->header.request_id;
        reply.header.incarnation = request->header.incarnation;
        client_id = request->header.client_id;
        reply.header.client_id = client_id.data();
        ++served;
        if (dds_write(reply_writer, &reply) != DDS_RETCODE_OK) ++errors;
      }
      dds_return_loan(reader, samples, n);
    }
  }
  std::fprintf(stderr, "raw cyclone replier: served %llu write errors %llu\n",
               (unsigned long long)served, (unsigned long long)errors);
  return 0;
}

// ------------------------------------------------------------ requester --

int RunRequester(const Flags& f) {
  Node node(f);
  const dds_entity_t reader = node.Reader(
      node.Topic(&hilumi_msg_PolicySamples_desc, "hilumi/policy_samples"), RequestReply());
  const dds_entity_t writer = node.Writer(
      node.Topic(&hilumi_msg_PolicyRequest_desc, "hilumi/policy_request"), RequestReply());
  const dds_entity_t ws = node.WaitsetFor(reader);
  if (!WaitMatched(writer, 20)) std::fprintf(stderr, "raw cyclone requester: no replier matched\n");

  hilumi_msg_PolicyRequest request;
  std::memset(&request, 0, sizeof request);
  ObservationBuffers buffers;
  FillObservation(&request.observation, &buffers, ImageBytes(f.payload));
  request.header.client_id = Str("bench-client");
  request.header.target_server = Str("bench-server");
  request.header.reply_to = Str("");
  request.header.budget_ms = 2000;
  request.prompt = Str("stack the cube Advantage: positive");
  request.model_version = Str("r3");
  request.num_samples = kReplyChunks;
  request.chunk_length = kReplyChunkLength;

  RoundTripOptions o;
  o.payload = f.payload;
  o.rate_hz = f.rate == "max" ? 0 : std::stod(f.rate);
  o.count = f.count;
  o.warmup = f.warmup;
  o.max_seconds = f.max_seconds;
  o.timeout_ms = f.timeout_ms;
  void* samples[16] = {nullptr};
  dds_sample_info_t infos[16];
  auto once = [&](uint64_t sequence, std::chrono::milliseconds timeout) {
    request.header.request_id = sequence;
    request.observation.id.frame = sequence;
    Trip t;
    const int64_t t0 = NowNs();
    if (dds_write(writer, &request) != DDS_RETCODE_OK) {
      t.outcome = Outcome::kError;
      return t;
    }
    const int64_t deadline = t0 + std::chrono::nanoseconds(timeout).count();
    for (;;) {
      bool done = false;
      for (;;) {
        samples[0] = nullptr;
        const dds_return_t n = dds_take(reader, samples, infos, 16, 16);
        if (n <= 0) break;
        for (int i = 0; i < n; ++i) {
          const auto* reply = static_cast<const hilumi_msg_PolicySamples*>(samples[i]);
          if (infos[i].valid_data && reply->header.request_id == sequence &&
              reply->chunks._length == kReplyChunks) {
            done = true;
          }
        }
        dds_return_loan(reader, samples, n);
      }
      const int64_t now = NowNs();
      if (done) {
        t.rtt_ns = now - t0;
        t.outcome = Outcome::kOk;
        return t;
      }
      if (now >= deadline) {
        t.outcome = Outcome::kTimeout;
        return t;
      }
      dds_waitset_wait(ws, nullptr, 0, deadline - now);
    }
  };
  RoundTripResult r = RoundTripLoop(o, once);
  PrintRoundTripCsv("raw", "cyclonedds", f.peer_dds, f.config, o, r);
  return r.ok > 0 ? 0 : 1;
}

// ----------------------------------------------------------- throughput --

Profile ThroughputProfile(const Flags& f) {
  if (f.profile == "bulk") return Bulk();
  Profile p = Sensor();
  if (f.reader_depth > 0) p.reader_depth = f.reader_depth;
  return p;
}

int RunPublisher(const Flags& f) {
  Node node(f);
  const dds_entity_t writer = node.Writer(
      node.Topic(&hilumi_msg_Observation_desc, "hilumi/bench_observation"), ThroughputProfile(f));
  WaitMatched(writer, 20);
  dds_sleepfor(DDS_MSECS(500));
  hilumi_msg_Observation sample;
  ObservationBuffers buffers;
  FillObservation(&sample, &buffers, ImageBytes(f.payload));
  const PublishResult r = PublishLoop(f.duration, f.pub_rate, [&](uint64_t frame) {
    sample.id.frame = frame;
    return dds_write(writer, &sample) == DDS_RETCODE_OK;
  });
  if (f.profile == "bulk") dds_wait_for_acks(writer, DDS_SECS(10));
  PrintPublisherCsv("raw", "cyclonedds", f.config, f.profile, r);
  dds_sleepfor(DDS_MSECS(500));
  return 0;
}

int RunSubscriber(const Flags& f) {
  Node node(f);
  const dds_entity_t reader = node.Reader(
      node.Topic(&hilumi_msg_Observation_desc, "hilumi/bench_observation"), ThroughputProfile(f));
  const dds_entity_t ws = node.WaitsetFor(reader);
  ThroughputCounter counter;
  std::fprintf(stderr, "raw cyclone subscriber ready (domain %u)\n", f.domain);
  std::atomic<bool> done{false};
  std::thread taker([&] {
    void* samples[16] = {nullptr};
    dds_sample_info_t infos[16];
    while (!done.load()) {
      dds_waitset_wait(ws, nullptr, 0, DDS_MSECS(100));
      for (;;) {
        samples[0] = nullptr;
        const dds_return_t n = dds_take(reader, samples, infos, 16, 16);
        if (n <= 0) break;
        for (int i = 0; i < n; ++i) {
          if (!infos[i].valid_data) continue;
          const auto* o = static_cast<const hilumi_msg_Observation*>(samples[i]);
          counter.Record(o->id.frame, o->wrist.data._length + o->third.data._length);
        }
        dds_return_loan(reader, samples, n);
      }
    }
  });
  const auto s = WaitForStreamEnd(counter, 2.0, f.lifetime);
  done.store(true);
  taker.join();
  dds_sample_lost_status_t lost;
  dds_get_sample_lost_status(reader, &lost);
  PrintThroughputCsv("raw", f.peer_dds, "cyclonedds", f.config, f.profile, s, lost.total_count);
  return s.received > 0 ? 0 : 1;
}

}  // namespace
}  // namespace hilumi::bench

int main(int argc, char** argv) {
  using hilumi::bench::Flags;
  Flags f;
  CLI::App app{"raw Cyclone DDS baseline of hilumi_transport_bench"};
  app.add_option("--role", f.role, "requester | replier | pub | sub")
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
  app.add_option("--sockbuf", f.sockbuf, "socket buffer bytes (0 = Cyclone default)");
  app.add_option("--maxmsg", f.maxmsg, "MaxMessageSize bytes (0 = Cyclone default)");
  app.add_option("--whc-high", f.whc_high, "WhcHigh bytes (0 = Cyclone default)");
  app.add_option("--heartbeat-ms", f.heartbeat_ms, "HeartbeatInterval ms (0 = Cyclone default)");
  app.add_flag("--print-config", f.print_config, "print the Cyclone XML and exit");
  CLI11_PARSE(app, argc, argv);
  if (f.print_config) {
    std::printf("%s\n", hilumi::bench::ConfigXml(f).c_str());
    return 0;
  }
  if (f.role.empty()) {
    std::fprintf(stderr, "--role is required\n");
    return 2;
  }
  hilumi::bench::InstallStopHandlers();
  if (f.role == "replier") return hilumi::bench::RunReplier(f);
  if (f.role == "requester") return hilumi::bench::RunRequester(f);
  if (f.role == "pub") return hilumi::bench::RunPublisher(f);
  return hilumi::bench::RunSubscriber(f);
}
