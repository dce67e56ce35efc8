// The server and the pool client together, over the in-process transport:
// answers, batching, refusals per cause, hot-swap, failover, late replies.
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <future>
#include <mutex>
#include <thread>
#include <vector>

#include "hilumi/inference/backend.h"
#include "hilumi/inference/pool_client.h"
#include "hilumi/inference/server.h"
#include "hilumi/transport/inproc.h"
#include "hilumi/transport/request_reply.h"
#include "hilumi/transport/topics.h"
#include "test_requests.h"

namespace hilumi::inference {
namespace {

using namespace std::chrono_literals;
using testing::MakeAdvantageRequest;
using testing::MakePolicyRequest;

bool WaitUntil(const std::function<bool()>& done, std::chrono::milliseconds timeout = 10s) {
  const auto end = std::chrono::steady_clock::now() + timeout;
  while (!done()) {
    if (std::chrono::steady_clock::now() >= end) return false;
    std::this_thread::sleep_for(5ms);
  }
  return true;
}

class PoolTest : public ::testing::Test {
 protected:
  std::unique_ptr<transport::Participant> Join() {
    transport::ParticipantOptions o;
    o.vendor = transport::Vendor::kInProcess;
    o.bus = bus_;
    auto p = transport::Participant::Create(o);
    EXPECT_TRUE(p.ok());
    return p.ok() ? std::move(*p) : nullptr;
  }

  std::unique_ptr<Server> Serve(transport::Participant& p, const std::string& id,
                                const std::string& backend_yaml = "",
                                ServerOptions o = ServerOptions{}) {
    auto backend =
        CreateBackend("synthetic", YAML::Load(backend_yaml.empty() ? "{}" : backend_yaml));
    EXPECT_TRUE(backend.ok()) << backend.status().ToString();
    o.server_id = id;
    // The in-process bus hands a new subscriber the existing status at once.
    o.id_check_ms = 20;
    if (o.models.empty()) {
      o.models = {{"v1", msg::MODEL_POLICY, "", ""}, {"a1", msg::MODEL_ADVANTAGE, "", ""}};
    }
    auto server = Server::Create(p, std::move(*backend), o);
    EXPECT_TRUE(server.ok()) << server.status().ToString();
    return server.ok() ? std::move(*server) : nullptr;
  }

  std::unique_ptr<PoolClient> Client(transport::Participant& p, PoolClientOptions o = {}) {
    if (o.client_id.empty()) o.client_id = "lab-a/st-1";
    o.seed = 7;
    auto c = PoolClient::Create(p, o, nullptr);
    EXPECT_TRUE(c.ok()) << c.status().ToString();
    return std::move(*c);
  }

  static PolicyOutcome Ask(PoolClient& c, msg::PolicyRequest r, std::chrono::milliseconds budget,
                           const std::string& target = "") {
    std::promise<PolicyOutcome> p;
    c.SamplePolicy(
        std::move(r), budget, [&](PolicyOutcome o) { p.set_value(std::move(o)); }, target);
    return p.get_future().get();
  }

