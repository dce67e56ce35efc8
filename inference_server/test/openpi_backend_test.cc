// The openpi backend against tests/interop/openpi_standin.py, a stand-in
// openpi policy server that each test starts itself (fork + exec of
// /usr/bin/python3) on a free port; and the backend's config.
#include "hilumi/inference/openpi_backend.h"

#include <fcntl.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <poll.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <future>
#include <memory>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "backends.h"
#include "hilumi/base/json.h"
#include "hilumi/config/yaml.h"
#include "hilumi/inference/pool_client.h"
#include "hilumi/inference/server.h"
#include "hilumi/testing/temp_dir.h"
#include "hilumi/transport/inproc.h"
#include "openpi_client.h"
#include "test_requests.h"

namespace hilumi::inference {
namespace {

using Clock = std::chrono::steady_clock;

// One stand-in server process; killed (SIGKILL) when destroyed.
class StandIn {
 public:
  // Starts it with `args` (plus --stats-file) and waits for "listening <port>".
  static std::unique_ptr<StandIn> Start(std::vector<std::string> args) {
    static int count = 0;
    auto s = std::unique_ptr<StandIn>(new StandIn());
    s->stats_path_ = hilumi::testing::TempPath("openpi-stats-" + std::to_string(++count) + ".json");
    args.insert(args.begin(), {"/usr/bin/python3", HILUMI_OPENPI_STANDIN});
    args.insert(args.end(), {"--stats-file", s->stats_path_});
    std::vector<char*> argv;
    for (std::string& a : args) argv.push_back(a.data());
    argv.push_back(nullptr);
    int out[2];
    if (::pipe2(out, O_CLOEXEC) != 0) return nullptr;
    s->pid_ = ::fork();
    if (s->pid_ == 0) {
      ::dup2(out[1], STDOUT_FILENO);
      ::execv(argv[0], argv.data());
      ::_exit(127);
    }
    ::close(out[1]);
    s->out_fd_ = out[0];
    std::string line;
    const auto deadline = Clock::now() + std::chrono::seconds(30);
    while (line.find('\n') == std::string::npos && Clock::now() < deadline) {
      pollfd p{s->out_fd_, POLLIN, 0};
      if (::poll(&p, 1, 100) <= 0) continue;
      char buf[256];
      const ssize_t n = ::read(s->out_fd_, buf, sizeof(buf));
      if (n <= 0) break;
      line.append(buf, static_cast<size_t>(n));
    }
    if (line.rfind("listening ", 0) != 0) {
      ADD_FAILURE() << "the stand-in did not start: '" << line << "'";
      return nullptr;
    }
    s->port_ = std::stoi(line.substr(10));
    return s;
  }

  ~StandIn() {
    Kill();
    if (out_fd_ >= 0) ::close(out_fd_);
    std::remove(stats_path_.c_str());
  }

  int port() const { return port_; }
  std::string url() const { return "ws://127.0.0.1:" + std::to_string(port_); }
  void Kill() {
    if (pid_ <= 0) return;
    ::kill(pid_, SIGKILL);
    ::waitpid(pid_, nullptr, 0);
    pid_ = -1;
  }
  void Pause() { ::kill(pid_, SIGSTOP); }
  void Resume() { ::kill(pid_, SIGCONT); }

  // A counter from the stand-in's stats file (connections, requests, max_in_flight, ...).
  int64_t Stat(const std::string& key) const {
    std::ifstream in(stats_path_);
    std::stringstream text;
    text << in.rdbuf();
    auto json = ParseJson(text.str(), stats_path_);
    return json.ok() && json->contains(key) ? json->at(key).get<int64_t>() : -1;
  }

 private:
  StandIn() = default;
  pid_t pid_ = -1;
  int out_fd_ = -1;
  int port_ = 0;
  std::string stats_path_;
};

// A port that nothing listens on (bound once by the kernel's choice, then closed).
int UnusedPort() {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  ::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof(a));
  socklen_t len = sizeof(a);
  ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len);
  ::close(fd);
  return ntohs(a.sin_port);
}

