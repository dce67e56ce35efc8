// hilumi_transport_bench: hilumi's transport measured end to end, one role
// per process (docs/performance.md; tests/bench/run_transport_bench.sh runs
// the whole comparison).
//
//   round trip:  --role replier   --dds cyclonedds --domain 221 &
//                --role requester --dds fastdds    --domain 221 --payload raw224 --rate max
//   throughput:  --role sub --dds fastdds --profile bulk --domain 222 &
//                --role pub --dds fastdds --profile bulk --domain 222 --duration 10
//
// The requester uses Requester<PolicyRequest, PolicySamples>::Call() from
// main() and prints one CSV line (bench_util.h); the replier answers every
// request with a 10 x 20 PolicySamples from its handler. --shm, --sockbuf and
// --vendor-config build the ParticipantOptions differently, for what-ifs.
#include <CLI/CLI.hpp>
#include <cstdio>
#include <string>

#include "bench_payload.h"
#include "bench_util.h"
#include "hilumi/transport/participant.h"
#include "hilumi/transport/request_reply.h"
#include "hilumi/transport/topics.h"

namespace hilumi::bench {
namespace {

namespace tr = hilumi::transport;
using PolicyRequester = tr::Requester<msg::PolicyRequest, msg::PolicySamples>;
using PolicyReplier = tr::Replier<msg::PolicyRequest, msg::PolicySamples>;

constexpr const char* kServerId = "bench-server";

struct Flags {
  std::string role, dds = "fastdds", peer_dds, payload = "jpeg20k", rate = "max";
  std::string profile = "sensor", config = "default", vendor_config;
  int count = 2000, warmup = 20, timeout_ms = 2000, executor_threads = 1;
  uint32_t domain = 220;  // the benchmarks keep to domains 220..232
  int64_t sockbuf = -1;   // -1 = hilumi's default (ParticipantOptions)
  bool shm = false;
  double max_seconds = 60, duration = 10, lifetime = 600, pub_rate = 0;
};

tr::TopicDef ThroughputTopic(const std::string& profile) {
  if (profile == "sensor") return {"hilumi/bench_observation", tr::QosProfile::kSensorStream};
  if (profile == "bulk") return {"hilumi/bench_observation", tr::QosProfile::kBulk};
  std::fprintf(stderr, "--profile must be sensor or bulk, got '%s'\n", profile.c_str());
  std::exit(2);
}

std::unique_ptr<tr::Participant> Join(const Flags& f) {
  auto vendor = tr::ParseVendor(f.dds);
  if (!vendor.ok()) {
    std::fprintf(stderr, "%s\n", vendor.status().ToString().c_str());
    std::exit(2);
  }
  tr::ParticipantOptions o;
  o.vendor = *vendor;
  o.domain_id = f.domain;
  o.name = "bench-" + f.role;
  o.shared_memory = f.shm;
  if (f.sockbuf >= 0) o.socket_buffer_bytes = static_cast<uint32_t>(f.sockbuf);
  o.vendor_config = f.vendor_config;
  o.executor_threads = f.executor_threads;
  auto p = tr::Participant::Create(o);
  if (!p.ok()) {
    std::fprintf(stderr, "participant: %s\n", p.status().ToString().c_str());
    std::exit(1);
  }
  return std::move(p).value();
}

int RunReplier(const Flags& f) {
  auto participant = Join(f);
  const msg::PolicySamples reply = MakePolicySamples();
  std::atomic<uint64_t> send_errors{0};
  std::string first_error;
  std::mutex error_mutex;
  auto replier = PolicyReplier::Create(
      *participant, {kServerId, tr::topics::kPolicyRequest, tr::topics::kPolicySamples},
      [&](const msg::PolicyRequest&, tr::ReplyHandle<msg::PolicySamples> handle) {
        Status s = handle.Send(reply);  // a copy: Send takes the reply by value
        if (!s.ok()) {
          send_errors.fetch_add(1);
          std::lock_guard<std::mutex> lock(error_mutex);
          if (first_error.empty()) first_error = s.ToString();
        }
      });
  if (!replier.ok()) {
    std::fprintf(stderr, "replier: %s\n", replier.status().ToString().c_str());
    return 1;
  }
  std::fprintf(stderr, "replier ready (%s, domain %u)\n", f.dds.c_str(), f.domain);
  WaitForStop(f.lifetime);
  const tr::ReplierStats s = (*replier)->stats();
  std::fprintf(stderr,
               "replier %s: accepted %llu replies %llu expired %llu rejected_full %llu invalid "
               "%llu late_suppressed %llu send_errors %llu%s%s\n",
               f.dds.c_str(), (unsigned long long)s.accepted, (unsigned long long)s.replies,
               (unsigned long long)s.expired, (unsigned long long)s.rejected_full,
               (unsigned long long)s.invalid, (unsigned long long)s.late_suppressed,
               (unsigned long long)send_errors.load(),
               first_error.empty() ? "" : " first: ", first_error.c_str());
  return 0;
}

int RunRequester(const Flags& f) {
  auto participant = Join(f);
  auto requester = PolicyRequester::Create(
      *participant, {"bench-client", tr::topics::kPolicyRequest, tr::topics::kPolicySamples});
  if (!requester.ok()) {
    std::fprintf(stderr, "requester: %s\n", requester.status().ToString().c_str());
    return 1;
  }
  if (!(*requester)->WaitForServer(kServerId, std::chrono::seconds(20))) {
    std::fprintf(stderr, "requester: server '%s' not matched within 20 s\n", kServerId);
  }
  const msg::PolicyRequest request = MakePolicyRequest(ImageBytes(f.payload));
  RoundTripOptions o;
  o.payload = f.payload;
  o.rate_hz = f.rate == "max" ? 0 : std::stod(f.rate);
  o.count = f.count;
  o.warmup = f.warmup;
  o.max_seconds = f.max_seconds;
  o.timeout_ms = f.timeout_ms;
  std::string first_error;
  int64_t copy_ns = 0, copies = 0;
  auto once = [&](uint64_t sequence, std::chrono::milliseconds timeout) {
    // Call() takes the request by value: the copy is made here, outside the
    // timed part (a station moves a fresh observation in instead).
    const int64_t c0 = NowNs();
    msg::PolicyRequest copy = request;
    copy_ns += NowNs() - c0;
    ++copies;
    copy.observation().id().frame(sequence);
    const int64_t t0 = NowNs();
    Result<msg::PolicySamples> reply = (*requester)->Call(std::move(copy), kServerId, timeout);
    const int64_t t1 = NowNs();
    Trip t;
    t.rtt_ns = t1 - t0;
    if (reply.ok()) {
      t.outcome = reply->chunks().size() == kReplyChunks ? Outcome::kOk : Outcome::kError;
    } else {
      t.outcome = reply.status().code() == StatusCode::kDeadlineExceeded ? Outcome::kTimeout
                                                                         : Outcome::kError;
      if (first_error.empty()) first_error = reply.status().ToString();
    }
    return t;
  };
  RoundTripResult r = RoundTripLoop(o, once);
  PrintRoundTripCsv("hilumi", f.dds, f.peer_dds, f.config, o, r);
  const auto rs = (*requester)->router_stats();
  std::fprintf(stderr, "requester %s: late %llu stale %llu, request copy %.1f us (untimed)%s%s\n",
               f.dds.c_str(), (unsigned long long)rs.late, (unsigned long long)rs.stale,
               copies > 0 ? static_cast<double>(copy_ns) / static_cast<double>(copies) / 1e3 : 0.0,
               first_error.empty() ? "" : " first error: ", first_error.c_str());
  return r.ok > 0 ? 0 : 1;
}

int RunPublisher(const Flags& f) {
  auto participant = Join(f);
  auto pub = participant->CreatePublisher<msg::Observation>(ThroughputTopic(f.profile));
  if (!pub.ok()) {
    std::fprintf(stderr, "publisher: %s\n", pub.status().ToString().c_str());
    return 1;
  }
  const auto match_end = Clock::now() + std::chrono::seconds(20);
  while ((*pub)->MatchedReaders() == 0 && Clock::now() < match_end) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  // The reader must discover this writer too before it accepts data.
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  msg::Observation sample = MakeObservation(ImageBytes(f.payload));
  std::string first_error;
  const PublishResult r = PublishLoop(f.duration, f.pub_rate, [&](uint64_t frame) {
    sample.id().frame(frame);
    Status s = (*pub)->Publish(sample);
    if (!s.ok() && first_error.empty()) first_error = s.ToString();
    return s.ok();
  });
  if (f.profile == "bulk") (void)(*pub)->WaitForAcknowledgments(std::chrono::seconds(10));
  PrintPublisherCsv("hilumi", f.dds, f.config, f.profile, r);
  if (!first_error.empty())
    std::fprintf(stderr, "publisher: first error: %s\n", first_error.c_str());
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  return 0;
}

int RunSubscriber(const Flags& f) {
  auto participant = Join(f);
  ThroughputCounter counter;
  tr::SubscriberCallbacks<msg::Observation> callbacks;
  callbacks.on_sample = [&](const msg::Observation& o, const tr::SampleInfo&) {
    counter.Record(o.id().frame(), o.wrist().data().size() + o.third().data().size());
  };
  auto sub = participant->CreateSubscriber<msg::Observation>(ThroughputTopic(f.profile), callbacks);
  if (!sub.ok()) {
    std::fprintf(stderr, "subscriber: %s\n", sub.status().ToString().c_str());
    return 1;
  }
  std::fprintf(stderr, "subscriber ready (%s, domain %u)\n", f.dds.c_str(), f.domain);
  const auto s = WaitForStreamEnd(counter, 2.0, f.lifetime);
  const tr::ReaderStats rs = (*sub)->stats();
  PrintThroughputCsv("hilumi", f.peer_dds, f.dds, f.config, f.profile, s,
                     rs.middleware_lost + rs.middleware_rejected);
  return s.received > 0 ? 0 : 1;
}

}  // namespace
}  // namespace hilumi::bench

