#include "hilumi/transport/inproc.h"

#include <gtest/gtest.h>

#include <atomic>
#include <mutex>
#include <vector>

#include "hilumi/transport/participant.h"
#include "hilumi/transport/topics.h"
#include "test_util.h"

namespace hilumi::transport {
namespace {

using testing::WaitFor;

class InProcessTest : public ::testing::Test {
 protected:
  std::unique_ptr<Participant> Join() {
    ParticipantOptions o;
    o.vendor = Vendor::kInProcess;
    o.bus = bus_;
    auto p = Participant::Create(o);
    EXPECT_TRUE(p.ok()) << p.status().ToString();
    return std::move(p).value();
  }
  std::shared_ptr<InProcessBus> bus_ = std::make_shared<InProcessBus>();
};

msg::OperatorEvent Event(const std::string& text) {
  msg::OperatorEvent e;
  e.message(text);
  return e;
}

TEST_F(InProcessTest, DeliversToMatchingSubscribers) {
  auto a = Join(), b = Join();
  std::mutex mu;
  std::vector<std::string> got;
  auto sub = b->CreateSubscriber<msg::OperatorEvent>(
      topics::kOperatorEvent, {.on_sample = [&](const msg::OperatorEvent& e, const SampleInfo&) {
        std::lock_guard<std::mutex> lock(mu);
        got.push_back(e.message());
      }});
  ASSERT_TRUE(sub.ok());
  auto pub = a->CreatePublisher<msg::OperatorEvent>(topics::kOperatorEvent);
  ASSERT_TRUE(pub.ok());
  EXPECT_EQ((*pub)->MatchedReaders(), 1u);
  ASSERT_TRUE((*pub)->Publish(Event("one")).ok());
  ASSERT_TRUE((*pub)->Publish(Event("two")).ok());
  bus_->Drain();
  std::lock_guard<std::mutex> lock(mu);
  EXPECT_EQ(got, (std::vector<std::string>{"one", "two"}));
}

TEST_F(InProcessTest, DifferentTopicOrTypeDoesNotMatch) {
  auto p = Join();
  std::atomic<int> got{0};
  auto sub = p->CreateSubscriber<msg::OperatorEvent>(
      {"hilumi/other", QosProfile::kEvent},
      {.on_sample = [&](const msg::OperatorEvent&, const SampleInfo&) { ++got; }});
  auto pub = p->CreatePublisher<msg::OperatorEvent>(topics::kOperatorEvent);
  EXPECT_EQ((*pub)->MatchedReaders(), 0u);
  ASSERT_TRUE((*pub)->Publish(Event("x")).ok());
  bus_->Drain();
  EXPECT_EQ(got.load(), 0);
}

TEST_F(InProcessTest, TransientLocalReplaysLastSampleToLateJoiner) {
  auto p = Join();
  auto pub = p->CreatePublisher<msg::RoundState>(topics::kRoundState);
  msg::RoundState r;
  r.round(3);
  ASSERT_TRUE((*pub)->Publish(r).ok());
  std::atomic<uint32_t> seen{0};
  auto sub = p->CreateSubscriber<msg::RoundState>(
      topics::kRoundState,
      {.on_sample = [&](const msg::RoundState& s, const SampleInfo&) { seen = s.round(); }});
  bus_->Drain();
  EXPECT_EQ(seen.load(), 3u);
}

TEST_F(InProcessTest, DestroyedWriterIsReportedLost) {
  auto p = Join();
  std::atomic<int> alive{0}, lost{0};
  auto sub = p->CreateSubscriber<msg::ServerStatus>(
      topics::kServerStatus, {.on_writer_alive = [&](const WriterId&) { ++alive; },
                              .on_writer_lost = [&](const WriterId&) { ++lost; }});
  {
    auto pub = p->CreatePublisher<msg::ServerStatus>(topics::kServerStatus);
    bus_->Drain();
    EXPECT_EQ(alive.load(), 1);
  }
  bus_->Drain();
  EXPECT_EQ(lost.load(), 1);
}

TEST_F(InProcessTest, UndecodableSampleGoesToOnInvalid) {
  auto p = Join();
  std::atomic<int> good{0}, bad{0};
  auto sub = p->CreateSubscriber<msg::OperatorEvent>(
      topics::kOperatorEvent,
      {.on_sample = [&](const msg::OperatorEvent&, const SampleInfo&) { ++good; },
       .on_invalid = [&](const Status&, const SampleInfo&) { ++bad; }});
  // A foreign writer of the same topic and type name that sends garbage.
  auto raw = p->backend().CreateWriter(
      {topics::kOperatorEvent.name, "hilumi::msg::OperatorEvent", topics::kOperatorEvent.qos});
  ASSERT_TRUE(raw.ok());
  const std::vector<uint8_t> garbage = {0, 1, 0, 0, 0xff, 0xff, 0xff, 0x7f};
  ASSERT_TRUE((*raw)->Write(garbage).ok());
  bus_->Drain();
  EXPECT_EQ(good.load(), 0);
  EXPECT_EQ(bad.load(), 1);
  EXPECT_EQ((*sub)->invalid_samples(), 1u);
}

TEST(ParticipantOptionsTest, RejectsBadOptionsWithClearErrors) {
  ParticipantOptions o;
  o.domain_id = 500;
  EXPECT_NE(Participant::Create(o).status().message().find("domain id 500"), std::string::npos);
  o.domain_id = 1;
  o.interfaces = {"localhost"};
  EXPECT_NE(Participant::Create(o).status().message().find("'localhost'"), std::string::npos);
  o.interfaces = {"127.0.0.1"};
  o.peers = {};
  EXPECT_EQ(Participant::Create(o).status().code(), StatusCode::kInvalidArgument);
  o.peers = {"127.0.0.1"};
  o.vendor = Vendor::kInProcess;
  EXPECT_EQ(Participant::Create(o).status().code(), StatusCode::kInvalidArgument);
}

TEST(ParseVendorTest, KnowsBothVendors) {
  EXPECT_EQ(*ParseVendor("fastdds"), Vendor::kFastDds);
  EXPECT_EQ(*ParseVendor("cyclonedds"), Vendor::kCycloneDds);
  EXPECT_NE(ParseVendor("opendds").status().message().find("'opendds'"), std::string::npos);
}

}  // namespace
}  // namespace hilumi::transport