OpenpiOptions FastOptions() {
  OpenpiOptions o;
  o.connections = 4;
  o.connect_timeout_ms = 5000;
  o.request_timeout_ms = 5000;
  o.reconnect_initial_ms = 20;
  o.reconnect_max_ms = 200;
  return o;
}

Result<std::unique_ptr<PolicyModel>> Load(const OpenpiOptions& o, const std::string& uri) {
  HILUMI_ASSIGN_OR_RETURN(std::unique_ptr<Backend> backend, CreateOpenpiBackend(o));
  return backend->LoadPolicy(ModelSpec{"pi05-r1", msg::MODEL_POLICY, uri, ""});
}

Result<std::vector<msg::ActionChunk>> SampleOne(PolicyModel& model, const msg::PolicyRequest& r) {
  const msg::PolicyRequest* batch[] = {&r};
  return std::move(model.Sample(batch)[0]);
}

double Seconds(Clock::time_point since) {
  return std::chrono::duration<double>(Clock::now() - since).count();
}

// The stand-in's action k for state s, worked out again here (its docstring).
msg::ActionPose Expected(const msg::ActionPose& s, uint32_t k) {
  msg::ActionPose p;
  p.position().x(s.position().x() + (k + 1) * 0.01);
  p.position().y(s.position().y() - (k + 1) * 0.01);
  p.position().z(s.position().z() + (k + 1) * 0.005);
  const double a = 0.05 * (k + 1), c = std::cos(a / 2), z = std::sin(a / 2);
  const msg::Quat& q = s.orientation();
  p.orientation().w(q.w() * c - q.z() * z);
  p.orientation().x(q.x() * c + q.y() * z);
  p.orientation().y(q.y() * c - q.x() * z);
  p.orientation().z(q.z() * c + q.w() * z);
  p.gripper(std::min(1.0, s.gripper() + 0.1 * (k + 1)));
  return p;
}

void ExpectChunkFollowsTheStandIn(const msg::ActionChunk& chunk, const msg::ActionPose& state,
                                  uint32_t length) {
  ASSERT_EQ(chunk.actions().size(), length);
  for (uint32_t k = 0; k < length; ++k) {
    const msg::ActionPose& a = chunk.actions()[k];
    const msg::ActionPose e = Expected(state, k);
    SCOPED_TRACE("action " + std::to_string(k));
    EXPECT_NEAR(a.position().x(), e.position().x(), 1e-6);
    EXPECT_NEAR(a.position().y(), e.position().y(), 1e-6);
    EXPECT_NEAR(a.position().z(), e.position().z(), 1e-6);
    EXPECT_NEAR(a.orientation().w(), e.orientation().w(), 1e-6);
    EXPECT_NEAR(a.orientation().x(), e.orientation().x(), 1e-6);
    EXPECT_NEAR(a.orientation().y(), e.orientation().y(), 1e-6);
    EXPECT_NEAR(a.orientation().z(), e.orientation().z(), 1e-6);
    EXPECT_NEAR(a.gripper(), e.gripper(), 1e-6);
  }
}

void ExpectError(const Status& s, StatusCode code, const std::string& words) {
  EXPECT_EQ(s.code(), code) << s.ToString();
  EXPECT_NE(s.message().find(words), std::string::npos) << s.message();
}

TEST(OpenpiBackend, SampleMakesNCallsOverAllConnectionsAtOnce) {
  auto server = StandIn::Start({"--delay-ms", "300"});
  ASSERT_TRUE(server);
  auto model = Load(FastOptions(), server->url());
  ASSERT_TRUE(model.ok()) << model.status().ToString();
  msg::PolicyRequest r = testing::MakePolicyRequest(60);
  r.num_samples(8);

  auto chunks = SampleOne(**model, r);

  ASSERT_TRUE(chunks.ok()) << chunks.status().ToString();
  EXPECT_EQ(chunks->size(), 8u);
  EXPECT_EQ(server->Stat("requests"), 8);
  EXPECT_EQ(server->Stat("connections"), 4);  // all opened by LoadPolicy, none reopened
  EXPECT_EQ(server->Stat("max_in_flight"), 4);
}

