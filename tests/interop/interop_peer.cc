// One side of the cross-vendor test. Two peers, one per vendor, join the same
// domain; each publishes one fully populated sample of every topic type (from
// its own seed) and checks that what it receives from the other is, byte for
// byte, the serialisation of the sample the other built from its seed. Both
// directions are covered because both peers do both. Exit 0 = all identical.
//
//   hilumi_interop_peer --dds fastdds --domain 150 --seed 1 --peer-seed 2
#include <CLI/CLI.hpp>
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "hilumi/transport/participant.h"
#include "hilumi/transport/topics.h"
#include "sample_factory.h"

namespace hilumi::interop {
namespace {

using transport::TopicDef;
namespace topics = transport::topics;

struct Check {
  std::string type;
  size_t bytes = 0;
  std::atomic<bool> received{false};
  std::atomic<bool> mismatch{false};
  std::atomic<bool> own_writer_known{false};
  transport::WriterId own_writer;  // our own samples loop back locally: skip them
  std::function<Status()> publish;
  std::shared_ptr<transport::ReaderCore> reader;
  std::shared_ptr<void> publisher;
};

class Peer {
 public:
  Peer(transport::Participant& p, uint64_t seed, uint64_t peer_seed)
      : participant_(p), seed_(seed), peer_seed_(peer_seed) {}

  template <typename T>
  Status Add(const TopicDef& topic) {
    const size_t index = checks_.size();
    auto check = std::make_unique<Check>();
    check->type = msg::MessageTraits<T>::kShortName;
    // What the other peer will send, and what we send.
    const T expected = Factory(peer_seed_ * 1000 + index).Make<T>();
    const T mine = Factory(seed_ * 1000 + index).Make<T>();
    auto expected_bytes = std::make_shared<std::vector<uint8_t>>(transport::SerializeCdr(expected));
    check->bytes = expected_bytes->size();
    Check* c = check.get();
    transport::ReaderCore::Handlers raw;
    raw.on_sample = [c, expected_bytes, expected](std::span<const uint8_t> bytes,
                                                  const transport::SampleInfo& info) {
      if (!c->own_writer_known || info.writer == c->own_writer) return true;
      T decoded;
      // RTPS pads a serialized payload to a multiple of 4 bytes; XCDR1 has no
      // field for the pad count, so a receiver sees up to 3 zero bytes more.
      // Anything else differing is a mismatch.
      const size_t n = expected_bytes->size();
      const size_t padded = (n + 3) / 4 * 4;
      const bool same_bytes =
          (bytes.size() == n || bytes.size() == padded) &&
          std::equal(expected_bytes->begin(), expected_bytes->end(), bytes.begin()) &&
          std::all_of(bytes.begin() + n, bytes.end(), [](uint8_t b) { return b == 0; });
      const bool same_value =
          transport::DeserializeCdr(bytes, &decoded).ok() && decoded == expected;
      if (!same_bytes || !same_value) {
        c->mismatch = true;
        size_t at = 0;
        while (at < std::min(n, bytes.size()) && bytes[at] == (*expected_bytes)[at]) ++at;
        std::fprintf(stderr, "%s: first difference at byte %zu\n", c->type.c_str(), at);
        std::fprintf(stderr, "%s: got %zu bytes, expected %zu; header %02x%02x%02x%02x\n",
                     c->type.c_str(), bytes.size(), expected_bytes->size(), bytes[0], bytes[1],
                     bytes[2], bytes[3]);
      }
      c->received = true;
      return true;
    };
    HILUMI_ASSIGN_OR_RETURN(
        check->reader, transport::ReaderCore::Create(*participant_.core(),
                                                     transport::SpecFor<T>(topic), std::move(raw)));
    HILUMI_ASSIGN_OR_RETURN(auto pub, participant_.CreatePublisher<T>(topic));
    std::shared_ptr<transport::Publisher<T>> shared(std::move(pub));
    check->own_writer = shared->id();
    check->own_writer_known = true;
    check->publisher = shared;
    check->publish = [shared, mine] { return shared->Publish(mine); };
    checks_.push_back(std::move(check));
    return Status::Ok();
  }

