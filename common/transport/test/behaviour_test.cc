// One behaviour suite for every transport: the in-process fake, Fast DDS,
// Cyclone DDS, and both mixed pairs. Side A writes and serves, side B reads
// and requests; in a mixed pair they are different vendors. Each test uses
// its own DDS domain so parallel ctest runs never cross-talk.
#include <gtest/gtest.h>

#include <atomic>
#include <future>
#include <map>
#include <mutex>
#include <ostream>
#include <set>
#include <string>
#include <vector>

#include "hilumi/transport/inproc.h"
#include "hilumi/transport/participant.h"
#include "hilumi/transport/request_reply.h"
#include "hilumi/transport/topics.h"
#include "test_util.h"

namespace hilumi::transport {
namespace {

using namespace std::chrono_literals;
using testing::WaitFor;
using PolicyRequester = Requester<msg::PolicyRequest, msg::PolicySamples>;
using PolicyReplier = Replier<msg::PolicyRequest, msg::PolicySamples>;
using Handle = ReplyHandle<msg::PolicySamples>;

struct Combo {
  Vendor a;              // writers, servers
  Vendor b;              // readers, clients
  uint32_t domain_base;  // + the test's own offset (0..24)
};

void PrintTo(const Combo& c, std::ostream* os) {
  *os << VendorName(c.a) << "->" << VendorName(c.b);
}

std::string ComboName(const ::testing::TestParamInfo<Combo>& info) {
  return std::string(VendorName(info.param.a)) + "_to_" + std::string(VendorName(info.param.b));
}

class TransportBehaviour : public ::testing::TestWithParam<Combo> {
 protected:
  std::unique_ptr<Participant> Join(Vendor vendor, uint32_t offset, const std::string& name) {
    ParticipantOptions o;
    o.vendor = vendor;
    o.domain_id = GetParam().domain_base + offset;
    o.name = name;
    o.bus = bus_;
    auto p = Participant::Create(o);
    EXPECT_TRUE(p.ok()) << p.status().ToString();
    return p.ok() ? std::move(p).value() : nullptr;
  }
  std::unique_ptr<Participant> SideA(uint32_t offset, const std::string& name = "side-a") {
    return Join(GetParam().a, offset, name);
  }
  std::unique_ptr<Participant> SideB(uint32_t offset, const std::string& name = "side-b") {
    return Join(GetParam().b, offset, name);
  }

  static msg::PolicyRequest Request(size_t image_bytes = 0) {
    msg::PolicyRequest req;
    req.num_samples(10);
    req.chunk_length(20);
    req.model_version("r1");
    req.observation().wrist().data(std::vector<uint8_t>(image_bytes, 0x11));
    req.observation().third().data(std::vector<uint8_t>(image_bytes, 0x22));
    return req;
  }

  // A replier that answers every request with N empty chunks, or with `code`.
  static std::unique_ptr<PolicyReplier> EchoServer(Participant& p, const std::string& id,
                                                   msg::ReplyCode code = msg::REPLY_OK,
                                                   std::atomic<int>* calls = nullptr) {
    auto r = PolicyReplier::Create(p, {id, topics::kPolicyRequest, topics::kPolicySamples},
                                   [code, calls](const msg::PolicyRequest& req, Handle reply) {
                                     if (calls != nullptr) ++*calls;
                                     msg::PolicySamples out;
                                     out.model_version(req.model_version());
                                     out.chunks().resize(req.num_samples());
                                     out.header().code(code);
                                     if (code != msg::REPLY_OK) out.header().error("busy");
                                     EXPECT_TRUE(reply.Send(out).ok());
                                   });
    EXPECT_TRUE(r.ok()) << r.status().ToString();
    return r.ok() ? std::move(r).value() : nullptr;
  }

  static std::unique_ptr<PolicyRequester> Client(Participant& p, const std::string& id) {
    auto r = PolicyRequester::Create(p, {id, topics::kPolicyRequest, topics::kPolicySamples});
    EXPECT_TRUE(r.ok()) << r.status().ToString();
    return r.ok() ? std::move(r).value() : nullptr;
  }