TEST(OpenpiBackend, EachRequestOfABatchGetsItsOwnNChunksMappedFromItsOwnState) {
  auto server = StandIn::Start({});
  ASSERT_TRUE(server);
  auto model = Load(FastOptions(), server->url());
  ASSERT_TRUE(model.ok()) << model.status().ToString();
  msg::PolicyRequest a = testing::MakePolicyRequest(60), b = testing::MakePolicyRequest(61);
  a.num_samples(3);
  b.num_samples(5);
  b.chunk_length(7);
  b.observation().state().position().x(-0.4);
  b.observation().state().orientation().w(std::cos(0.3));
  b.observation().state().orientation().x(std::sin(0.3));
  b.observation().state().gripper(0.05);
  const msg::PolicyRequest* batch[] = {&a, &b};

  auto results = (*model)->Sample(batch);

  ASSERT_EQ(results.size(), 2u);
  ASSERT_TRUE(results[0].ok() && results[1].ok());
  ASSERT_EQ(results[0]->size(), 3u);
  ASSERT_EQ(results[1]->size(), 5u);
  ExpectChunkFollowsTheStandIn((*results[0])[2], a.observation().state(), 20);
  ExpectChunkFollowsTheStandIn((*results[1])[4], b.observation().state(), 7);
}

TEST(OpenpiBackend, CustomColumnsAndDeltaPositionsInFloat64GiveTheSameAbsolutePoses) {
  auto server = StandIn::Start({"--action-dim", "12", "--layout", "9,8,7,6,5,4,3,2", "--positions",
                                "delta", "--action-dtype", "<f8"});
  ASSERT_TRUE(server);
  OpenpiOptions o = FastOptions();
  o.action_columns = {9, 8, 7, 6, 5, 4, 3, 2};
  o.action_positions = OpenpiPositions::kDelta;
  auto model = Load(o, server->url());
  ASSERT_TRUE(model.ok()) << model.status().ToString();
  const msg::PolicyRequest r = testing::MakePolicyRequest(60);

  auto chunks = SampleOne(**model, r);

  ASSERT_TRUE(chunks.ok()) << chunks.status().ToString();
  ExpectChunkFollowsTheStandIn(chunks->front(), r.observation().state(), 20);
}

TEST(OpenpiBackend, HorizonShorterThanTheChunkLengthIsInvalidArgument) {
  auto server = StandIn::Start({"--action-horizon", "10"});
  ASSERT_TRUE(server);
  auto model = Load(FastOptions(), server->url());
  ASSERT_TRUE(model.ok()) << model.status().ToString();

  auto chunks = SampleOne(**model, testing::MakePolicyRequest(60));  // T = 20

  ExpectError(chunks.status(), StatusCode::kInvalidArgument, "returns 10 actions per call");
}

TEST(OpenpiBackend, ErrorFrameIsAnErrorQuotingTheServerAndTheNextSampleSucceeds) {
  auto server = StandIn::Start({"--fail-prompt", "FAIL"});
  ASSERT_TRUE(server);
  auto model = Load(FastOptions(), server->url());
  ASSERT_TRUE(model.ok()) << model.status().ToString();
  msg::PolicyRequest bad = testing::MakePolicyRequest(60);
  bad.prompt("FAIL this one");

  auto failed = SampleOne(**model, bad);
  auto next = SampleOne(**model, testing::MakePolicyRequest(61));

  ExpectError(failed.status(), StatusCode::kInternal,
              "answered with an error: Traceback (most recent call last)");
  ExpectError(failed.status(), StatusCode::kInternal,
              "RuntimeError: stand-in policy failed on purpose");
  ASSERT_TRUE(next.ok()) << next.status().ToString();
  EXPECT_EQ(next->size(), 10u);
}

TEST(OpenpiBackend, ImagesOfAnotherSizeThanThePolicyWantsAreRefusedByTheServer) {
  auto server = StandIn::Start({});
  ASSERT_TRUE(server);
  OpenpiOptions o = FastOptions();
  o.image_width = 160;
  o.image_height = 120;
  auto model = Load(o, server->url());
  ASSERT_TRUE(model.ok()) << model.status().ToString();

  auto chunks = SampleOne(**model, testing::MakePolicyRequest(60));

  ExpectError(chunks.status(), StatusCode::kInternal,
              "observation/image: expected shape (224, 224, 3), got (120, 160, 3)");
}