  std::shared_ptr<transport::InProcessBus> bus_ = std::make_shared<transport::InProcessBus>();
};

TEST_F(PoolTest, PolicyRequestGetsNChunksOfTFromTheNamedVersionWithTimings) {
  auto sp = Join();
  auto server = Serve(*sp, "s1", "latency_ms: 3");
  auto cp = Join();
  auto client = Client(*cp);
  ASSERT_TRUE(client->directory().WaitFor(msg::MODEL_POLICY, "v1", 1, 5s));
  const auto out = Ask(*client, MakePolicyRequest(60), 2000ms);
  ASSERT_TRUE(out.result.ok()) << out.result.status().ToString();
  const msg::PolicySamples& s = *out.result;
  EXPECT_EQ(s.model_version(), "v1");
  ASSERT_EQ(s.chunks().size(), 10u);
  for (const auto& chunk : s.chunks()) EXPECT_EQ(chunk.actions().size(), 20u);
  // Synthetic output: step j is the state moved (j + 1) mm along x.
  EXPECT_NEAR(s.chunks()[0].actions()[4].position().x(), 0.1 + 0.005, 1e-12);
  EXPECT_EQ(s.header().server_id(), "s1");
  EXPECT_GE(s.model_ms(), 3.0);
  EXPECT_GE(s.queue_ms(), 0.0);
  EXPECT_EQ(s.batch_size(), 1u);
  EXPECT_EQ(out.metrics.attempts, 1);
  EXPECT_EQ(out.metrics.servers, std::vector<std::string>{"s1"});
}

TEST_F(PoolTest, RequestsArrivingTogetherShareOneModelCall) {
  auto sp = Join();
  ServerOptions o;
  o.max_batch = 8;
  o.batch_wait_ms = 30;
  auto server = Serve(*sp, "s1", "latency_ms: 20", o);
  auto cp = Join();
  auto client = Client(*cp);
  ASSERT_TRUE(client->directory().WaitFor(msg::MODEL_POLICY, "v1", 1, 5s));
  std::mutex mu;
  std::vector<PolicyOutcome> outs;
  for (int i = 0; i < 6; ++i) {
    client->SamplePolicy(MakePolicyRequest(60 + i), 3000ms, [&](PolicyOutcome out) {
      std::lock_guard<std::mutex> lock(mu);
      outs.push_back(std::move(out));
    });
  }
  ASSERT_TRUE(WaitUntil([&] {
    std::lock_guard<std::mutex> lock(mu);
    return outs.size() == 6;
  }));
  uint32_t largest = 0;
  for (const auto& out : outs) {
    ASSERT_TRUE(out.result.ok()) << out.result.status().ToString();
    largest = std::max(largest, out.result->batch_size());
  }
  EXPECT_GE(largest, 2u);
  EXPECT_LT(server->stats().batches, 6u);
}

TEST_F(PoolTest, BadRequestsAreRefusedWithTheReasonAndCountedPerCause) {
  auto sp = Join();
  ServerOptions o;
  o.models = {{"v1", msg::MODEL_POLICY, "", ""}};  // no advantage model
  auto server = Serve(*sp, "s1", "refuse_prompt: BROKEN", o);
  auto cp = Join();
  auto client = Client(*cp, {.client_id = "lab-a/st-1", .max_attempts = 1});
  ASSERT_TRUE(client->directory().WaitFor(msg::MODEL_POLICY, "v1", 1, 5s));

  auto nan = MakePolicyRequest(60);
  nan.observation().state().position().x(NAN);
  auto out = Ask(*client, nan, 3000ms, "s1");
  ASSERT_FALSE(out.result.ok());
  EXPECT_EQ(out.result.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(out.result.status().message().find("position px is nan, expected a finite number"),
            std::string::npos)
      << out.result.status().message();

  // The client does not send for a version no server lists; it says so at the end of the budget.
  out = Ask(*client, MakePolicyRequest(60, "v9"), 300ms, "s1");
  ASSERT_FALSE(out.result.ok());
  EXPECT_NE(out.result.status().message().find(
                "server 's1' does not serve policy version 'v9'; waited the whole budget "
                "(servers: s1 [v1])"),
            std::string::npos)
      << out.result.status().message();
  // A requester that sends anyway gets WRONG_MODEL from the server.
  auto raw = transport::Requester<msg::PolicyRequest, msg::PolicySamples>::Create(
      *cp, {"lab-a/raw", transport::topics::kPolicyRequest, transport::topics::kPolicySamples});
  ASSERT_TRUE(raw.ok());
  auto wrong = (*raw)->Call(MakePolicyRequest(60, "v9"), "s1", 5000ms);
  ASSERT_FALSE(wrong.ok());
  EXPECT_NE(wrong.status().message().find("serves policy versions [v1], not 'v9'"),
            std::string::npos)
      << wrong.status().message();

  // Input the model itself refuses (as a real one refuses a corrupt JPEG).
  auto broken = MakePolicyRequest(60);
  broken.prompt("stack BROKEN");
  out = Ask(*client, broken, 3000ms, "s1");
  EXPECT_EQ(out.result.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(out.result.status().message().find("refuses prompts containing 'BROKEN'"),
            std::string::npos)
      << out.result.status().message();
  // An advantage request sent to a server without an advantage model.
  auto raw_adv = transport::Requester<msg::AdvantageRequest, msg::AdvantageScore>::Create(
      *cp,
      {"lab-a/raw-adv", transport::topics::kAdvantageRequest, transport::topics::kAdvantageScore});
  ASSERT_TRUE(raw_adv.ok());
  auto no_model = (*raw_adv)->Call(MakeAdvantageRequest(60), "s1", 5000ms);
  ASSERT_FALSE(no_model.ok());
  EXPECT_NE(no_model.status().message().find("has no advantage model loaded yet"),
            std::string::npos)
      << no_model.status().message();

  std::promise<AdvantageOutcome> adv;
  client->ScoreAdvantage(MakeAdvantageRequest(60), 300ms,
                         [&](AdvantageOutcome a) { adv.set_value(std::move(a)); });
  const auto a = adv.get_future().get();
  ASSERT_FALSE(a.result.ok());  // no server serves advantage version a1: waits, then says so
  EXPECT_NE(a.result.status().message().find("no server serves advantage version 'a1'"),
            std::string::npos)
      << a.result.status().message();

  // Still serving after all of that.
  EXPECT_TRUE(Ask(*client, MakePolicyRequest(61), 3000ms, "s1").result.ok());
  // The worker counts an answer after publishing it: the reply can be here first.
  ASSERT_TRUE(WaitUntil([&] { return server->stats().answered == 1; }, 5s));
  const ServerStats st = server->stats();
  EXPECT_EQ(st.invalid, 2u);
  EXPECT_EQ(st.wrong_model, 1u);
  EXPECT_EQ(st.unavailable, 1u);
  EXPECT_EQ(st.answered, 1u);
  const std::string metrics = server->MetricsText();
  for (const char* line :
       {"hilumi_server_requests_total{kind=\"policy\",code=\"invalid_argument\"} 2",
        "hilumi_server_refused_total{kind=\"policy\",cause=\"validation\"} 1",
        "hilumi_server_refused_total{kind=\"policy\",cause=\"bad_input\"} 1",
        "hilumi_server_refused_total{kind=\"policy\",cause=\"wrong_model\"} 1",
        "hilumi_server_requests_total{kind=\"advantage\",code=\"unavailable\"} 1",
        "hilumi_server_refused_total{kind=\"advantage\",cause=\"not_loaded\"} 1"}) {
    EXPECT_NE(metrics.find(line), std::string::npos) << line << "\n" << metrics;
  }
}

TEST_F(PoolTest, ARequestWhoseBudgetEndsInTheQueueIsNotRunAndIsCounted) {
  auto sp = Join();
  ServerOptions o;
  o.max_batch = 1;
  auto server = Serve(*sp, "slow", "latency_ms: 300", o);
  auto cp = Join();
  auto client = Client(*cp, {.client_id = "lab-a/st-1", .max_attempts = 1});
  ASSERT_TRUE(client->directory().WaitFor(msg::MODEL_POLICY, "v1", 1, 5s));
  std::promise<PolicyOutcome> first;
  client->SamplePolicy(MakePolicyRequest(60), 3000ms,
                       [&](PolicyOutcome out) { first.set_value(std::move(out)); });
  std::this_thread::sleep_for(50ms);  // the first is in the 300 ms model call
  const PolicyOutcome late = Ask(*client, MakePolicyRequest(61), 100ms, "slow");
  EXPECT_EQ(late.result.status().code(), StatusCode::kDeadlineExceeded);
  ASSERT_TRUE(first.get_future().get().result.ok());
  ASSERT_TRUE(WaitUntil([&] { return server->stats().expired == 1; }, 5s));
  EXPECT_EQ(server->stats().answered, 1u);
  EXPECT_EQ(server->stats().batches, 1u);  // the expired one never reached the model
  EXPECT_NE(server->MetricsText().find(
                "hilumi_server_refused_total{kind=\"policy\",cause=\"expired_in_queue\"} 1"),
            std::string::npos);
  // And the server goes on serving.
  EXPECT_TRUE(Ask(*client, MakePolicyRequest(62), 3000ms).result.ok());
}

TEST_F(PoolTest, AnAnnouncedVersionIsServedNextToTheOldOneThenTheOldIsDropped) {
  auto sp = Join();
  ServerOptions o;
  o.retire_after_ms = 2000;  // long enough for the v1 requests below on a slow (TSan) build
  o.heartbeat_ms = 50;
  auto server = Serve(*sp, "s1", "load_ms: 50", o);
  auto cp = Join();
  auto client = Client(*cp);
  ASSERT_TRUE(client->directory().WaitFor(msg::MODEL_POLICY, "v1", 1, 5s));
  auto announcer = cp->CreatePublisher<msg::ModelVersion>(transport::topics::kModelVersion);
  ASSERT_TRUE(announcer.ok());
  msg::ModelVersion mv;
  mv.model_version("v2");
  mv.kind(msg::MODEL_POLICY);
  mv.backend("synthetic");
  mv.round(2);
  mv.task("stack-cube");  // v1, loaded at start, has no task: v2 still replaces it
  ASSERT_TRUE((*announcer)->Publish(mv).ok());
  // While v2 loads and after, v1 keeps being answered.
  for (int i = 0; i < 5; ++i) {
    auto out = Ask(*client, MakePolicyRequest(60 + i, "v1"), 1000ms);
    ASSERT_TRUE(out.result.ok()) << out.result.status().ToString();
    EXPECT_EQ(out.result->model_version(), "v1");
  }
  ASSERT_TRUE(client->directory().WaitFor(msg::MODEL_POLICY, "v2", 1, 5s));
  auto out = Ask(*client, MakePolicyRequest(70, "v2"), 1000ms);
  ASSERT_TRUE(out.result.ok()) << out.result.status().ToString();
  EXPECT_EQ(out.result->model_version(), "v2");
  // v1 unused for retire_after_ms: dropped.
  ASSERT_TRUE(WaitUntil(
      [&] { return server->stats().policy_versions == std::vector<std::string>{"v2"}; }, 5s));
  EXPECT_TRUE(WaitUntil([&] { return server->stats().models_retired == 1; }, 3s));
  EXPECT_EQ(server->stats().load_failures, 0u);
}

TEST_F(PoolTest, ADrainingServerAnswersWhatItHoldsWhileNewRequestsGoElsewhere) {
  auto sp1 = Join();
  auto sp2 = Join();
  ServerOptions o;
  o.heartbeat_ms = 50;
  auto s1 = Serve(*sp1, "s1", "latency_ms: 500", o);
  auto cp = Join();
  auto client = Client(*cp);
  ASSERT_TRUE(client->directory().WaitFor(msg::MODEL_POLICY, "v1", 1, 5s));
  std::promise<PolicyOutcome> held;
  client->SamplePolicy(MakePolicyRequest(60), 3000ms,
                       [&](PolicyOutcome out) { held.set_value(std::move(out)); });
  auto s2 = Serve(*sp2, "s2", "latency_ms: 1", o);
  ASSERT_TRUE(client->directory().WaitFor(msg::MODEL_POLICY, "v1", 2, 5s));
  std::this_thread::sleep_for(50ms);  // the held request is in s1's model call
  std::thread drain([&] { s1->Drain(5000); });
  ASSERT_TRUE(
      WaitUntil([&] { return client->directory().Serving(msg::MODEL_POLICY, "v1").size() == 1; }));
  const auto fresh = Ask(*client, MakePolicyRequest(61), 2000ms);
  const auto first = held.get_future().get();
  drain.join();
  ASSERT_TRUE(first.result.ok()) << first.result.status().ToString();
  EXPECT_EQ(first.result->header().server_id(), "s1")
      << first.metrics.failover << " " << first.metrics.servers.size();
  ASSERT_TRUE(fresh.result.ok()) << fresh.result.status().ToString();
  EXPECT_EQ(fresh.result->header().server_id(), "s2");
  EXPECT_EQ(fresh.metrics.attempts, 1);
}

TEST_F(PoolTest, AHungServerIsLostAfterThreeSilentHeartbeatsAndItsRequestFailsOver) {
  auto sp1 = Join();
  auto sp2 = Join();
  ServerOptions o;
  o.heartbeat_ms = 50;
  o.hang_after_ms = 100;
  auto hung = Serve(*sp1, "hung", "latency_ms: 1500", o);
  auto cp = Join();
  auto client = Client(*cp);
  ASSERT_TRUE(client->directory().WaitFor(msg::MODEL_POLICY, "v1", 1, 5s));
  std::promise<PolicyOutcome> p;
  const auto start = std::chrono::steady_clock::now();
  client->SamplePolicy(MakePolicyRequest(60), 4000ms,
                       [&](PolicyOutcome out) { p.set_value(std::move(out)); });
  std::this_thread::sleep_for(50ms);
  auto healthy = Serve(*sp2, "ok", "latency_ms: 1", o);
  auto out = p.get_future().get();
  const auto took = std::chrono::steady_clock::now() - start;
  ASSERT_TRUE(out.result.ok()) << out.result.status().ToString();
  EXPECT_EQ(out.result->header().server_id(), "ok");
  EXPECT_EQ(out.metrics.servers, (std::vector<std::string>{"hung", "ok"}));
  EXPECT_NE(out.metrics.failover.find("'hung' lost"), std::string::npos) << out.metrics.failover;
  // hang_after (100) + 3 heartbeats (150) + sweep, well before the 2.4 s first-attempt timeout.
  EXPECT_LT(took, 1500ms);
  EXPECT_GE(client->directory().lost_count(), 1u);
  hung.reset();
}

TEST_F(PoolTest, AReplyToAnAbandonedAttemptIsNeverTakenAsTheAnswer) {
  // "slow" is the only server when the request goes out. Its model call
  // outlasts hang_after_ms, so its heartbeat stops and the client moves the
  // request to "fast"; then slow's call ends and its reply, still within the
  // first attempt's budget, reaches the client: it must be dropped.
  auto sp1 = Join();
  auto sp2 = Join();
  ServerOptions o;
  o.heartbeat_ms = 50;
  o.hang_after_ms = 100;
  auto slow = Serve(*sp1, "slow", "latency_ms: 700", o);
  auto cp = Join();
  auto client =
      Client(*cp, {.client_id = "lab-a/st-1", .max_attempts = 2, .first_attempt_share = 0.9});
  ASSERT_TRUE(client->directory().WaitFor(msg::MODEL_POLICY, "v1", 1, 5s));
  auto r = MakePolicyRequest(60);
  r.observation().state().position().x(0.5);
  std::promise<PolicyOutcome> p;
  client->SamplePolicy(r, 3000ms, [&](PolicyOutcome out) { p.set_value(std::move(out)); });
  auto fast = Serve(*sp2, "fast", "latency_ms: 1\nstep_m: 0.002", o);
  const auto out = p.get_future().get();
  ASSERT_TRUE(out.result.ok()) << out.result.status().ToString();
  EXPECT_EQ(out.result->header().server_id(), "fast");
  EXPECT_EQ(out.metrics.servers, (std::vector<std::string>{"slow", "fast"}));
  // The samples are this request's (state x = 0.5, fast's 2 mm step).
  EXPECT_NEAR(out.result->chunks()[0].actions()[0].position().x(), 0.502, 1e-9);
  ASSERT_TRUE(WaitUntil([&] { return client->stats().late_ignored == 1; }, 3s))
      << "slow's reply never came back; late_ignored = " << client->stats().late_ignored;
  // It did answer, within its budget (counted just after publishing).
  EXPECT_TRUE(WaitUntil([&] { return slow->stats().answered == 1; }, 3s));
  const PoolClientStats st = client->stats();
  EXPECT_EQ(st.ok, 1u);
  EXPECT_EQ(st.failovers, 1u);
  EXPECT_EQ(st.in_flight, 0u);
}

TEST_F(PoolTest, ARequestWaitsWithinItsBudgetForAServerToAppear) {
  auto cp = Join();
  auto client = Client(*cp);
  std::promise<PolicyOutcome> p;
  client->SamplePolicy(MakePolicyRequest(60), 3000ms,
                       [&](PolicyOutcome out) { p.set_value(std::move(out)); });
  std::this_thread::sleep_for(200ms);
  auto sp = Join();
  auto server = Serve(*sp, "late", "");
  auto out = p.get_future().get();
  ASSERT_TRUE(out.result.ok()) << out.result.status().ToString();
  EXPECT_EQ(client->stats().waited_for_server, 1u);
}

TEST_F(PoolTest, DestroyingTheClientAnswersEveryOpenRequestOnce) {
  // Two requests with an attempt in a slow server's model call, two waiting
  // for a version nobody serves, one refused at once (budget 0).
  auto sp = Join();
  auto server = Serve(*sp, "slow", "latency_ms: 400");
  auto cp = Join();
  auto client = Client(*cp);
  ASSERT_TRUE(client->directory().WaitFor(msg::MODEL_POLICY, "v1", 1, 5s));
  std::atomic<int> calls{0};
  auto count = [&](PolicyOutcome out) {
    EXPECT_FALSE(out.result.ok());
    ++calls;
  };
  client->SamplePolicy(MakePolicyRequest(60), 10000ms, count);
  client->SamplePolicy(MakePolicyRequest(61), 10000ms, count);
  client->SamplePolicy(MakePolicyRequest(62, "v9"), 10000ms, count);
  client->SamplePolicy(MakePolicyRequest(63, "v9"), 10000ms, count);
  client->SamplePolicy(MakePolicyRequest(64), 0ms, count);
  std::this_thread::sleep_for(100ms);  // the first two are in the model call
  client.reset();
  EXPECT_EQ(calls.load(), 5);
  std::this_thread::sleep_for(600ms);  // the slow server's replies arrive: nobody is called
  EXPECT_EQ(calls.load(), 5);
}

TEST_F(PoolTest, ASecondServerUnderAnIdInUseIsRefusedAndTheFirstKeepsServing) {
  auto sp = Join();
  auto first = Serve(*sp, "s1", "");
  auto cp = Join();
  auto client = Client(*cp);
  ASSERT_TRUE(client->directory().WaitFor(msg::MODEL_POLICY, "v1", 1, 5s));
  {
    auto other = Join();
    auto backend = CreateBackend("synthetic", YAML::Load("{}"));
    ASSERT_TRUE(backend.ok());
    ServerOptions o;
    o.server_id = "s1";
    o.id_check_ms = 200;
    o.models = {{"v2", msg::MODEL_POLICY, "", ""}};
    auto twin = Server::Create(*other, std::move(*backend), o);
    ASSERT_FALSE(twin.ok());
    EXPECT_EQ(twin.status().code(), StatusCode::kAlreadyExists);
    EXPECT_NE(twin.status().message().find("server id 's1' is in use by a server that is serving"),
              std::string::npos)
        << twin.status().message();
  }
  // The refused server published nothing under the id: the first one's
  // status instance is intact, its version is still listed, and it answers.
  std::this_thread::sleep_for(300ms);  // > 3 heartbeats: a lost server would show
  const auto views = client->directory().Serving(msg::MODEL_POLICY, "v1");
  ASSERT_EQ(views.size(), 1u);
  EXPECT_EQ(views[0].status.server_id(), "s1");
  EXPECT_TRUE(client->directory().Serving(msg::MODEL_POLICY, "v2").empty());
  const auto out = Ask(*client, MakePolicyRequest(60), 2000ms, "s1");
  ASSERT_TRUE(out.result.ok()) << out.result.status().ToString();
  EXPECT_EQ(out.result->model_version(), "v1");
}

TEST_F(PoolTest, ServesUpToSixteenVersionsOfAKindWithoutDroppingAnyAndRefusesASeventeenth) {
  auto sp = Join();
  ServerOptions o;
  o.retire_after_ms = 60000;
  for (int i = 1; i <= 16; ++i)
    o.models.push_back({"p" + std::to_string(i), msg::MODEL_POLICY, "", ""});
  auto server = Serve(*sp, "many", "", o);
  ASSERT_TRUE(server);
  auto cp = Join();
  auto client = Client(*cp);
  ASSERT_TRUE(client->directory().WaitFor(msg::MODEL_POLICY, "p16", 1, 5s));
  std::this_thread::sleep_for(300ms);  // several heartbeats: retirement runs on each
  for (int i = 1; i <= 16; ++i) {
    EXPECT_EQ(client->directory().Serving(msg::MODEL_POLICY, "p" + std::to_string(i)).size(), 1u)
        << "p" << i;
  }
  EXPECT_EQ(server->stats().models_retired, 0u);

  auto other = Join();
  auto backend = CreateBackend("synthetic", YAML::Load("{}"));
  ASSERT_TRUE(backend.ok());
  o.server_id = "too-many";
  o.id_check_ms = 20;
  o.models.push_back({"p17", msg::MODEL_POLICY, "", ""});
  auto refused = Server::Create(*other, std::move(*backend), o);
  ASSERT_FALSE(refused.ok());
  EXPECT_EQ(refused.status().code(), StatusCode::kFailedPrecondition);
  EXPECT_NE(refused.status().message().find("already serves 16 policy versions"), std::string::npos)
      << refused.status().message();
}

TEST_F(PoolTest, ARequestBeyondMaxInFlightFailsAtOnceAndIsNeverSent) {
  auto sp = Join();
  ServerOptions so;
  so.heartbeat_ms = 10;  // statuses keep arriving while the refusal is answered
  auto server = Serve(*sp, "slow", "latency_ms: 300", so);
  auto cp = Join();
  PoolClientOptions co;
  co.max_in_flight = 1;
  auto client = Client(*cp, co);
  ASSERT_TRUE(client->directory().WaitFor(msg::MODEL_POLICY, "v1", 1, 5s));
  std::promise<PolicyOutcome> first;
  client->SamplePolicy(MakePolicyRequest(60), 3000ms,
                       [&](PolicyOutcome o) { first.set_value(std::move(o)); });
  const PolicyOutcome second = Ask(*client, MakePolicyRequest(61), 3000ms);
  EXPECT_EQ(second.result.status().code(), StatusCode::kResourceExhausted)
      << second.result.status().ToString();
  EXPECT_EQ(second.metrics.attempts, 0);
  const PolicyOutcome one = first.get_future().get();
  ASSERT_TRUE(one.result.ok()) << one.result.status().ToString();
  std::this_thread::sleep_for(400ms);  // a wrongly sent second request would be answered by now
  EXPECT_EQ(server->stats().answered, 1u);
}

TEST_F(PoolTest, TheDirectoryForgetsALostServerAfterForgetAfterMs) {
  auto cp = Join();
  ServerDirectory::Options o;
  o.forget_after_ms = 300;
  auto directory = ServerDirectory::Create(*cp, o);
  ASSERT_TRUE(directory.ok());
  {
    auto sp = Join();
    auto server = Serve(*sp, "gone", "");
    ASSERT_TRUE((*directory)->WaitFor(msg::MODEL_POLICY, "v1", 1, 5s));
  }  // drained and destroyed: its status instance goes
  ASSERT_TRUE(WaitUntil(
      [&] {
        const auto v = (*directory)->Servers();
        return v.size() == 1 && !v[0].alive;  // still listed, as lost
      },
      5s));
  EXPECT_GE((*directory)->lost_count(), 1u);
  EXPECT_TRUE(WaitUntil([&] { return (*directory)->Servers().empty(); }, 5s));
}

}  // namespace
}  // namespace hilumi::inference
