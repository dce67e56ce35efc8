// Vendor-specific behaviour of the two DDS backends (the behaviours every
// transport shares are in behaviour_test.cc). Domains 130..139.
#include <dirent.h>
#include <gtest/gtest.h>

#include <atomic>
#include <string>
#include <vector>

#include "hilumi/transport/participant.h"
#include "hilumi/transport/request_reply.h"
#include "hilumi/transport/topics.h"
#include "test_util.h"

namespace hilumi::transport {
namespace {

using namespace std::chrono_literals;
using testing::WaitFor;

// Threads of this process now.
size_t ThreadCount() {
  size_t n = 0;
  DIR* dir = opendir("/proc/self/task");
  if (dir == nullptr) return 0;
  while (dirent* e = readdir(dir)) n += e->d_name[0] != '.';
  closedir(dir);
  return n;
}

std::unique_ptr<Participant> Join(Vendor vendor, uint32_t domain, const std::string& name = "t") {
  ParticipantOptions o;
  o.vendor = vendor;
  o.domain_id = domain;
  o.name = name;
  auto p = Participant::Create(o);
  EXPECT_TRUE(p.ok()) << p.status().ToString();
  return p.ok() ? std::move(p).value() : nullptr;
}

class VendorTest : public ::testing::TestWithParam<std::pair<Vendor, uint32_t>> {};

// Hundreds of simulated stations in one process share one participant: the
// number of threads must not grow with the number of endpoints.
TEST_P(VendorTest, TwoHundredFiftySixRequestersAndSubscribersAddNoThreads) {
  using PolicyRequester = Requester<msg::PolicyRequest, msg::PolicySamples>;
  auto p = Join(GetParam().first, GetParam().second);
  std::vector<std::unique_ptr<PolicyRequester>> requesters;
  std::vector<std::unique_ptr<Subscriber<msg::Observation>>> subscribers;
  auto add_one = [&](int i) {
    auto r = PolicyRequester::Create(
        *p, {"st-" + std::to_string(i), topics::kPolicyRequest, topics::kPolicySamples});
    ASSERT_TRUE(r.ok()) << r.status().ToString();
    requesters.push_back(std::move(r).value());
    auto s = p->CreateSubscriber<msg::Observation>(
        SpecFor<msg::Observation>(topics::kObservation, {"station-" + std::to_string(i)}), {});
    ASSERT_TRUE(s.ok()) << s.status().ToString();
    subscribers.push_back(std::move(s).value());
  };
  add_one(0);
  // One request in flight per requester, each with its own deadline timer.
  std::atomic<int> answered{0};
  requesters[0]->Send(msg::PolicyRequest(), "nobody", 30s,
                      [&](Result<msg::PolicySamples>) { ++answered; });
  const size_t baseline = ThreadCount();
  for (int i = 1; i < 256; ++i) {
    add_one(i);
    requesters.back()->Send(msg::PolicyRequest(), "nobody", 30s,
                            [&](Result<msg::PolicySamples>) { ++answered; });
  }
  const size_t after = ThreadCount();
  RecordProperty("threads_baseline", static_cast<int>(baseline));
  RecordProperty("threads_after", static_cast<int>(after));
  EXPECT_LE(after, baseline + 2) << "baseline " << baseline << ", after 256 of each " << after;
  requesters.clear();  // each pending request is called back once, on this thread
  EXPECT_EQ(answered.load(), 256);
}

INSTANTIATE_TEST_SUITE_P(Vendors, VendorTest,
                         ::testing::Values(std::make_pair(Vendor::kFastDds, 130u),
                                           std::make_pair(Vendor::kCycloneDds, 131u)),
                         [](const ::testing::TestParamInfo<std::pair<Vendor, uint32_t>>& p) {
                           return std::string(VendorName(p.param.first));
                         });

// Cyclone fixes the configuration of a domain per process when it opens it;
// a second participant asking for another one must hear so, not silently get
// the first one's.
TEST(CycloneBackendTest, SecondConfigurationOfAnOpenDomainIsRefused) {
  auto first = Join(Vendor::kCycloneDds, 132);
  ASSERT_NE(first, nullptr);
  ParticipantOptions other;
  other.vendor = Vendor::kCycloneDds;
  other.domain_id = 132;
  other.socket_buffer_bytes = 1u << 20;
  auto second = Participant::Create(other);
  EXPECT_EQ(second.status().code(), StatusCode::kFailedPrecondition);
  EXPECT_NE(second.status().message().find("already open"), std::string::npos);
  // The same options share the open domain.
  EXPECT_NE(Join(Vendor::kCycloneDds, 132), nullptr);
}

// Raw sertypes are shared by type name only: two topics of two types on one
// participant each deliver their own type.
TEST(CycloneBackendTest, TopicsOfDifferentTypesKeepTheirOwnType) {
  auto p = Join(Vendor::kCycloneDds, 133);
  std::atomic<int> events{0}, states{0};
  auto s1 = p->CreateSubscriber<msg::OperatorEvent>(
      {"test/a", QosProfile::kEvent},
      {.on_sample = [&](const msg::OperatorEvent&, const SampleInfo&) { ++events; }});
  auto s2 = p->CreateSubscriber<msg::RoundState>(
      {"test/b", QosProfile::kEvent},
      {.on_sample = [&](const msg::RoundState&, const SampleInfo&) { ++states; }});
  ASSERT_TRUE(s1.ok() && s2.ok());
  auto p1 = p->CreatePublisher<msg::OperatorEvent>({"test/a", QosProfile::kEvent});
  auto p2 = p->CreatePublisher<msg::RoundState>({"test/b", QosProfile::kEvent});
  ASSERT_TRUE(p1.ok() && p2.ok());
  ASSERT_TRUE(
      WaitFor([&] { return (*p1)->MatchedReaders() == 1 && (*p2)->MatchedReaders() == 1; }));
  ASSERT_TRUE((*p1)->Publish(msg::OperatorEvent()).ok());
  ASSERT_TRUE((*p2)->Publish(msg::RoundState()).ok());
  ASSERT_TRUE(WaitFor([&] { return events.load() == 1 && states.load() == 1; }));
  EXPECT_EQ((*s1)->invalid_samples() + (*s2)->invalid_samples(), 0u);
  // A topic name cannot change its type.
  auto clash = p->CreatePublisher<msg::RoundState>({"test/a", QosProfile::kEvent});
  EXPECT_EQ(clash.status().code(), StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace hilumi::transport