TEST(OpenpiBackend, ServerRestartedOnTheSamePortServesTheNextSample) {
  auto server = StandIn::Start({});
  ASSERT_TRUE(server);
  auto model = Load(FastOptions(), server->url());
  ASSERT_TRUE(model.ok()) << model.status().ToString();
  ASSERT_TRUE(SampleOne(**model, testing::MakePolicyRequest(60)).ok());
  const int port = server->port();
  server->Kill();
  auto restarted = StandIn::Start({"--port", std::to_string(port)});
  ASSERT_TRUE(restarted);

  auto chunks = SampleOne(**model, testing::MakePolicyRequest(61));

  ASSERT_TRUE(chunks.ok()) << chunks.status().ToString();
  EXPECT_EQ(restarted->Stat("requests"), 10);
}

TEST(OpenpiBackend, ServerGoneIsUnavailableAtOnceAndServedAgainAfterItComesBack) {
  auto server = StandIn::Start({});
  ASSERT_TRUE(server);
  auto model = Load(FastOptions(), server->url());
  ASSERT_TRUE(model.ok()) << model.status().ToString();
  const int port = server->port();
  server->Kill();

  const auto start = Clock::now();
  auto gone = SampleOne(**model, testing::MakePolicyRequest(60));
  const double seconds = Seconds(start);
  auto back = StandIn::Start({"--port", std::to_string(port)});
  ASSERT_TRUE(back);
  auto served = SampleOne(**model, testing::MakePolicyRequest(61));

  ExpectError(gone.status(), StatusCode::kUnavailable, "Connection refused");
  EXPECT_LT(seconds, 1.0);
  EXPECT_TRUE(served.ok()) << served.status().ToString();
}

// The wait an OpenpiConnection announces when it refuses to reconnect yet
// ("not reconnecting for another N ms after: ..."), -1 if the status is not that.
int64_t AnnouncedWaitMs(const Status& s) {
  const std::string marker = "not reconnecting for another ";
  const size_t at = s.message().find(marker);
  if (s.code() != StatusCode::kUnavailable || at == std::string::npos) return -1;
  return std::stoll(s.message().substr(at + marker.size()));
}

// Accepts TCP connections on a loopback port and closes each at once (a
// websocket handshake against it fails), counting them.
class CountingListener {
 public:
  CountingListener() {
    fd_ = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    EXPECT_EQ(::bind(fd_, reinterpret_cast<sockaddr*>(&a), sizeof(a)), 0);
    EXPECT_EQ(::listen(fd_, 16), 0);
    socklen_t len = sizeof(a);
    ::getsockname(fd_, reinterpret_cast<sockaddr*>(&a), &len);
    port_ = ntohs(a.sin_port);
  }
  ~CountingListener() { ::close(fd_); }
  int port() const { return port_; }
  // Accepts and closes what is waiting now; returns the total so far.
  int Drain() {
    pollfd p{fd_, POLLIN, 0};
    while (::poll(&p, 1, 50) > 0) {
      const int c = ::accept(fd_, nullptr, nullptr);
      if (c < 0) break;
      ::close(c);
      ++accepted_;
    }
    return accepted_;
  }

 private:
  int fd_ = -1;
  int port_ = 0;
  int accepted_ = 0;
};

