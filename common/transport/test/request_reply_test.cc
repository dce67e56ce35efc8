#include "hilumi/transport/request_reply.h"

#include <gtest/gtest.h>

#include <atomic>
#include <future>

#include "hilumi/transport/inproc.h"
#include "hilumi/transport/topics.h"
#include "test_util.h"

namespace hilumi::transport {
namespace {

using PolicyRequester = Requester<msg::PolicyRequest, msg::PolicySamples>;
using PolicyReplier = Replier<msg::PolicyRequest, msg::PolicySamples>;
using namespace std::chrono_literals;

class RequestReplyTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ParticipantOptions o;
    o.vendor = Vendor::kInProcess;
    o.bus = std::make_shared<InProcessBus>();
    participant_ = std::move(Participant::Create(o)).value();
  }

  std::unique_ptr<PolicyReplier> Server(const std::string& id, msg::ReplyCode code = msg::REPLY_OK,
                                        std::atomic<int>* calls = nullptr) {
    auto r = PolicyReplier::Create(
        *participant_, {id, topics::kPolicyRequest, topics::kPolicySamples},
        [code, calls](const msg::PolicyRequest& req, PolicyReplier::ReplyFn reply) {
          if (calls != nullptr) ++*calls;
          msg::PolicySamples out;
          out.model_version(req.model_version());
          out.header().code(code);
          if (code != msg::REPLY_OK) out.header().error("busy");
          out.chunks().resize(req.num_samples());
          EXPECT_TRUE(reply(out).ok());
        });
    EXPECT_TRUE(r.ok()) << r.status().ToString();
    return std::move(r).value();
  }

  std::unique_ptr<PolicyRequester> Client(const std::string& id) {
    auto r = PolicyRequester::Create(*participant_,
                                     {id, topics::kPolicyRequest, topics::kPolicySamples});
    EXPECT_TRUE(r.ok());
    return std::move(r).value();
  }

  static msg::PolicyRequest Request(uint32_t n = 10) {
    msg::PolicyRequest req;
    req.num_samples(n);
    req.chunk_length(20);
    req.model_version("r1");
    return req;
  }

  std::unique_ptr<Participant> participant_;
};

TEST_F(RequestReplyTest, ReplyCarriesCorrelationFields) {
  auto server = Server("srv-1");
  auto client = Client("lab-a/st-1");
  auto reply = client->Call(Request(10), "srv-1", 2s);
  ASSERT_TRUE(reply.ok()) << reply.status().ToString();
  EXPECT_EQ(reply->chunks().size(), 10u);
  EXPECT_EQ(reply->header().server_id(), "srv-1");
  EXPECT_EQ(reply->header().client_id(), "lab-a/st-1");
  EXPECT_EQ(reply->header().request_id(), 1u);
  EXPECT_GT(reply->header().sent_ns(), 0);
}

TEST_F(RequestReplyTest, OnlyTheAddressedServerAnswers) {
  std::atomic<int> calls_a{0}, calls_b{0};
  auto a = Server("srv-a", msg::REPLY_OK, &calls_a);
  auto b = Server("srv-b", msg::REPLY_OK, &calls_b);
  auto client = Client("st");
  for (int i = 0; i < 5; ++i) {
    auto reply = client->Call(Request(), "srv-b", 2s);
    ASSERT_TRUE(reply.ok());
    EXPECT_EQ(reply->header().server_id(), "srv-b");
  }
  EXPECT_EQ(calls_a.load(), 0);
  EXPECT_EQ(calls_b.load(), 5);
  EXPECT_EQ(a->requests_for_others(), 5u);
}

TEST_F(RequestReplyTest, NoServerMeansDeadlineExceeded) {
  auto client = Client("st");
  const auto start = std::chrono::steady_clock::now();
  auto reply = client->Call(Request(), "nobody", 100ms);
  EXPECT_EQ(reply.status().code(), StatusCode::kDeadlineExceeded);
  EXPECT_GE(std::chrono::steady_clock::now() - start, 100ms);
  EXPECT_EQ(client->pending(), 0u);
}

TEST_F(RequestReplyTest, ReplyErrorCodeBecomesStatus) {
  auto server = Server("srv", msg::REPLY_OVERLOADED);
  auto client = Client("st");
  auto reply = client->Call(Request(), "srv", 2s);
  EXPECT_EQ(reply.status().code(), StatusCode::kUnavailable);
  EXPECT_NE(reply.status().message().find("busy"), std::string::npos);
}

TEST_F(RequestReplyTest, RepliesForOtherClientsAreIgnored) {
  auto server = Server("srv");
  auto c1 = Client("st-1");
  auto c2 = Client("st-2");
  auto r1 = c1->Call(Request(2), "srv", 2s);
  auto r2 = c2->Call(Request(3), "srv", 2s);
  ASSERT_TRUE(r1.ok());
  ASSERT_TRUE(r2.ok());
  // Both requests have id 1 at their clients; each got its own reply.
  EXPECT_EQ(r1->chunks().size(), 2u);
  EXPECT_EQ(r2->chunks().size(), 3u);
}

TEST_F(RequestReplyTest, CallbackMaySendAgainToAnotherServer) {
  auto backup = Server("srv-2");
  auto client = Client("st");
  std::promise<std::string> answered_by;
  ASSERT_TRUE(client
                  ->Send(Request(), "srv-dead", 50ms,
                         [&](Result<msg::PolicySamples> first) {
                           EXPECT_EQ(first.status().code(), StatusCode::kDeadlineExceeded);
                           auto resent = client->Send(
                               Request(), "srv-2", 2s, [&](Result<msg::PolicySamples> second) {
                                 answered_by.set_value(second.ok() ? second->header().server_id()
                                                                   : second.status().ToString());
                               });
                           EXPECT_TRUE(resent.ok());
                         })
                  .ok());
  auto future = answered_by.get_future();
  ASSERT_EQ(future.wait_for(5s), std::future_status::ready);
  EXPECT_EQ(future.get(), "srv-2");
}

TEST_F(RequestReplyTest, DestroyingRequesterFailsPendingRequests) {
  auto client = Client("st");
  std::promise<StatusCode> code;
  ASSERT_TRUE(client
                  ->Send(Request(), "nobody", 60s,
                         [&](Result<msg::PolicySamples> r) { code.set_value(r.status().code()); })
                  .ok());
  client.reset();
  EXPECT_EQ(code.get_future().get(), StatusCode::kUnavailable);
}

TEST_F(RequestReplyTest, RejectsBadArguments) {
  EXPECT_FALSE(
      PolicyRequester::Create(*participant_, {"", topics::kPolicyRequest, topics::kPolicySamples})
          .ok());
  auto client = Client("st");
  EXPECT_EQ(client->Send(Request(), "x", 0ms, [](Result<msg::PolicySamples>) {}).status().code(),
            StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace hilumi::transport