  std::shared_ptr<InProcessBus> bus_ = std::make_shared<InProcessBus>();
};

// --- publish / subscribe ---------------------------------------------------

TEST_P(TransportBehaviour, TypedSampleWithTwoLargeImagesArrivesIntact) {
  auto a = SideA(0), b = SideB(0);
  std::mutex mu;
  std::vector<msg::Observation> got;
  auto sub = b->CreateSubscriber<msg::Observation>(
      {"test/observation", QosProfile::kEvent},
      {.on_sample = [&](const msg::Observation& o, const SampleInfo&) {
        std::lock_guard<std::mutex> lock(mu);
        got.push_back(o);
      }});
  ASSERT_TRUE(sub.ok()) << sub.status().ToString();
  auto pub = a->CreatePublisher<msg::Observation>({"test/observation", QosProfile::kEvent});
  ASSERT_TRUE(pub.ok()) << pub.status().ToString();
  ASSERT_TRUE(
      WaitFor([&] { return (*pub)->MatchedReaders() == 1 && (*sub)->MatchedWriters() == 1; }));

  msg::Observation o;
  o.id().station("st-1");
  o.wrist().data(std::vector<uint8_t>(60000, 0x5a));
  o.third().data(std::vector<uint8_t>(60000, 0xa5));
  // Published until one arrives: a volatile Cyclone reader skips what a Fast
  // DDS writer sends before it has synchronised with the writer, even after
  // both report the match (seen under sanitizers in CI).
  auto arrived = [&] {
    std::lock_guard<std::mutex> lock(mu);
    return !got.empty();
  };
  for (int i = 0; i < 200 && !arrived(); ++i) {
    ASSERT_TRUE((*pub)->Publish(o).ok());
    WaitFor(arrived, 50ms);
  }
  ASSERT_TRUE(arrived()) << "nothing arrived in 10 s";
  {
    std::lock_guard<std::mutex> lock(mu);
    EXPECT_EQ(got[0], o);
  }
  // Counted once its handler returned, so it may lag the callback a little.
  EXPECT_TRUE(WaitFor([&] { return (*sub)->stats().samples >= 1u; }));
}

TEST_P(TransportBehaviour, CallbacksRunOnTheExecutorNeverInsidePublish) {
  auto a = SideA(1), b = SideB(1);
  std::atomic<int> on_executor{0}, total{0};
  Participant* reader_side = b.get();
  auto sub = b->CreateSubscriber<msg::OperatorEvent>(
      topics::kOperatorEvent, {.on_sample = [&](const msg::OperatorEvent&, const SampleInfo&) {
        if (reader_side->executor().InExecutorThread()) ++on_executor;
        ++total;
      }});
  ASSERT_TRUE(sub.ok());
  auto pub = a->CreatePublisher<msg::OperatorEvent>(topics::kOperatorEvent);
  ASSERT_TRUE(pub.ok());
  ASSERT_TRUE(
      WaitFor([&] { return (*pub)->MatchedReaders() == 1 && (*sub)->MatchedWriters() == 1; }));
  // Rounds of 10 until 10 have arrived (see TypedSampleWithTwoLargeImages...).
  for (int round = 0; round < 20 && total.load() < 10; ++round) {
    for (int i = 0; i < 10; ++i) ASSERT_TRUE((*pub)->Publish(msg::OperatorEvent()).ok());
    WaitFor([&] { return total.load() >= 10; }, 500ms);
  }
  ASSERT_GE(total.load(), 10);
  std::this_thread::sleep_for(100ms);
  EXPECT_EQ(on_executor.load(), total.load());
}

TEST_P(TransportBehaviour, UndecodableSampleGoesToOnInvalidNotOnSample) {
  auto a = SideA(2), b = SideB(2);
  std::atomic<int> good{0}, bad{0};
  auto sub = b->CreateSubscriber<msg::OperatorEvent>(
      topics::kOperatorEvent,
      {.on_sample = [&](const msg::OperatorEvent&, const SampleInfo&) { ++good; },
       .on_invalid = [&](const Status&, const SampleInfo&) { ++bad; }});
  ASSERT_TRUE(sub.ok());
  // A foreign writer of the same topic and type name that sends garbage: a
  // string length of 2 GB in an 8-byte sample.
  auto raw = a->backend().CreateWriter(SpecFor<msg::OperatorEvent>(topics::kOperatorEvent), {});
  ASSERT_TRUE(raw.ok()) << raw.status().ToString();
  ASSERT_TRUE(
      WaitFor([&] { return (*raw)->MatchedReaders() == 1 && (*sub)->MatchedWriters() == 1; }));
  const std::vector<uint8_t> garbage = {0, 1, 0, 0, 0xff, 0xff, 0xff, 0x7f};
  // Written until one arrives: a volatile Cyclone reader skips what a Fast DDS
  // writer sends before the reader has synchronised with it, even after both
  // report the match (seen under TSan in CI); that is not what this tests.
  for (int i = 0; i < 200 && bad.load() == 0; ++i) {
    ASSERT_TRUE((*raw)->WriteBytes(garbage).ok());
    WaitFor([&] { return bad.load() > 0; }, 50ms);
  }
  ASSERT_GT(bad.load(), 0) << "no garbage sample arrived in 10 s";
  std::this_thread::sleep_for(100ms);  // the rest in flight
  EXPECT_EQ(good.load(), 0);
  EXPECT_EQ((*sub)->stats().invalid, static_cast<uint64_t>(bad.load()));
}

TEST_P(TransportBehaviour, LateJoinerGetsTransientLocalState) {
  auto a = SideA(3);
  auto pub = a->CreatePublisher<msg::RoundState>(topics::kRoundState);
  ASSERT_TRUE(pub.ok());
  msg::RoundState r;
  r.round(7);
  ASSERT_TRUE((*pub)->Publish(r).ok());
  auto b = SideB(3);
  std::atomic<uint32_t> seen{0};
  auto sub = b->CreateSubscriber<msg::RoundState>(
      topics::kRoundState,
      {.on_sample = [&](const msg::RoundState& s, const SampleInfo&) { seen = s.round(); }});
  ASSERT_TRUE(sub.ok());
  EXPECT_TRUE(WaitFor([&] { return seen.load() == 7; }));
}

// A server or station that goes away takes its participant with it; that is
// what readers must notice. (A Fast DDS reader does not notice a Cyclone
// writer deleted inside a live participant: docs/topics.md, known gaps.)
TEST_P(TransportBehaviour, WriterOfDeletedParticipantIsReportedLost) {
  auto a = SideA(4), b = SideB(4);
  std::atomic<int> alive{0}, lost{0};
  auto sub = b->CreateSubscriber<msg::ServerStatus>(
      topics::kServerStatus, {.on_writer_alive = [&](const WriterId&) { ++alive; },
                              .on_writer_lost = [&](const WriterId&) { ++lost; }});
  ASSERT_TRUE(sub.ok());
  auto pub = a->CreatePublisher<msg::ServerStatus>(topics::kServerStatus);
  ASSERT_TRUE(pub.ok());
  ASSERT_TRUE(WaitFor([&] { return alive.load() == 1; }));
  pub->reset();
  a.reset();
  EXPECT_TRUE(WaitFor([&] { return lost.load() == 1; }, 6s));
}

// Camera frames at 30 Hz: best effort, two 60 KB images each (fragmented on
// the wire). What arrives is intact (both images, every byte), in order and
// without duplicates, and at least half of the frames arrive. On an idle
// loopback nearly all do; the test only asks for half because a CI machine
// busy with other tests (or a sanitizer build) may not run the executor for
// longer than the reader's 4 frames last. The frames lost (index gaps) are
// recorded as a property, not checked; loss rates are measured by the
// benchmark, not here.
TEST_P(TransportBehaviour, LargeBestEffortFramesAt30HzArriveIntactAndInOrder) {
  auto a = SideA(5), b = SideB(5);
  std::mutex mu;
  std::vector<uint64_t> frames;
  int damaged = 0;
  const std::vector<uint8_t> wrist(60000, 0x5a), third(60000, 0xa5);
  auto sub = b->CreateSubscriber<msg::Observation>(
      topics::kObservation, {.on_sample = [&](const msg::Observation& o, const SampleInfo&) {
        std::lock_guard<std::mutex> lock(mu);
        frames.push_back(o.id().frame());
        damaged += o.wrist().data() != wrist || o.third().data() != third;
      }});
  ASSERT_TRUE(sub.ok());
  auto pub = a->CreatePublisher<msg::Observation>(topics::kObservation);
  ASSERT_TRUE(pub.ok());
  ASSERT_TRUE(
      WaitFor([&] { return (*pub)->MatchedReaders() == 1 && (*sub)->MatchedWriters() == 1; }));
  msg::Observation o;
  o.wrist().data(wrist);
  o.third().data(third);
  constexpr uint64_t kFrames = 60;
  auto next = std::chrono::steady_clock::now();
  for (uint64_t f = 0; f < kFrames; ++f) {
    o.id().frame(f);
    ASSERT_TRUE((*pub)->Publish(o).ok());
    next += std::chrono::microseconds(33333);
    std::this_thread::sleep_until(next);
  }
  std::this_thread::sleep_for(300ms);
  std::lock_guard<std::mutex> lock(mu);
  // Received in order, no duplicates; the gaps are the lost frames.
  uint64_t lost = 0, last = 0;
  bool first = true;
  for (uint64_t f : frames) {
    if (!first) {
      ASSERT_GT(f, last);
    }
    lost += first ? f : f - last - 1;
    last = f;
    first = false;
  }
  lost += frames.empty() ? kFrames : kFrames - 1 - last;
  EXPECT_EQ(damaged, 0);
  EXPECT_GE(frames.size(), kFrames / 2) << "lost " << lost << " of " << kFrames;
  RecordProperty("frames_lost", static_cast<int>(lost));
}

TEST_P(TransportBehaviour, SubscriberDestroyedInsideItsOwnCallbackStopsCleanly) {
  auto a = SideA(6), b = SideB(6);
  std::unique_ptr<Subscriber<msg::OperatorEvent>> sub;
  std::atomic<int> calls{0};
  std::promise<void> destroyed;
  auto made = b->CreateSubscriber<msg::OperatorEvent>(
      topics::kOperatorEvent, {.on_sample = [&](const msg::OperatorEvent&, const SampleInfo&) {
        if (++calls == 1) {
          sub.reset();
          destroyed.set_value();
        }
      }});
  ASSERT_TRUE(made.ok());
  sub = std::move(made).value();
  auto pub = a->CreatePublisher<msg::OperatorEvent>(topics::kOperatorEvent);
  ASSERT_TRUE(pub.ok());
  ASSERT_TRUE(WaitFor([&] { return (*pub)->MatchedReaders() == 1 && sub->MatchedWriters() == 1; }));
  // Publish until the first sample has arrived (what the test is about is the
  // destruction inside the callback, not how soon a just-matched reader of the
  // other vendor takes its first sample), then a few more that must not arrive.
  auto first = destroyed.get_future();
  for (int i = 0; i < 200 && first.wait_for(50ms) != std::future_status::ready; ++i) {
    ASSERT_TRUE((*pub)->Publish(msg::OperatorEvent()).ok());
  }
  ASSERT_EQ(first.wait_for(0s), std::future_status::ready) << "no sample in 10 s";
  for (int i = 0; i < 5; ++i) ASSERT_TRUE((*pub)->Publish(msg::OperatorEvent()).ok());
  std::this_thread::sleep_for(100ms);
  EXPECT_EQ(calls.load(), 1);
}

// --- request / reply -------------------------------------------------------

TEST_P(TransportBehaviour, ReplyCarriesCorrelationFields) {
  auto a = SideA(7), b = SideB(7);
  auto server = EchoServer(*a, "srv-1");
  auto client = Client(*b, "lab-a/st-1");
  ASSERT_TRUE(client->WaitForServer("srv-1", 10s));
  auto reply = client->Call(Request(), "srv-1", 5s);
  ASSERT_TRUE(reply.ok()) << reply.status().ToString();
  EXPECT_EQ(reply->chunks().size(), 10u);
  EXPECT_EQ(reply->header().server_id(), "srv-1");
  EXPECT_EQ(reply->header().client_id(), "lab-a/st-1");
  EXPECT_EQ(reply->header().incarnation(), b->incarnation());
  EXPECT_GT(reply->header().sent_ns(), 0);
  EXPECT_EQ(server->stats().replies, 1u);
}

// Two servers in two processes (participants); every request goes to the
// first. The bytes the second's request reader receives do not grow at all:
// partitions keep the middleware from sending them there. (It did receive the
// small probes the client's writer for srv-2 sent while getting in sync.)
TEST_P(TransportBehaviour, RequestReachesOnlyTheAddressedServersProcess) {
  auto a1 = SideA(8, "srv-1-proc"), a2 = SideA(8, "srv-2-proc"), b = SideB(8);
  std::atomic<int> calls_1{0}, calls_2{0};
  auto s1 = EchoServer(*a1, "srv-1", msg::REPLY_OK, &calls_1);
  auto s2 = EchoServer(*a2, "srv-2", msg::REPLY_OK, &calls_2);
  auto client = Client(*b, "st");
  ASSERT_TRUE(client->WaitForServer("srv-1", 10s));
  ASSERT_TRUE(client->WaitForServer("srv-2", 10s));
  std::this_thread::sleep_for(100ms);  // probes of both writers delivered
  const ReaderStats before = s2->reader_stats();
  for (int i = 0; i < 20; ++i) {
    auto reply = client->Call(Request(20000), "srv-1", 5s);
    ASSERT_TRUE(reply.ok()) << reply.status().ToString();
    EXPECT_EQ(reply->header().server_id(), "srv-1");
  }
  EXPECT_EQ(calls_1.load(), 20);
  // Counted when the handler returns, which may be just after the reply went.
  EXPECT_TRUE(WaitFor([&] { return s1->reader_stats().bytes >= 20u * 40000u; }));
  EXPECT_EQ(calls_2.load(), 0);
  EXPECT_EQ(s2->reader_stats().samples, before.samples);
  EXPECT_EQ(s2->reader_stats().bytes, before.bytes);
  EXPECT_LT(before.bytes, 1000u);  // probes only
  EXPECT_EQ(s2->stats().for_others, 0u);
}

// Two requesters in two processes; replies to the first never reach the
// second's reply reader.
TEST_P(TransportBehaviour, ReplyReachesOnlyTheRequestersProcess) {
  auto a = SideA(9), b1 = SideB(9, "client-1"), b2 = SideB(9, "client-2");
  auto server = EchoServer(*a, "srv");
  auto c1 = Client(*b1, "st-1");
  auto c2 = Client(*b2, "st-2");
  ASSERT_TRUE(c1->WaitForServer("srv", 10s));
  ASSERT_TRUE(c2->WaitForServer("srv", 10s));
  for (int i = 0; i < 10; ++i) ASSERT_TRUE(c1->Call(Request(), "srv", 5s).ok());
  ASSERT_TRUE(c2->Call(Request(), "srv", 5s).ok());
  EXPECT_EQ(c1->router_stats().replies, 10u);
  EXPECT_EQ(c2->router_stats().replies, 1u);
  EXPECT_EQ(c2->router_stats().late + c2->router_stats().stale, 0u);
}

TEST_P(TransportBehaviour, UntargetedRequestIsAnsweredByAServer) {
  auto a = SideA(10), b = SideB(10);
  auto server = EchoServer(*a, "srv-x");
  auto client = Client(*b, "st");
  ASSERT_TRUE(client->WaitForServer("", 10s));
  auto reply = client->Call(Request(), "", 5s);
  ASSERT_TRUE(reply.ok()) << reply.status().ToString();
  EXPECT_EQ(reply->header().server_id(), "srv-x");
}

TEST_P(TransportBehaviour, NoServerMeansExactlyOneDeadlineExceeded) {
  auto b = SideB(11);
  auto client = Client(*b, "st");
  std::atomic<int> callbacks{0};
  std::promise<StatusCode> code;
  const auto start = std::chrono::steady_clock::now();
  client->Send(Request(), "nobody", 100ms, [&](Result<msg::PolicySamples> r) {
    if (++callbacks == 1) code.set_value(r.status().code());
  });
  auto future = code.get_future();
  ASSERT_EQ(future.wait_for(5s), std::future_status::ready);
  EXPECT_EQ(future.get(), StatusCode::kDeadlineExceeded);
  EXPECT_GE(std::chrono::steady_clock::now() - start, 100ms);
  std::this_thread::sleep_for(100ms);
  EXPECT_EQ(callbacks.load(), 1);
  EXPECT_EQ(client->pending(), 0u);
}

// A request that cannot even be published (here: 64 requests already wait
// for the unknown server's reader to appear) ends in its own single
// callback, like every other outcome.
TEST_P(TransportBehaviour, PublishFailureEndsInExactlyOneCallback) {
  auto b = SideB(12);
  auto client = Client(*b, "st");
  std::mutex mu;
  std::map<StatusCode, int> codes;
  std::atomic<int> callbacks{0};
  for (int i = 0; i < 70; ++i) {
    client->Send(Request(), "nobody", 300ms, [&](Result<msg::PolicySamples> r) {
      std::lock_guard<std::mutex> lock(mu);
      ++codes[r.status().code()];
      ++callbacks;
    });
  }
  ASSERT_TRUE(WaitFor([&] { return callbacks.load() == 70; }));
  std::this_thread::sleep_for(100ms);
  EXPECT_EQ(callbacks.load(), 70);
  std::lock_guard<std::mutex> lock(mu);
  EXPECT_EQ(codes[StatusCode::kResourceExhausted], 6);
  EXPECT_EQ(codes[StatusCode::kDeadlineExceeded], 64);
}

TEST_P(TransportBehaviour, ReplyErrorCodeBecomesStatus) {
  auto a = SideA(13), b = SideB(13);
  auto server = EchoServer(*a, "srv", msg::REPLY_RESOURCE_EXHAUSTED);
  auto client = Client(*b, "st");
  ASSERT_TRUE(client->WaitForServer("srv", 10s));
  auto reply = client->Call(Request(), "srv", 5s);
  EXPECT_EQ(reply.status().code(), StatusCode::kResourceExhausted);
  EXPECT_NE(reply.status().message().find("busy"), std::string::npos);
}

// A full server says so at once instead of letting the request wait.
TEST_P(TransportBehaviour, FullReplierAnswersResourceExhaustedAtOnce) {
  auto a = SideA(14), b = SideB(14);
  std::mutex mu;
  std::vector<Handle> held;  // the handler keeps requests unanswered
  auto server = PolicyReplier::Create(*a,
                                      {.server_id = "srv",
                                       .request_topic = topics::kPolicyRequest,
                                       .reply_topic = topics::kPolicySamples,
                                       .capacity = 2},
                                      [&](const msg::PolicyRequest&, Handle reply) {
                                        std::lock_guard<std::mutex> lock(mu);
                                        held.push_back(std::move(reply));
                                      });
  ASSERT_TRUE(server.ok());
  auto client = Client(*b, "st");
  ASSERT_TRUE(client->WaitForServer("srv", 10s));
  std::atomic<int> done{0};
  for (int i = 0; i < 2; ++i) {
    client->Send(Request(), "srv", 10s, [&](Result<msg::PolicySamples>) { ++done; });
  }
  ASSERT_TRUE(WaitFor([&] { return (*server)->stats().outstanding == 2; }));
  const auto start = std::chrono::steady_clock::now();
  auto third = client->Call(Request(), "srv", 10s);
  EXPECT_EQ(third.status().code(), StatusCode::kResourceExhausted);
  EXPECT_LT(std::chrono::steady_clock::now() - start, 5s);  // not the 10 s timeout
  EXPECT_EQ((*server)->stats().rejected_full, 1u);
  {
    std::lock_guard<std::mutex> lock(mu);
    for (Handle& h : held) EXPECT_TRUE(h.Send(msg::PolicySamples()).ok());
  }
  EXPECT_TRUE(WaitFor([&] { return done.load() == 2; }));
}

// While the server's executor is stuck, a request with a 100 ms budget waits
// in the reader history; when it is finally taken its budget is spent, so the
// handler never sees it. (The server counts the budget from its own arrival
// time, a little after the client's send, so the gate opens 50 ms after the
// client gave up.)
TEST_P(TransportBehaviour, RequestPastItsBudgetIsDroppedBeforeTheHandler) {
  auto a = SideA(15), b = SideB(15);
  std::atomic<int> calls{0};
  auto server = EchoServer(*a, "srv", msg::REPLY_OK, &calls);
  auto client = Client(*b, "st");
  ASSERT_TRUE(client->WaitForServer("srv", 10s));
  ASSERT_TRUE(client->Call(Request(), "srv", 5s).ok());  // warm: matched both ways
  std::promise<void> release;
  std::shared_future<void> gate = release.get_future().share();
  a->executor().Post([gate] { gate.wait(); });
  auto reply = client->Call(Request(), "srv", 100ms);
  EXPECT_EQ(reply.status().code(), StatusCode::kDeadlineExceeded);
  std::this_thread::sleep_for(50ms);
  release.set_value();
  EXPECT_TRUE(WaitFor([&] { return server->stats().expired == 1; }));
  EXPECT_EQ(calls.load(), 1);
}

TEST_P(TransportBehaviour, DestroyingRequesterFailsPendingRequestsOnce) {
  auto b = SideB(16);
  auto client = Client(*b, "st");
  std::atomic<int> callbacks{0};
  std::atomic<int> code{-1};
  client->Send(Request(), "nobody", 60s, [&](Result<msg::PolicySamples> r) {
    code = static_cast<int>(r.status().code());  // before the count the test waits on
    ++callbacks;
  });
  client.reset();
  EXPECT_EQ(callbacks.load(), 1);  // before the destructor returned
  EXPECT_EQ(code.load(), static_cast<int>(StatusCode::kUnavailable));
}

TEST_P(TransportBehaviour, BlockingCallFromACallbackFailsAtOnce) {
  auto a = SideA(17), b = SideB(17);
  auto server = EchoServer(*a, "srv");
  auto client = Client(*b, "st");
  ASSERT_TRUE(client->WaitForServer("srv", 10s));
  std::promise<std::pair<StatusCode, std::chrono::steady_clock::duration>> inner;
  client->Send(Request(), "srv", 5s, [&](Result<msg::PolicySamples> first) {
    EXPECT_TRUE(first.ok()) << first.status().ToString();
    const auto start = std::chrono::steady_clock::now();
    auto nested = client->Call(Request(), "srv", 2s);
    inner.set_value({nested.status().code(), std::chrono::steady_clock::now() - start});
  });
  auto future = inner.get_future();
  ASSERT_EQ(future.wait_for(10s), std::future_status::ready);
  auto [code, took] = future.get();
  EXPECT_EQ(code, StatusCode::kFailedPrecondition);
  EXPECT_LT(took, 100ms);
}

TEST_P(TransportBehaviour, CallbackMaySendAgainToAnotherServer) {
  auto a = SideA(18), b = SideB(18);
  auto backup = EchoServer(*a, "srv-2");
  auto client = Client(*b, "st");
  ASSERT_TRUE(client->WaitForServer("srv-2", 10s));
  std::promise<std::string> answered_by;
  client->Send(Request(), "srv-dead", 50ms, [&](Result<msg::PolicySamples> first) {
    EXPECT_EQ(first.status().code(), StatusCode::kDeadlineExceeded);
    client->Send(Request(), "srv-2", 5s, [&](Result<msg::PolicySamples> second) {
      answered_by.set_value(second.ok() ? second->header().server_id()
                                        : second.status().ToString());
    });
  });
  auto future = answered_by.get_future();
  ASSERT_EQ(future.wait_for(10s), std::future_status::ready);
  EXPECT_EQ(future.get(), "srv-2");
}

// A handler that keeps a handle and lets it go unanswered: the requester
// hears INTERNAL at once; a handle kept past its Replier is harmless.
TEST_P(TransportBehaviour, UnansweredHandleAnswersInternalAndOutlivesItsReplier) {
  auto a = SideA(19), b = SideB(19);
  std::mutex mu;
  std::vector<Handle> kept;
  auto server = PolicyReplier::Create(*a, {"srv", topics::kPolicyRequest, topics::kPolicySamples},
                                      [&](const msg::PolicyRequest& req, Handle reply) {
                                        if (req.num_samples() == 1)
                                          return;  // dropped: the handle dies unanswered
                                        std::lock_guard<std::mutex> lock(mu);
                                        kept.push_back(std::move(reply));
                                      });
  ASSERT_TRUE(server.ok());
  auto client = Client(*b, "st");
  ASSERT_TRUE(client->WaitForServer("srv", 10s));
  msg::PolicyRequest dropped = Request();
  dropped.num_samples(1);
  auto reply = client->Call(dropped, "srv", 5s);
  EXPECT_EQ(reply.status().code(), StatusCode::kInternal);
  EXPECT_EQ((*server)->stats().dropped_by_handler, 1u);

  std::atomic<int> late{0};
  client->Send(Request(), "srv", 300ms, [&](Result<msg::PolicySamples>) { ++late; });
  ASSERT_TRUE(WaitFor([&] {
    std::lock_guard<std::mutex> lock(mu);
    return kept.size() == 1;
  }));
  server->reset();  // the Replier goes; the handle stays
  a.reset();
  std::lock_guard<std::mutex> lock(mu);
  EXPECT_EQ(kept[0].Send(msg::PolicySamples()).code(), StatusCode::kUnavailable);
  EXPECT_TRUE(WaitFor([&] { return late.load() == 1; }));  // its deadline answered it
}

// A reply that names our request id but another incarnation (a previous run
// of this station) is not taken.
TEST_P(TransportBehaviour, ReplyForAnotherIncarnationIsNotTaken) {
  auto a = SideA(20), b = SideB(20);
  std::promise<msg::RequestHeader> seen;
  std::mutex mu;
  std::vector<Handle> kept;  // never answered on the right incarnation
  auto server = PolicyReplier::Create(*a, {"srv", topics::kPolicyRequest, topics::kPolicySamples},
                                      [&](const msg::PolicyRequest& req, Handle reply) {
                                        std::lock_guard<std::mutex> lock(mu);
                                        if (kept.empty()) seen.set_value(req.header());
                                        kept.push_back(std::move(reply));
                                      });
  ASSERT_TRUE(server.ok());
  auto client = Client(*b, "st");
  ASSERT_TRUE(client->WaitForServer("srv", 10s));
  std::atomic<int> callbacks{0};
  std::atomic<int> code{-1};
  client->Send(Request(), "srv", 1500ms, [&](Result<msg::PolicySamples> r) {
    code = static_cast<int>(r.status().code());  // before the count the test waits on
    ++callbacks;
  });
  auto header_future = seen.get_future();
  ASSERT_EQ(header_future.wait_for(10s), std::future_status::ready);
  const msg::RequestHeader h = header_future.get();
  // A forged reply from "the previous run": same request id and client id,
  // wrong incarnation, published where the reply would go.
  auto forger = a->CreatePublisher<msg::PolicySamples>(
      SpecFor<msg::PolicySamples>(topics::kPolicySamples, {h.reply_to()}));
  ASSERT_TRUE(forger.ok());
  ASSERT_TRUE(WaitFor(
      [&] { return (*forger)->MatchedReaders() == 1 && client->reply_writers_matched() == 1; }));
  msg::PolicySamples forged;
  forged.header().request_id(h.request_id());
  forged.header().client_id(h.client_id());
  forged.header().incarnation(h.incarnation() ^ 1);
  ASSERT_TRUE((*forger)->Publish(forged).ok());
  ASSERT_TRUE(WaitFor([&] { return client->router_stats().stale >= 1; }));
  ASSERT_TRUE(WaitFor([&] { return callbacks.load() == 1; }, 5s));
  EXPECT_EQ(code.load(), static_cast<int>(StatusCode::kDeadlineExceeded));
}

// --- keyed presence --------------------------------------------------------

msg::ServerStatus Status(const std::string& id, int64_t stamp) {
  msg::ServerStatus s;
  s.server_id(id);
  s.stamp_ns(stamp);
  return s;
}

// One writer announces three servers (as a load-test process hosting many
// does); a late joiner gets the latest status of each, and only that.
TEST_P(TransportBehaviour, LateJoinerGetsTheLatestOfEveryKeyedInstance) {
  auto a = SideA(21);
  auto pub = a->CreatePublisher<msg::ServerStatus>(topics::kServerStatus);
  ASSERT_TRUE(pub.ok());
  for (const auto& [id, stamp] : std::vector<std::pair<std::string, int64_t>>{
           {"srv-a", 1}, {"srv-b", 2}, {"srv-a", 3}, {"srv-c", 4}, {"srv-c", 5}, {"srv-c", 6}}) {
    ASSERT_TRUE((*pub)->Publish(Status(id, stamp)).ok());
  }
  auto b = SideB(21);
  std::mutex mu;
  std::map<std::string, std::vector<int64_t>> got;
  auto sub = b->CreateSubscriber<msg::ServerStatus>(
      topics::kServerStatus, {.on_sample = [&](const msg::ServerStatus& s, const SampleInfo&) {
        std::lock_guard<std::mutex> lock(mu);
        got[s.server_id()].push_back(s.stamp_ns());
      }});
  ASSERT_TRUE(sub.ok());
  ASSERT_TRUE(WaitFor([&] {
    std::lock_guard<std::mutex> lock(mu);
    return got.size() == 3;
  }));
  std::this_thread::sleep_for(200ms);
  std::lock_guard<std::mutex> lock(mu);
  EXPECT_EQ(got["srv-a"], std::vector<int64_t>{3});
  EXPECT_EQ(got["srv-b"], std::vector<int64_t>{2});
  EXPECT_EQ(got["srv-c"], std::vector<int64_t>{6});
}

// A station that leaves a live process unregisters its instance; readers
// hear that this station (and only it) is gone.
TEST_P(TransportBehaviour, UnregisteredInstanceIsReportedGone) {
  auto a = SideA(22), b = SideB(22);
  std::mutex mu;
  std::vector<std::pair<std::string, InstanceState>> gone;
  std::atomic<int> samples{0};
  auto sub = b->CreateSubscriber<msg::ServerStatus>(
      topics::kServerStatus,
      {.on_sample = [&](const msg::ServerStatus&, const SampleInfo&) { ++samples; },
       .on_instance_gone =
           [&](const msg::ServerStatus& last, InstanceState state) {
             std::lock_guard<std::mutex> lock(mu);
             gone.emplace_back(last.server_id(), state);
           }});
  ASSERT_TRUE(sub.ok());
  auto pub = a->CreatePublisher<msg::ServerStatus>(topics::kServerStatus);
  ASSERT_TRUE(pub.ok());
  ASSERT_TRUE(
      WaitFor([&] { return (*pub)->MatchedReaders() == 1 && (*sub)->MatchedWriters() == 1; }));
  ASSERT_TRUE((*pub)->Publish(Status("srv-a", 1)).ok());
  ASSERT_TRUE((*pub)->Publish(Status("srv-b", 2)).ok());
  ASSERT_TRUE(WaitFor([&] { return samples.load() == 2; }));
  ASSERT_TRUE((*pub)->Unregister(Status("srv-a", 0)).ok());
  ASSERT_TRUE(WaitFor([&] {
    std::lock_guard<std::mutex> lock(mu);
    return !gone.empty();
  }));
  std::this_thread::sleep_for(100ms);
  std::lock_guard<std::mutex> lock(mu);
  ASSERT_EQ(gone.size(), 1u);
  EXPECT_EQ(gone[0].first, "srv-a");
  EXPECT_EQ(gone[0].second, InstanceState::kDisposed);
}

// Every instance of a writer whose process went away is reported gone.
TEST_P(TransportBehaviour, InstancesOfALostWriterAreReportedGone) {
  auto a = SideA(23), b = SideB(23);
  std::mutex mu;
  std::set<std::string> gone;
  std::atomic<int> samples{0};
  auto sub = b->CreateSubscriber<msg::ServerStatus>(
      topics::kServerStatus,
      {.on_sample = [&](const msg::ServerStatus&, const SampleInfo&) { ++samples; },
       .on_instance_gone =
           [&](const msg::ServerStatus& last, InstanceState) {
             std::lock_guard<std::mutex> lock(mu);
             gone.insert(last.server_id());
           }});
  ASSERT_TRUE(sub.ok());
  auto pub = a->CreatePublisher<msg::ServerStatus>(topics::kServerStatus);
  ASSERT_TRUE(pub.ok());
  ASSERT_TRUE(
      WaitFor([&] { return (*pub)->MatchedReaders() == 1 && (*sub)->MatchedWriters() == 1; }));
  ASSERT_TRUE((*pub)->Publish(Status("srv-a", 1)).ok());
  ASSERT_TRUE((*pub)->Publish(Status("srv-b", 2)).ok());
  ASSERT_TRUE(WaitFor([&] { return samples.load() == 2; }));
  pub->reset();
  a.reset();
  EXPECT_TRUE(WaitFor(
      [&] {
        std::lock_guard<std::mutex> lock(mu);
        return gone.size() == 2;
      },
      8s));
}

INSTANTIATE_TEST_SUITE_P(Transports, TransportBehaviour,
                         ::testing::Values(Combo{Vendor::kInProcess, Vendor::kInProcess, 0},
                                           Combo{Vendor::kFastDds, Vendor::kFastDds, 20},
                                           Combo{Vendor::kCycloneDds, Vendor::kCycloneDds, 45},
                                           Combo{Vendor::kFastDds, Vendor::kCycloneDds, 70},
                                           Combo{Vendor::kCycloneDds, Vendor::kFastDds, 95}),
                         ComboName);

}  // namespace
}  // namespace hilumi::transport