TEST(OpenpiConnection, FailedOpensBackOffDoublingUpToTheMaximumAndARefusedOpenMakesNoAttempt) {
  CountingListener listener;
  internal::ConnectionOptions o;
  o.server = *internal::ParseWsUrl("ws://127.0.0.1:" + std::to_string(listener.port()));
  o.connect_timeout = std::chrono::milliseconds(150);  // shorter than every wait below
  o.reconnect_initial = std::chrono::milliseconds(400);
  o.reconnect_max = std::chrono::milliseconds(1000);
  internal::OpenpiConnection c(o);

  // Each failed open is followed by a refusal that names the wait, and the
  // refusal is not a connection attempt. The waits: 400, 800, then 1000 (max).
  const int64_t expected[] = {400, 800, 1000, 1000};
  int attempts = 0;
  for (int64_t wait : expected) {
    SCOPED_TRACE("after failed open " + std::to_string(attempts + 1));
    // Nothing answers the handshake, so the open fails after connect_timeout;
    // from the second round on, Open() first sleeps out the rest of the
    // previous wait (it is less than connect_timeout away).
    const Status failed = c.Open();
    EXPECT_FALSE(failed.ok());
    EXPECT_EQ(AnnouncedWaitMs(failed), -1) << failed.ToString();  // a real attempt
    EXPECT_EQ(listener.Drain(), ++attempts);
    const Status refused = c.Open();
    const int64_t announced = AnnouncedWaitMs(refused);
    EXPECT_LE(announced, wait) << refused.ToString();
    EXPECT_GT(announced, wait - 150) << refused.ToString();  // more than connect_timeout left
    EXPECT_EQ(listener.Drain(), attempts);
    // Sleep to within connect_timeout of the next attempt: the next Open()
    // then waits the rest and tries.
    std::this_thread::sleep_for(std::chrono::milliseconds(announced - 100));
  }
}

TEST(OpenpiConnection, ASuccessfulOpenResetsTheBackoff) {
  const int port = UnusedPort();
  internal::ConnectionOptions o;
  o.server = *internal::ParseWsUrl("ws://127.0.0.1:" + std::to_string(port));
  o.connect_timeout = std::chrono::milliseconds(2000);
  o.reconnect_initial = std::chrono::milliseconds(300);
  o.reconnect_max = std::chrono::milliseconds(5000);
  internal::OpenpiConnection c(o);
  // Three refused opens (nothing listens): the next wait would be 2400 ms.
  for (int i = 0; i < 3; ++i) EXPECT_FALSE(c.Open().ok());
  auto server = StandIn::Start({"--port", std::to_string(port)});
  ASSERT_TRUE(server);
  const Status opened = c.Open();  // waits out 1200 ms (within connect_timeout), then opens
  ASSERT_TRUE(opened.ok()) << opened.ToString();
  server->Kill();
  c.Close();
  EXPECT_FALSE(c.Open().ok());  // refused again: the first failure since the success
  // Reset, the wait before the next attempt is 300 ms, which Open() sleeps
  // out and then tries. Without the reset it would be 2400 ms, more than
  // connect_timeout, and Open() would refuse at once.
  const auto start = Clock::now();
  EXPECT_FALSE(c.Open().ok());
  const double waited_ms = Seconds(start) * 1000;
  EXPECT_GE(waited_ms, 290);
  EXPECT_LT(waited_ms, 1200);  // not the 2400 ms the doubling would have reached
}

// A serial openpi server at 100 ms per call makes one request (N = 10 calls)
// a 1 s model call, longer than hang_after_ms 300: the steps it completes
// keep the hilumi server from being taken for hung, so the request is
// answered by the first attempt and the server is never lost.
TEST(OpenpiServer, AModelCallOfManyStepsIsNotHungWhileItsStepsEnd) {
  auto standin = StandIn::Start({"--serial", "--delay-ms", "100"});
  ASSERT_TRUE(standin);
  auto bus = std::make_shared<transport::InProcessBus>();
  auto join = [&] {
    transport::ParticipantOptions o;
    o.vendor = transport::Vendor::kInProcess;
    o.bus = bus;
    auto p = transport::Participant::Create(o);
    EXPECT_TRUE(p.ok());
    return p.ok() ? std::move(*p) : nullptr;
  };
  auto sp = join();
  OpenpiOptions oo = FastOptions();
  oo.connections = 1;
  auto backend = CreateOpenpiBackend(oo);
  ASSERT_TRUE(backend.ok()) << backend.status().ToString();
  ServerOptions so;
  so.server_id = "op-1";
  so.heartbeat_ms = 50;
  so.hang_after_ms = 300;
  so.id_check_ms = 20;
  so.models = {{"pi05", msg::MODEL_POLICY, standin->url(), ""}};
  auto server = Server::Create(*sp, std::move(*backend), so);
  ASSERT_TRUE(server.ok()) << server.status().ToString();
  auto cp = join();
  auto client = PoolClient::Create(*cp, {.client_id = "lab/st-1"}, nullptr);
  ASSERT_TRUE(client.ok());
  ASSERT_TRUE(
      (*client)->directory().WaitFor(msg::MODEL_POLICY, "pi05", 1, std::chrono::seconds(5)));
  std::promise<PolicyOutcome> done;
  (*client)->SamplePolicy(testing::MakePolicyRequest(60, "pi05"), std::chrono::milliseconds(8000),
                          [&](PolicyOutcome o) { done.set_value(std::move(o)); });
  const PolicyOutcome out = done.get_future().get();
  ASSERT_TRUE(out.result.ok()) << out.result.status().ToString();
  EXPECT_EQ(out.result->chunks().size(), 10u);
  EXPECT_GE(out.result->model_ms(), 900.0);  // ten serial calls of 100 ms
  EXPECT_EQ(out.metrics.attempts, 1);
  EXPECT_EQ((*client)->directory().lost_count(), 0u);
}