  bool AllReceived() const {
    for (const auto& c : checks_) {
      if (!c->received) return false;
    }
    return true;
  }

  void PublishAll() {
    for (const auto& c : checks_) {
      Status s = c->publish();
      if (!s.ok()) std::fprintf(stderr, "publish %s: %s\n", c->type.c_str(), s.ToString().c_str());
    }
  }

  int Report(const std::string& vendor) const {
    int bad = 0;
    std::printf("%-18s %9s  %s\n", "type", "bytes", ("received by " + vendor).c_str());
    for (const auto& c : checks_) {
      const char* verdict = !c->received ? "MISSING" : c->mismatch ? "MISMATCH" : "identical";
      bad += !c->received || c->mismatch;
      std::printf("%-18s %9zu  %s\n", c->type.c_str(), c->bytes, verdict);
    }
    return bad;
  }

 private:
  transport::Participant& participant_;
  uint64_t seed_;
  uint64_t peer_seed_;
  std::vector<std::unique_ptr<Check>> checks_;
};

// The documented fixture a third-party reader checks (third_party_cyclone_reader.c).
msg::PolicyRequest Fixture() {
  msg::PolicyRequest r;
  r.header().client_id("fixture");
  r.num_samples(10);
  r.chunk_length(20);
  r.prompt("stack the cube Advantage: positive");
  r.observation().id().frame(42);
  r.observation().state().position().x(0.1);
  r.observation().state().position().y(0.2);
  r.observation().state().position().z(0.3);
  r.observation().state().orientation().w(1.0);
  r.observation().state().gripper(0.04);
  std::vector<uint8_t> wrist(60000), third(60000);
  for (unsigned i = 0; i < 60000; ++i) {
    wrist[i] = static_cast<uint8_t>((i * 7) % 256);
    third[i] = static_cast<uint8_t>((i * 13) % 256);
  }
  r.observation().wrist().data(wrist);
  r.observation().third().data(third);
  return r;
}

// Publishes the fixture until a third party acknowledges it on operator_event.
int RunFixture(transport::Participant& participant, int timeout_s) {
  std::atomic<bool> acked{false};
  auto sub = participant.CreateSubscriber<msg::OperatorEvent>(
      topics::kOperatorEvent,
      {.on_sample = [&](const msg::OperatorEvent& e, const transport::SampleInfo&) {
        if (e.message() == "thirdparty-ack") acked = true;
      }});
  auto pub = participant.CreatePublisher<msg::PolicyRequest>(topics::kPolicyRequest);
  if (!sub.ok() || !pub.ok()) return 2;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(timeout_s);
  const msg::PolicyRequest fixture = Fixture();
  while (!acked && std::chrono::steady_clock::now() < deadline) {
    (void)(*pub)->Publish(fixture);
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
  }
  std::printf("hilumi fixture publisher: %s\n",
              acked ? "third party acknowledged (its OperatorEvent decoded)" : "no ack");
  return acked ? 0 : 1;
}

int Run(int argc, char** argv) {
  CLI::App app{"Cross-vendor interop peer: exchanges every hilumi topic type with another peer"};
  std::string vendor_name = "fastdds";
  uint32_t domain = 150;
  uint64_t seed = 1, peer_seed = 2;
  int timeout_s = 60;
  app.add_option("--dds", vendor_name, "fastdds or cyclonedds")->required();
  app.add_option("--domain", domain, "DDS domain id");
  app.add_option("--seed", seed, "seed of the samples this peer sends");
  app.add_option("--peer-seed", peer_seed, "seed of the samples the other peer sends");
  app.add_option("--timeout", timeout_s, "give up after this many seconds");
  bool fixture = false;
  app.add_flag("--fixture", fixture,
               "publish the documented PolicyRequest fixture until a third party acks it");
  CLI11_PARSE(app, argc, argv);

  auto vendor = transport::ParseVendor(vendor_name);
  if (!vendor.ok()) {
    std::fprintf(stderr, "%s\n", vendor.status().ToString().c_str());
    return 2;
  }
  transport::ParticipantOptions options;
  options.vendor = *vendor;
  options.domain_id = domain;
  options.name = "interop-" + vendor_name;
  auto participant = transport::Participant::Create(options);
  if (!participant.ok()) {
    std::fprintf(stderr, "%s\n", participant.status().ToString().c_str());
    return 2;
  }
  if (fixture) return RunFixture(**participant, timeout_s);
  Peer peer(**participant, seed, peer_seed);
  Status s;
  auto add = [&](Status st) {
    if (s.ok()) s = st;
  };
  add(peer.Add<msg::Observation>(topics::kObservation));
  add(peer.Add<msg::HumanAction>(topics::kAction));
  add(peer.Add<msg::PolicyRequest>(topics::kPolicyRequest));
  add(peer.Add<msg::PolicySamples>(topics::kPolicySamples));
  add(peer.Add<msg::AdvantageRequest>(topics::kAdvantageRequest));
  add(peer.Add<msg::AdvantageScore>(topics::kAdvantageScore));
  add(peer.Add<msg::ServerStatus>(topics::kServerStatus));
  add(peer.Add<msg::StationStatus>(topics::kStationStatus));
  add(peer.Add<msg::RoundState>(topics::kRoundState));
  add(peer.Add<msg::ModelVersion>(topics::kModelVersion));
  add(peer.Add<msg::LeaseRequest>(topics::kLeaseRequest));
  add(peer.Add<msg::LeaseGrant>(topics::kLeaseGrant));
  add(peer.Add<msg::LeaseReturn>(topics::kLeaseReturn));
  add(peer.Add<msg::SegmentManifest>(topics::kSegmentManifest));
  add(peer.Add<msg::SegmentChunk>(topics::kSegmentChunk));
  add(peer.Add<msg::SegmentAck>(topics::kSegmentAck));
  add(peer.Add<msg::AdminCommand>(topics::kAdminCommand));
  add(peer.Add<msg::AdminReply>(topics::kAdminReply));
  add(peer.Add<msg::OperatorEvent>(topics::kOperatorEvent));
  if (!s.ok()) {
    std::fprintf(stderr, "%s\n", s.ToString().c_str());
    return 2;
  }

  // "I have everything" handshake on a side topic, so neither peer leaves
  // while the other still waits for its samples.
  std::atomic<bool> peer_done{false};
  const std::string done_text = "done:" + std::to_string(peer_seed);
  auto done_sub =
      (*participant)
          ->CreateSubscriber<msg::OperatorEvent>(
              {"test/interop_done", transport::QosProfile::kEvent},
              {.on_sample = [&](const msg::OperatorEvent& e, const transport::SampleInfo&) {
                if (e.message() == done_text) peer_done = true;
              }});
  auto done_pub = (*participant)
                      ->CreatePublisher<msg::OperatorEvent>(
                          {"test/interop_done", transport::QosProfile::kEvent});
  if (!done_sub.ok() || !done_pub.ok()) return 2;
  msg::OperatorEvent done;
  done.message("done:" + std::to_string(seed));

  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(timeout_s);
  while (std::chrono::steady_clock::now() < deadline) {
    const bool complete = peer.AllReceived();
    if (!peer_done) peer.PublishAll();
    if (complete) (void)(*done_pub)->Publish(done);
    if (complete && peer_done) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(250));
  }
  // Linger so the other side sees our "done" too.
  for (int i = 0; i < 5 && peer.AllReceived(); ++i) {
    (void)(*done_pub)->Publish(done);
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
  }
  const int bad = peer.Report(vendor_name);
  if (!peer.AllReceived()) std::fprintf(stderr, "timed out after %d s\n", timeout_s);
  std::printf("%s: %d of 18 topic types not identical\n", vendor_name.c_str(), bad);
  return bad == 0 ? 0 : 1;
}

}  // namespace
}  // namespace hilumi::interop

int main(int argc, char** argv) { return hilumi::interop::Run(argc, argv); }