int main(int argc, char** argv) {
  using hilumi::bench::Flags;
  Flags f;
  CLI::App app{"hilumi transport benchmark (one role per process)"};
  app.add_option("--role", f.role, "requester | replier | pub | sub")
      ->required()
      ->check(CLI::IsMember({"requester", "replier", "pub", "sub"}));
  app.add_option("--dds", f.dds, "fastdds | cyclonedds")
      ->check(CLI::IsMember({"fastdds", "cyclonedds"}));
  app.add_option("--peer-dds", f.peer_dds, "the other process's vendor (a label in the CSV)");
  app.add_option("--payload", f.payload, "jpeg20k | raw224 (two images per sample)")
      ->check(CLI::IsMember({"jpeg20k", "raw224"}));
  app.add_option("--rate", f.rate, "requests per second (e.g. 30) or max (back-to-back)");
  app.add_option("--count", f.count, "measured round trips");
  app.add_option("--warmup", f.warmup, "round trips before measuring");
  app.add_option("--max-seconds", f.max_seconds, "stop measuring after this long");
  app.add_option("--timeout-ms", f.timeout_ms, "deadline of one round trip");
  app.add_option("--domain", f.domain, "DDS domain id");
  app.add_option("--profile", f.profile, "throughput QoS profile: sensor | bulk")
      ->check(CLI::IsMember({"sensor", "bulk"}));
  app.add_option("--duration", f.duration, "publisher: seconds to publish");
  app.add_option("--pub-rate", f.pub_rate, "publisher: samples per second (0 = back-to-back)");
  app.add_option("--lifetime", f.lifetime, "replier/subscriber: exit after this long at most");
  app.add_option("--config", f.config, "a label for the CSV (what-if name)");
  app.add_flag("--shm", f.shm, "ParticipantOptions::shared_memory = true (Fast DDS)");
  app.add_option("--sockbuf", f.sockbuf,
                 "ParticipantOptions::socket_buffer_bytes (0 = OS default)");
  app.add_option("--vendor-config", f.vendor_config,
                 "ParticipantOptions::vendor_config (XML file)");
  app.add_option("--executor-threads", f.executor_threads, "ParticipantOptions::executor_threads");
  CLI11_PARSE(app, argc, argv);
  if (f.rate != "max" && !(std::stod(f.rate) > 0)) {
    std::fprintf(stderr, "--rate must be > 0 or max\n");
    return 2;
  }
  hilumi::bench::InstallStopHandlers();
  if (f.role == "replier") return hilumi::bench::RunReplier(f);
  if (f.role == "requester") return hilumi::bench::RunRequester(f);
  if (f.role == "pub") return hilumi::bench::RunPublisher(f);
  return hilumi::bench::RunSubscriber(f);
}