TEST(OpenpiBackend, StoppedServerIsDeadlineExceededWithinTheRequestTimeout) {
  auto server = StandIn::Start({});
  ASSERT_TRUE(server);
  OpenpiOptions o = FastOptions();
  o.request_timeout_ms = 400;
  auto model = Load(o, server->url());
  ASSERT_TRUE(model.ok()) << model.status().ToString();
  server->Pause();  // the kernel still accepts bytes; no reply ever comes

  const auto start = Clock::now();
  auto chunks = SampleOne(**model, testing::MakePolicyRequest(60));
  const double seconds = Seconds(start);
  server->Resume();

  ExpectError(chunks.status(), StatusCode::kDeadlineExceeded,
              "waiting for the reply missed its deadline (request_timeout_ms 400)");
  EXPECT_GE(seconds, 0.39);
  EXPECT_LT(seconds, 1.5);
}

TEST(OpenpiBackend, SlowReplyIsDeadlineExceededNotAHang) {
  auto server = StandIn::Start({"--mode", "slow", "--slow-ms", "20000"});
  ASSERT_TRUE(server);
  OpenpiOptions o = FastOptions();
  o.request_timeout_ms = 300;
  auto model = Load(o, server->url());
  ASSERT_TRUE(model.ok()) << model.status().ToString();

  const auto start = Clock::now();
  auto chunks = SampleOne(**model, testing::MakePolicyRequest(60));

  ExpectError(chunks.status(), StatusCode::kDeadlineExceeded,
              "missed its deadline (request_timeout_ms 300)");
  EXPECT_LT(Seconds(start), 1.5);
}

TEST(OpenpiBackend, LoadPolicyMissesTheConnectDeadlineWithoutAMetadataFrame) {
  auto server = StandIn::Start({"--mode", "no-metadata"});
  ASSERT_TRUE(server);
  OpenpiOptions o = FastOptions();
  o.connect_timeout_ms = 300;

  const auto start = Clock::now();
  auto model = Load(o, server->url());

  ASSERT_FALSE(model.ok());
  ExpectError(model.status(), StatusCode::kDeadlineExceeded,
              "waiting for the metadata frame missed its deadline (connect_timeout_ms 300)");
  EXPECT_LT(Seconds(start), 1.5);
}

TEST(OpenpiBackend, LoadPolicyWithNothingListeningIsUnavailable) {
  auto model = Load(FastOptions(), "ws://127.0.0.1:" + std::to_string(UnusedPort()));
  ASSERT_FALSE(model.ok());
  ExpectError(model.status(), StatusCode::kUnavailable, "model pi05-r1: connection 1 of 4");
  ExpectError(model.status(), StatusCode::kUnavailable, "connect: Connection refused");
}

