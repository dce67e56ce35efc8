// Behaviour that only the in-process fake has to get right by itself (the
// shared behaviours are in behaviour_test.cc), and option validation.
#include "hilumi/transport/inproc.h"

#include <gtest/gtest.h>

#include <atomic>
#include <future>
#include <mutex>
#include <thread>
#include <vector>

#include "hilumi/transport/participant.h"
#include "hilumi/transport/request_reply.h"
#include "hilumi/transport/topics.h"
#include "test_util.h"

namespace hilumi::transport {
namespace {

using namespace std::chrono_literals;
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

TEST_F(InProcessTest, DifferentTopicTypeOrPartitionDoesNotMatch) {
  auto p = Join();
  std::atomic<int> got{0};
  auto on_sample = [&](const msg::OperatorEvent&, const SampleInfo&) { ++got; };
  auto other_topic = p->CreateSubscriber<msg::OperatorEvent>({"hilumi/other", QosProfile::kEvent},
                                                             {.on_sample = on_sample});
  auto other_partition = p->CreateSubscriber<msg::OperatorEvent>(
      SpecFor<msg::OperatorEvent>(topics::kOperatorEvent, {"elsewhere"}), {.on_sample = on_sample});
  ASSERT_TRUE(other_topic.ok() && other_partition.ok());
  auto pub = p->CreatePublisher<msg::OperatorEvent>(
      SpecFor<msg::OperatorEvent>(topics::kOperatorEvent, {"here"}));
  ASSERT_TRUE(pub.ok());
  EXPECT_EQ((*pub)->MatchedReaders(), 0u);
  ASSERT_TRUE((*pub)->Publish(Event("x")).ok());
  std::this_thread::sleep_for(50ms);
  EXPECT_EQ(got.load(), 0);
}

TEST_F(InProcessTest, SharedPartitionMatchesAmongSeveral) {
  auto p = Join();
  std::atomic<int> got{0};
  auto sub = p->CreateSubscriber<msg::OperatorEvent>(
      SpecFor<msg::OperatorEvent>(topics::kOperatorEvent, {"a", "b"}),
      {.on_sample = [&](const msg::OperatorEvent&, const SampleInfo&) { ++got; }});
  ASSERT_TRUE(sub.ok());
  auto pub = p->CreatePublisher<msg::OperatorEvent>(
      SpecFor<msg::OperatorEvent>(topics::kOperatorEvent, {"b"}));
  ASSERT_TRUE(pub.ok());
  EXPECT_EQ((*pub)->MatchedReaders(), 1u);
  ASSERT_TRUE((*pub)->Publish(Event("x")).ok());
  EXPECT_TRUE(WaitFor([&] { return got.load() == 1; }));
}

// A KEEP_LAST reader history that overflows keeps the newest samples.
TEST_F(InProcessTest, KeepLastHistoryDropsTheOldest) {
  auto p = Join();
  std::promise<void> release;
  std::shared_future<void> gate = release.get_future().share();
  p->executor().Post([gate] { gate.wait(); });  // nothing is taken meanwhile
  std::mutex mu;
  std::vector<uint64_t> frames;
  auto sub = p->CreateSubscriber<msg::Observation>(
      topics::kObservation, {.on_sample = [&](const msg::Observation& o, const SampleInfo&) {
        std::lock_guard<std::mutex> lock(mu);
        frames.push_back(o.id().frame());
      }});
  ASSERT_TRUE(sub.ok());
  auto pub = p->CreatePublisher<msg::Observation>(topics::kObservation);
  msg::Observation o;
  for (uint64_t f = 0; f < 7; ++f) {
    o.id().frame(f);
    ASSERT_TRUE((*pub)->Publish(o).ok());
  }
  release.set_value();
  ASSERT_TRUE(WaitFor([&] {
    std::lock_guard<std::mutex> lock(mu);
    return !frames.empty();
  }));
  std::this_thread::sleep_for(50ms);
  std::lock_guard<std::mutex> lock(mu);
  EXPECT_EQ(frames, (std::vector<uint64_t>{3, 4, 5, 6}));  // a sensor_stream reader keeps 4
}

// A KEEP_ALL (bulk) writer whose reader does not take waits, then fails after
// max_blocking_ms, as a reliable DDS writer does; it never drops silently.
TEST_F(InProcessTest, KeepAllWriterBlocksThenFailsOnAFullReader) {
  auto p = Join();
  std::promise<void> release;
  std::shared_future<void> gate = release.get_future().share();
  p->executor().Post([gate] { gate.wait(); });  // nothing is taken meanwhile
  auto sub = p->CreateSubscriber<msg::SegmentChunk>(topics::kSegmentChunk, {});
  ASSERT_TRUE(sub.ok());
  auto pub = p->CreatePublisher<msg::SegmentChunk>(topics::kSegmentChunk);
  ASSERT_TRUE(pub.ok());
  const int capacity = SettingsFor(QosProfile::kBulk).max_samples;
  for (int i = 0; i < capacity; ++i) ASSERT_TRUE((*pub)->Publish(msg::SegmentChunk()).ok());
  const auto start = std::chrono::steady_clock::now();
  Status full = (*pub)->Publish(msg::SegmentChunk());
  EXPECT_EQ(full.code(), StatusCode::kUnavailable);
  EXPECT_GE(std::chrono::steady_clock::now() - start,
            std::chrono::milliseconds(SettingsFor(QosProfile::kBulk).max_blocking_ms));
  release.set_value();
  EXPECT_TRUE(WaitFor([&] { return (*sub)->stats().samples == static_cast<uint64_t>(capacity); }));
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
  o.bus = std::make_shared<InProcessBus>();
  o.executor_threads = 0;
  EXPECT_NE(Participant::Create(o).status().message().find("executor_threads"), std::string::npos);
}

TEST(ParseVendorTest, KnowsBothVendors) {
  EXPECT_EQ(*ParseVendor("fastdds"), Vendor::kFastDds);
  EXPECT_EQ(*ParseVendor("cyclonedds"), Vendor::kCycloneDds);
  EXPECT_NE(ParseVendor("opendds").status().message().find("'opendds'"), std::string::npos);
}

TEST(EndpointIdTest, PartitionWildcardsAndEmptyIdsAreRefused) {
  EXPECT_TRUE(ValidateEndpointId("lab-a/st_03.x", "id").ok());
  EXPECT_EQ(ValidateEndpointId("", "id").code(), StatusCode::kInvalidArgument);
  EXPECT_NE(ValidateEndpointId("srv*", "server id").message().find("'*'"), std::string::npos);
  EXPECT_EQ(ValidateEndpointId(std::string(65, 'a'), "id").code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(ServerPartition(""), "hilumi.any");
  EXPECT_EQ(ServerPartition("srv-1"), "hilumi.server.srv-1");
  EXPECT_EQ(ReplyPartition(0xabc), "hilumi.reply.0000000000000abc");
}

// A null callback or a timeout the clock cannot hold is refused, not a crash
// (bad_function_call on the executor) or an overflowed deadline.
TEST_F(InProcessTest, RequesterRefusesANullCallbackAndAHugeTimeout) {
  using PolicyRequester = Requester<msg::PolicyRequest, msg::PolicySamples>;
  auto p = Join();
  auto r = PolicyRequester::Create(*p, {"st-1", topics::kPolicyRequest, topics::kPolicySamples});
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  (*r)->Send(msg::PolicyRequest(), "", std::chrono::milliseconds(100), nullptr);
  std::this_thread::sleep_for(std::chrono::milliseconds(300));  // past its would-be deadline
  EXPECT_EQ((*r)->pending(), 0u);
  const auto huge = (*r)->Call(msg::PolicyRequest(), "", std::chrono::milliseconds::max());
  EXPECT_EQ(huge.status().code(), StatusCode::kInvalidArgument) << huge.status().ToString();
  std::promise<StatusCode> code;
  (*r)->Send(msg::PolicyRequest(), "", std::chrono::hours(25),
             [&](Result<msg::PolicySamples> res) { code.set_value(res.status().code()); });
  EXPECT_EQ(code.get_future().get(), StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace hilumi::transport
