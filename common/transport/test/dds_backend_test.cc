// The same behaviours as inproc_test, on the real vendors inside one process.
// Each test uses its own DDS domain so parallel ctest runs never cross-talk.
#include <gtest/gtest.h>

#include <atomic>
#include <mutex>
#include <ostream>
#include <string>

#include "hilumi/transport/participant.h"
#include "hilumi/transport/request_reply.h"
#include "hilumi/transport/topics.h"
#include "test_util.h"

namespace hilumi::transport {
namespace {

using testing::WaitFor;
using namespace std::chrono_literals;

struct Case {
  Vendor writer_vendor;
  Vendor reader_vendor;
  uint32_t domain;
};

// Readable parameter in ctest names instead of "12-byte object <...>".
void PrintTo(const Case& c, std::ostream* os) {
  *os << VendorName(c.writer_vendor) << "->" << VendorName(c.reader_vendor) << " domain "
      << c.domain;
}

std::string CaseName(const ::testing::TestParamInfo<Case>& info) {
  return std::string(VendorName(info.param.writer_vendor)) + "_to_" +
         std::string(VendorName(info.param.reader_vendor));
}

class DdsBackendTest : public ::testing::TestWithParam<Case> {
 protected:
  std::unique_ptr<Participant> Join(Vendor vendor, uint32_t domain_offset = 0) {
    ParticipantOptions o;
    o.vendor = vendor;
    o.domain_id = GetParam().domain + domain_offset;
    auto p = Participant::Create(o);
    EXPECT_TRUE(p.ok()) << p.status().ToString();
    return std::move(p).value();
  }
};

TEST_P(DdsBackendTest, LargeObservationArrivesIntact) {
  auto writer_side = Join(GetParam().writer_vendor);
  auto reader_side = Join(GetParam().reader_vendor);
  std::mutex mu;
  std::vector<msg::Observation> got;
  auto sub = reader_side->CreateSubscriber<msg::Observation>(
      {"test/observation", QosProfile::kEvent},
      {.on_sample = [&](const msg::Observation& o, const SampleInfo&) {
        std::lock_guard<std::mutex> lock(mu);
        got.push_back(o);
      }});
  ASSERT_TRUE(sub.ok()) << sub.status().ToString();
  auto pub =
      writer_side->CreatePublisher<msg::Observation>({"test/observation", QosProfile::kEvent});
  ASSERT_TRUE(pub.ok()) << pub.status().ToString();
  ASSERT_TRUE(WaitFor([&] { return (*pub)->MatchedReaders() == 1; }));

  msg::Observation o;
  o.id().station("st-1");
  o.wrist().data(std::vector<uint8_t>(60000, 0x5a));
  o.third().data(std::vector<uint8_t>(60000, 0xa5));
  ASSERT_TRUE((*pub)->Publish(o).ok());
  ASSERT_TRUE(WaitFor([&] {
    std::lock_guard<std::mutex> lock(mu);
    return !got.empty();
  }));
  std::lock_guard<std::mutex> lock(mu);
  EXPECT_EQ(got[0], o);
}

TEST_P(DdsBackendTest, LateJoinerGetsTransientLocalState) {
  auto writer_side = Join(GetParam().writer_vendor, 1);
  auto pub = writer_side->CreatePublisher<msg::RoundState>(topics::kRoundState);
  ASSERT_TRUE(pub.ok());
  msg::RoundState r;
  r.round(7);
  ASSERT_TRUE((*pub)->Publish(r).ok());
  auto reader_side = Join(GetParam().reader_vendor, 1);
  std::atomic<uint32_t> seen{0};
  auto sub = reader_side->CreateSubscriber<msg::RoundState>(
      topics::kRoundState,
      {.on_sample = [&](const msg::RoundState& s, const SampleInfo&) { seen = s.round(); }});
  ASSERT_TRUE(sub.ok());
  EXPECT_TRUE(WaitFor([&] { return seen.load() == 7; }));
}

// A server or station that goes away takes its participant with it; that is
// what readers must notice. (A Fast DDS reader does not notice a Cyclone
// writer deleted inside a live participant: docs/topics.md, known gaps.)
TEST_P(DdsBackendTest, WriterOfDeletedParticipantIsReportedLost) {
  auto writer_side = Join(GetParam().writer_vendor, 2);
  auto reader_side = Join(GetParam().reader_vendor, 2);
  std::atomic<int> alive{0}, lost{0};
  auto sub = reader_side->CreateSubscriber<msg::ServerStatus>(
      topics::kServerStatus, {.on_writer_alive = [&](const WriterId&) { ++alive; },
                              .on_writer_lost = [&](const WriterId&) { ++lost; }});
  ASSERT_TRUE(sub.ok());
  auto pub = writer_side->CreatePublisher<msg::ServerStatus>(topics::kServerStatus);
  ASSERT_TRUE(pub.ok());
  ASSERT_TRUE(WaitFor([&] { return alive.load() == 1; }));
  pub->reset();
  writer_side.reset();
  EXPECT_TRUE(WaitFor([&] { return lost.load() == 1; }, 5s));
}

TEST_P(DdsBackendTest, RequestReplyAcrossParticipants) {
  auto server_side = Join(GetParam().writer_vendor, 3);
  auto client_side = Join(GetParam().reader_vendor, 3);
  using Req = Requester<msg::AdvantageRequest, msg::AdvantageScore>;
  using Rep = Replier<msg::AdvantageRequest, msg::AdvantageScore>;
  auto server =
      Rep::Create(*server_side, {"srv", topics::kAdvantageRequest, topics::kAdvantageScore},
                  [](const msg::AdvantageRequest& req, Rep::ReplyFn reply) {
                    msg::AdvantageScore s;
                    s.advantage(0.01 * req.horizon_k());
                    (void)reply(s);
                  });
  ASSERT_TRUE(server.ok()) << server.status().ToString();
  auto client =
      Req::Create(*client_side, {"st-1", topics::kAdvantageRequest, topics::kAdvantageScore});
  ASSERT_TRUE(client.ok());
  ASSERT_TRUE((*client)->WaitForRepliers(10s));
  msg::AdvantageRequest req;
  req.horizon_k(50);
  auto reply = (*client)->Call(req, "srv", 5s);
  ASSERT_TRUE(reply.ok()) << reply.status().ToString();
  EXPECT_DOUBLE_EQ(reply->advantage(), 0.5);
}

INSTANTIATE_TEST_SUITE_P(Vendors, DdsBackendTest,
                         ::testing::Values(Case{Vendor::kFastDds, Vendor::kFastDds, 110},
                                           Case{Vendor::kCycloneDds, Vendor::kCycloneDds, 115},
                                           Case{Vendor::kFastDds, Vendor::kCycloneDds, 120},
                                           Case{Vendor::kCycloneDds, Vendor::kFastDds, 125}),
                         CaseName);

}  // namespace
}  // namespace hilumi::transport