TEST(OpenpiBackend, ApiKeyIsSentAsAuthorizationHeaderAndAWrongOneIsRefused) {
  auto server = StandIn::Start({"--api-key", "s3cret"});
  ASSERT_TRUE(server);
  OpenpiOptions o = FastOptions();
  o.api_key = "s3cret";
  auto model = Load(o, server->url());
  o.api_key = "wrong";
  auto wrong = Load(o, server->url());
  o.api_key = "";
  auto none = Load(o, server->url());

  ASSERT_TRUE(model.ok()) << model.status().ToString();
  EXPECT_TRUE(SampleOne(**model, testing::MakePolicyRequest(60)).ok());
  ExpectError(wrong.status(), StatusCode::kUnavailable,
              "declined the websocket upgrade: HTTP 401 Unauthorized: missing or wrong api key");
  ExpectError(none.status(), StatusCode::kUnavailable, "HTTP 401");
}

TEST(OpenpiBackend, SpecUriByHostNameOverridesTheConfiguredUrlAndTheModelOutlivesTheBackend) {
  auto server = StandIn::Start({});
  ASSERT_TRUE(server);
  OpenpiOptions o = FastOptions();
  o.url = "ws://127.0.0.1:" + std::to_string(UnusedPort());
  auto backend = CreateOpenpiBackend(o);
  ASSERT_TRUE(backend.ok());
  const std::string by_name = "ws://localhost:" + std::to_string(server->port());
  auto model = (*backend)->LoadPolicy({"v2", msg::MODEL_POLICY, by_name, ""});
  ASSERT_TRUE(model.ok()) << model.status().ToString();
  backend->reset();

  EXPECT_TRUE(SampleOne(**model, testing::MakePolicyRequest(60)).ok());
}

TEST(OpenpiBackend, LoadAdvantageIsUnimplemented) {
  auto backend = CreateOpenpiBackend(FastOptions());
  ASSERT_TRUE(backend.ok());
  auto scorer = (*backend)->LoadAdvantage({"a1", msg::MODEL_ADVANTAGE, "ws://127.0.0.1:1", ""});
  ASSERT_FALSE(scorer.ok());
  ExpectError(scorer.status(), StatusCode::kUnimplemented, "openpi serves policies only");
}

TEST(OpenpiBackend, LoadPolicyWithoutAnyWsUrlIsInvalidArgument) {
  auto backend = CreateOpenpiBackend(FastOptions());
  ASSERT_TRUE(backend.ok());
  auto none = (*backend)->LoadPolicy({"v1", msg::MODEL_POLICY, "/models/v1.bin", ""});
  auto http = (*backend)->LoadPolicy({"v1", msg::MODEL_POLICY, "http://gpu:8000", ""});
  auto tls = (*backend)->LoadPolicy({"v1", msg::MODEL_POLICY, "wss://gpu:8000", ""});
  ExpectError(none.status(), StatusCode::kInvalidArgument, "the backend config has no url");
  ExpectError(http.status(), StatusCode::kInvalidArgument, "is not a ws:// url");
  ExpectError(tls.status(), StatusCode::kInvalidArgument, "wss:// (TLS) is not supported");
}

Result<OpenpiOptions> Parse(const std::string& yaml) {
  HILUMI_ASSIGN_OR_RETURN(YAML::Node node, config::LoadString(yaml, "test.yaml"));
  return ParseOpenpiOptions(node);
}

TEST(OpenpiConfig, DefaultsAreTheDocumentedOnes) {
  auto o = Parse("");
  ASSERT_TRUE(o.ok()) << o.status().ToString();
  EXPECT_EQ(o->url, "");
  EXPECT_EQ(o->connections, 10u);
  EXPECT_EQ(o->connect_timeout_ms, 3000u);
  EXPECT_EQ(o->request_timeout_ms, 5000u);
  EXPECT_EQ(o->reconnect_initial_ms, 100u);
  EXPECT_EQ(o->reconnect_max_ms, 5000u);
  EXPECT_EQ(o->image_width, 224u);
  EXPECT_EQ(o->image_height, 224u);
  EXPECT_EQ(o->image_key, "observation/image");
  EXPECT_EQ(o->wrist_image_key, "observation/wrist_image");
  EXPECT_EQ(o->state_key, "observation/state");
  EXPECT_EQ(o->prompt_key, "prompt");
  EXPECT_EQ(o->action_columns, (std::array<uint32_t, 8>{0, 1, 2, 3, 4, 5, 6, 7}));
  EXPECT_EQ(o->action_positions, OpenpiPositions::kAbsolute);
}

TEST(OpenpiConfig, ReadsEveryKey) {
  ::setenv("HILUMI_TEST_OPENPI_KEY", "from-env", 1);
  auto o = Parse(
      "url: ws://gpu-box:8000/policy\napi_key_env: HILUMI_TEST_OPENPI_KEY\nconnections: 3\n"
      "connect_timeout_ms: 100\nrequest_timeout_ms: 200\nreconnect_initial_ms: 10\n"
      "reconnect_max_ms: 20\nimage_width: 256\nimage_height: 192\nimage_key: cam/base\n"
      "wrist_image_key: ''\nstate_key: state\nprompt_key: task\n"
      "action_columns: [7, 6, 5, 4, 3, 2, 1, 0]\naction_positions: delta\n");
  ASSERT_TRUE(o.ok()) << o.status().ToString();
  EXPECT_EQ(o->url, "ws://gpu-box:8000/policy");
  EXPECT_EQ(o->api_key, "from-env");
  EXPECT_EQ(o->connections, 3u);
  EXPECT_EQ(o->request_timeout_ms, 200u);
  EXPECT_EQ(o->reconnect_max_ms, 20u);
  EXPECT_EQ(o->image_height, 192u);
  EXPECT_EQ(o->image_key, "cam/base");
  EXPECT_EQ(o->wrist_image_key, "");
  EXPECT_EQ(o->prompt_key, "task");
  EXPECT_EQ(o->action_columns, (std::array<uint32_t, 8>{7, 6, 5, 4, 3, 2, 1, 0}));
  EXPECT_EQ(o->action_positions, OpenpiPositions::kDelta);
}

TEST(OpenpiConfig, RefusesUnknownKeysAndBadValuesNamingThem) {
  const std::pair<const char*, const char*> cases[] = {
      {"conections: 4", "unknown key 'conections'"},
      {"url: http://gpu:8000", "does not start with ws://"},
      {"url: ws://gpu:99999", "port '99999' is not 1..65535"},
      {"connections: 0", "connections must be 1..64, got 0"},
      {"connections: 65", "connections must be 1..64"},
      {"request_timeout_ms: 0", "request_timeout_ms must be 1..600000"},
      {"reconnect_initial_ms: 500\nreconnect_max_ms: 100", "reconnect_max_ms must be"},
      {"image_width: 0", "image_width and image_height must be 1..4096"},
      {"action_columns: [0, 1, 2, 3, 4, 5, 6]", "action_columns (line 1) must be a list of 8"},
      {"action_columns: [0, 1, 2, 3, 4, 5, 6, x]", "action_columns (line 1)[7] must be a column"},
      {"action_columns: [0, 1, 2, 3, 4, 5, 6, 6]", "8 different columns"},
      {"action_positions: relative", "must be absolute or delta, got 'relative'"},
      {"state_key: prompt", "observation key 'prompt' is used twice"},
      {"api_key: a\napi_key_env: B", "give api_key or api_key_env, not both"},
      {"api_key_env: HILUMI_TEST_OPENPI_UNSET", "HILUMI_TEST_OPENPI_UNSET, which is not set"},
      {"api_key: 'two words'", "api_key must be printable ASCII without spaces"},
  };
  for (const auto& [yaml, words] : cases) {
    auto o = Parse(yaml);
    ASSERT_FALSE(o.ok()) << yaml;
    ExpectError(o.status(), StatusCode::kInvalidArgument, words);
  }
}

TEST(OpenpiConfig, RegistryBuildsTheOpenpiBackendByName) {
  auto names = BackendNames();
  EXPECT_NE(std::find(names.begin(), names.end(), "openpi"), names.end());
  auto backend = CreateBackend("openpi", YAML::Load("url: ws://127.0.0.1:8000"));
  ASSERT_TRUE(backend.ok()) << backend.status().ToString();
  EXPECT_EQ((*backend)->name(), "openpi");
}

}  // namespace
}  // namespace hilumi::inference
