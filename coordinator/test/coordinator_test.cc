// The coordinator service over the in-process transport, driven by a small
// stand-in station (lease requests, segment uploads, lease returns) written
// for these tests.
#include "hilumi/coordinator/coordinator.h"

#include <gtest/gtest.h>
#include <httplib.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <future>
#include <initializer_list>
#include <map>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "hilumi/base/file_util.h"
#include "hilumi/base/json.h"
#include "hilumi/dataset/hdf5_episode.h"
#include "hilumi/dataset/manifest.h"
#include "hilumi/testing/temp_dir.h"
#include "hilumi/transport/inproc.h"
#include "hilumi/transport/request_reply.h"
#include "hilumi/transport/segment_transfer.h"
#include "hilumi/transport/topics.h"
#include "stand_in_station.h"

namespace hilumi::coordinator {
namespace {

using namespace std::chrono_literals;
namespace fs = std::filesystem;
namespace topics = transport::topics;
using testing::AddSitesWithStations;
using testing::StandInStation;
const Actor kAdmin{"admin:test"};

template <typename F>
bool WaitUntil(F done, std::chrono::milliseconds limit = 10s) {
  const auto end = std::chrono::steady_clock::now() + limit;
  while (!done()) {
    if (std::chrono::steady_clock::now() >= end) return false;
    std::this_thread::sleep_for(10ms);
  }
  return true;
}

class CoordinatorTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = hilumi::testing::FreshTempDir("coordinator");
    fs::create_directories(dir_ + "/station");
    StartCoordinator();
  }

  void StartCoordinator() {
    coordinator_.reset();
    cp_ = Join();
    CoordinatorOptions o;
    o.ledger_path = dir_ + "/ledger.db";
    o.data_dir = dir_ + "/data";
    o.tick_ms = 50;
    o.admin_token = "s3cret";
    auto c = Coordinator::Create(*cp_, o);
    ASSERT_TRUE(c.ok()) << c.status().ToString();
    coordinator_ = std::move(*c);
  }

  std::unique_ptr<transport::Participant> Join() {
    transport::ParticipantOptions o;
    o.vendor = transport::Vendor::kInProcess;
    o.bus = bus_;
    auto p = transport::Participant::Create(o);
    EXPECT_TRUE(p.ok());
    return p.ok() ? std::move(*p) : nullptr;
  }

  uint32_t PlanAndStart(uint32_t budget, uint32_t lease_frames = 10) {
    AddSitesWithStations(*coordinator_, {"a", "b"});
    RoundPlan p;
    p.task = "stack";
    p.budget = budget;
    p.sites = {"a", "b"};
    p.order = StreamOrder::kParallel;
    p.lease_frames = lease_frames;
    auto r = coordinator_->Plan(p, kAdmin);
    EXPECT_TRUE(r.ok()) << r.status().ToString();
    EXPECT_TRUE(coordinator_->Start(*r, kAdmin).ok());
    return *r;
  }

  std::shared_ptr<transport::InProcessBus> bus_ = std::make_shared<transport::InProcessBus>();
  std::string dir_;
  std::unique_ptr<transport::Participant> cp_;
  std::unique_ptr<Coordinator> coordinator_;
};

TEST_F(CoordinatorTest, TwoSitesFillARoundExactlyAndItBecomesReadyWithManifests) {
  const uint32_t round = PlanAndStart(24);  // 12 frames per site and stream
  // Queued behind it: an aborted round 2, then round 3 to start once the
  // latest round before it that was not aborted (round 1) is ready.
  RoundPlan next;
  next.task = "stack";
  next.budget = 10;
  next.sites = {"a", "b"};
  auto r2 = coordinator_->Plan(next, kAdmin);
  ASSERT_TRUE(r2.ok());
  ASSERT_TRUE(coordinator_->Abort(*r2, kAdmin, "planned by mistake").ok());
  next.start_when_previous_ready = true;
  auto r3 = coordinator_->Plan(next, kAdmin);
  ASSERT_TRUE(r3.ok());
  auto sp = Join();
  StandInStation a(*sp, "a", "a/st1", dir_ + "/station");
  StandInStation b(*sp, "b", "b/st1", dir_ + "/station");
  int n = 0;
  for (msg::Stream stream : {msg::STREAM_ADVANTAGE, msg::STREAM_POLICY}) {
    for (StandInStation* st : {&a, &b}) {
      // 10 then 2: the lease size, then what is left of the site's share.
      for (uint32_t want : {10u, 10u}) {
        auto lease = st->Lease(round, stream, want);
        ASSERT_TRUE(lease.ok()) << lease.status().ToString();
        ASSERT_GT(lease->frames_granted(), 0u);
        auto ack = st->Upload(*lease, lease->frames_granted(), "s" + std::to_string(++n));
        ASSERT_TRUE(ack.ok()) << ack.status().ToString();
        EXPECT_EQ(ack->code(), msg::ACK_STORED);
        EXPECT_EQ(ack->frames_counted(), lease->frames_granted());
        EXPECT_EQ(ack->epoch(), coordinator_->epoch());
      }
      auto none = st->Lease(round, stream, 1);
      ASSERT_TRUE(none.ok());
      EXPECT_EQ(none->frames_granted(), 0u);
      // The share is used up, or (the last one) the round is already sealing.
      EXPECT_FALSE(none->header().error().empty());
    }
  }
  ASSERT_TRUE(WaitUntil([&] { return coordinator_->Round(round)->phase == Phase::kReady; }))
      << PhaseName(coordinator_->Round(round)->phase);
  EXPECT_TRUE(WaitUntil([&] { return coordinator_->Round(*r3)->phase == Phase::kCollecting; }))
      << PhaseName(coordinator_->Round(*r3)->phase);
  auto p = coordinator_->Progress(round);
  EXPECT_EQ(p->stored_advantage, 24u);
  EXPECT_EQ(p->stored_policy, 24u);
  // Every site directory is a dataset that passes the dataset checks, and
  // the round summary adds up to B per stream.
  for (auto stream : {EpisodeStream::kAdvantage, EpisodeStream::kPolicy}) {
    size_t frames = 0;
    for (const char* site : {"a", "b"}) {
      const std::string d = coordinator_->SiteDir(round, stream, site);
      const dataset::DatasetReport report = dataset::CheckDataset(d);
      EXPECT_TRUE(report.defects.empty()) << d << ": " << report.defects.front();
      frames += dataset::ReadManifest(d)->total_frames;
    }
    EXPECT_EQ(frames, 24u);
  }
  auto summary =
      ReadFileBytes(dir_ + "/data/rounds/" + std::to_string(round) + "/round.json", 1 << 20);
  ASSERT_TRUE(summary.ok());
  auto json = ParseJson(*summary, "round.json");
  ASSERT_TRUE(json.ok());
  EXPECT_EQ((*json)["advantage"]["frames"], 24);
  EXPECT_EQ((*json)["policy"]["frames"], 24);
  EXPECT_EQ((*json)["advantage"]["sites"]["a"]["frames"], 12);
}

// Rounds 1 (stack), 2 (stack, aborted), 3 (wipe), 4 (stack, aborted), 5 and 6
// (stack) in turn: each ready round's union directory per stream holds every
// ready round of its task so far, as a dataset that passes the checks; a
// segment of another task than its round's, or reusing an episode id of the
// task, is refused; an earlier round whose files are gone is left out, named.
TEST_F(CoordinatorTest, EachStreamsUnionHoldsEveryReadyRoundOfTheTaskUpToThisOneOrSaysWhyNot) {
  auto sp = Join();
  StandInStation a(*sp, "a", "a/st1", dir_ + "/station");
  StandInStation b(*sp, "b", "b/st1", dir_ + "/station");
  int n = 0;
  // Plans and starts a round of `task` over sites a and b, fills it and waits for READY.
  auto run_round = [&](const std::string& task, uint32_t budget) -> uint32_t {
    RoundPlan p;
    p.task = task;
    p.budget = budget;
    p.sites = {"a", "b"};
    p.order = StreamOrder::kParallel;
    auto r = coordinator_->Plan(p, kAdmin);
    EXPECT_TRUE(r.ok()) << r.status().ToString();
    if (!r.ok()) return 0;
    EXPECT_TRUE(coordinator_->Start(*r, kAdmin).ok());
    for (msg::Stream stream : {msg::STREAM_ADVANTAGE, msg::STREAM_POLICY}) {
      for (StandInStation* st : {&a, &b}) {
        st->set_task(task);
        auto lease = st->Lease(*r, stream, budget / 2);
        EXPECT_TRUE(lease.ok() && lease->frames_granted() == budget / 2);
        if (!lease.ok()) return 0;
        auto ack = st->Upload(*lease, lease->frames_granted(), "u" + std::to_string(++n));
        EXPECT_TRUE(ack.ok() && ack->code() == msg::ACK_STORED)
            << (ack.ok() ? ack->error() : ack.status().ToString());
      }
    }
    EXPECT_TRUE(WaitUntil([&] { return coordinator_->Round(*r)->phase == Phase::kReady; }))
        << "round " << *r << ": " << PhaseName(coordinator_->Round(*r)->phase);
    return *r;
  };
  ASSERT_TRUE(AddSitesWithStations(*coordinator_, {"a", "b"}));
  const uint32_t r1 = run_round("stack", 4);
  RoundPlan aborted;
  aborted.task = "stack";
  aborted.budget = 4;
  aborted.sites = {"a", "b"};
  auto r2 = coordinator_->Plan(aborted, kAdmin);
  ASSERT_TRUE(r2.ok());
  ASSERT_TRUE(coordinator_->Abort(*r2, kAdmin, "not needed").ok());
  const uint32_t r3 = run_round("wipe", 4);
  // Round 4 collects stack: a wipe segment is refused, naming both tasks.
  RoundPlan p4;
  p4.task = "stack";
  p4.budget = 6;
  p4.sites = {"a", "b"};
  p4.order = StreamOrder::kParallel;
  auto r4 = coordinator_->Plan(p4, kAdmin);
  ASSERT_TRUE(r4.ok());
  ASSERT_TRUE(coordinator_->Start(*r4, kAdmin).ok());
  a.set_task("wipe");
  auto lease = a.Lease(*r4, msg::STREAM_ADVANTAGE, 2);
  ASSERT_TRUE(lease.ok());
  auto wrong = a.Upload(*lease, 2, "wrong-task");
  ASSERT_FALSE(wrong.ok());
  EXPECT_NE(wrong.status().message().find("its task is wipe; round 4 collects task stack"),
            std::string::npos)
      << wrong.status().message();
  // An episode id round 1 already stored for this task and stream (the
  // union, one flat directory, could not hold both) is refused, naming it.
  a.set_task("stack");
  a.set_segment_prefix("new-");
  auto again = a.Upload(*lease, 2, "u1");
  ASSERT_FALSE(again.ok());
  EXPECT_NE(again.status().message().find(
                "an episode named episode_a-st1-u1.hdf5 of this task and stream is already stored "
                "(rounds/1/advantage/a/episode_a-st1-u1.hdf5, segment a/a/st1/u1)"),
            std::string::npos)
      << again.status().message();
  EXPECT_FALSE(fs::exists(coordinator_->SiteDir(*r4, EpisodeStream::kAdvantage, "a") +
                          "/episode_a-st1-u1.hdf5"));  // placed, then taken back
  // A name that differs only in case is another file (the check compares exactly).
  auto other_case = a.Upload(*lease, 2, "U1");
  ASSERT_TRUE(other_case.ok()) << other_case.status().ToString();
  EXPECT_EQ(other_case->code(), msg::ACK_STORED);
  a.set_segment_prefix("");
  ASSERT_TRUE(coordinator_->Abort(*r4, kAdmin, "replanned").ok());
  const uint32_t r5 = run_round("stack", 6);
  ASSERT_EQ(r5, 5u);

  // (round, stream) -> the rounds its union must hold and their frames.
  struct Want {
    uint32_t round;
    const char* stream;
    std::vector<uint32_t> rounds;
    size_t frames;
  };
  for (const Want& w : {Want{r1, "advantage", {r1}, 4}, Want{r3, "policy", {r3}, 4},
                        Want{r5, "advantage", {r1, r5}, 10}, Want{r5, "policy", {r1, r5}, 10}}) {
    SCOPED_TRACE("round " + std::to_string(w.round) + " " + w.stream);
    const std::string dir = dir_ + "/data/rounds/" + std::to_string(w.round) + "/union/" + w.stream;
    const dataset::DatasetReport report = dataset::CheckDataset(dir);
    EXPECT_TRUE(report.defects.empty()) << report.defects.front();
    EXPECT_EQ(report.frames, w.frames);
    auto m = dataset::ReadManifest(dir);
    ASSERT_TRUE(m.ok()) << m.status().ToString();
    std::set<uint32_t> rounds;
    for (const auto& e : m->episodes) rounds.insert(static_cast<uint32_t>(e.round));
    EXPECT_EQ(rounds, std::set<uint32_t>(w.rounds.begin(), w.rounds.end()));
    auto summary =
        ReadFileBytes(dir_ + "/data/rounds/" + std::to_string(w.round) + "/round.json", 1 << 20);
    ASSERT_TRUE(summary.ok());
    auto json = ParseJson(*summary, "round.json");
    ASSERT_TRUE(json.ok());
    EXPECT_EQ((*json)["union"][w.stream]["frames"], w.frames);
    EXPECT_EQ((*json)["union"][w.stream]["rounds"].get<std::vector<uint32_t>>(), w.rounds);
  }
  // Round 1's advantage files moved away (pruned by hand): round 6 still seals, its
  // advantage union leaves round 1 out and says why; its policy union keeps it.
  fs::rename(dir_ + "/data/rounds/1/advantage", dir_ + "/pruned");
  const uint32_t r6 = run_round("stack", 4);
  auto summary =
      ReadFileBytes(dir_ + "/data/rounds/" + std::to_string(r6) + "/round.json", 1 << 20);
  ASSERT_TRUE(summary.ok());
  auto json = ParseJson(*summary, "round.json");
  ASSERT_TRUE(json.ok());
  EXPECT_EQ((*json)["union"]["advantage"]["rounds"].get<std::vector<uint32_t>>(),
            (std::vector<uint32_t>{r5, r6}));
  EXPECT_EQ((*json)["union"]["advantage"]["frames"], 10);
  ASSERT_EQ((*json)["union"]["advantage"]["left_out"].size(), 1u);
  EXPECT_EQ((*json)["union"]["advantage"]["left_out"][0]["round"], r1);
  EXPECT_EQ((*json)["union"]["policy"]["rounds"].get<std::vector<uint32_t>>(),
            (std::vector<uint32_t>{r1, r5, r6}));
  EXPECT_TRUE((*json)["union"]["policy"]["left_out"].empty());
  const dataset::DatasetReport report =
      dataset::CheckDataset(dir_ + "/data/rounds/" + std::to_string(r6) + "/union/advantage");
  EXPECT_TRUE(report.defects.empty()) << report.defects.front();
  EXPECT_EQ(report.frames, 10u);
}

// A server's, two stations' and a trigger's announcements on their topics show up in
// server.list, station.list (enrolled or not, online or not), round.status's live
// columns and trigger.list.
TEST_F(CoordinatorTest, ServersStationsAndTriggersHeardOnTheirTopicsAreInTheAdminAnswers) {
  const uint32_t round = PlanAndStart(20);
  auto sp = Join();
  auto servers = sp->CreatePublisher<msg::ServerStatus>(topics::kServerStatus);
  auto stations = sp->CreatePublisher<msg::StationStatus>(topics::kStationStatus);
  auto events = sp->CreatePublisher<msg::OperatorEvent>(topics::kOperatorEvent);
  ASSERT_TRUE(servers.ok() && stations.ok() && events.ok());
  msg::ServerStatus server;
  server.server_id("gpu-1");
  server.host("box");
  server.backend("reference");
  server.state(msg::SERVER_SERVING);
  server.policy_versions().push_back("stack/r0/policy");
  server.queue_depth(2);
  server.capacity(64);
  server.heartbeat_ms(200);
  server.mean_latency_ms(std::nan(""));
  auto status_of = [&](const std::string& site, const std::string& station, uint64_t recorded) {
    msg::StationStatus st;
    st.station_key(site + "/" + station);
    st.site(site);
    st.station(station);
    st.state(msg::STATION_RECORDING);
    st.round(round);
    st.stream(msg::STREAM_POLICY);
    st.frames_recorded(recorded);
    st.last_energy_score(0.31);
    st.last_advantage(std::nan(""));
    return st;
  };
  msg::OperatorEvent trigger;
  trigger.kind(msg::EVENT_TRIGGER);
  trigger.id().site("a");
  trigger.id().station("st1");
  trigger.id().frame(42);
  trigger.trigger().kind(msg::TRIGGER_POLICY);
  trigger.trigger().score(0.31);
  trigger.trigger().threshold(0.2);
  trigger.message("policy disagrees: record a correction");
  auto admin = [&](const std::string& verb, const std::string& extra = "") {
    auto out = coordinator_->Admin(verb, "{\"token\": \"s3cret\"" + extra + "}", "test");
    EXPECT_TRUE(out.ok()) << verb << ": " << out.status().ToString();
    return out.ok() ? nlohmann::json::parse(*out) : nlohmann::json();
  };
  nlohmann::json list, status;
  bool trigger_sent = false;
  const bool heard = WaitUntil([&] {
    // Announced again and again, as servers and stations do.
    EXPECT_TRUE((*servers)->Publish(server).ok());
    EXPECT_TRUE((*stations)->Publish(status_of("a", "st1", 30)).ok());
    EXPECT_TRUE((*stations)->Publish(status_of("z", "ghost", 5)).ok());
    list = admin("station.list");
    status = admin("round.status", ", \"round\": " + std::to_string(round));
    const auto servers_now = admin("server.list")["servers"];
    // The trigger once a/st1's status is heard (as a station cues only after announcing
    // itself): a trigger counts for the round its station last announced.
    if (!trigger_sent && status["progress"][0]["live"]["policy"]["recorded"] == 30) {
      EXPECT_TRUE((*events)->Publish(trigger).ok());
      trigger_sent = true;
    }
    return list["stations"].size() == 3 && !servers_now.empty() &&
           servers_now[0]["alive"] == true &&
           status["progress"][0]["live"]["policy"]["recorded"] == 30 &&
           status["progress"][0]["live"]["policy"]["triggers_per_min"] == 1;
  });
  ASSERT_TRUE(heard) << list.dump() << "\n" << status.dump();
  const auto s = admin("server.list")["servers"][0];
  EXPECT_EQ(s["server"], "gpu-1");
  EXPECT_EQ(s["state"], "serving");
  EXPECT_EQ(s["policy_versions"], nlohmann::json::array({"stack/r0/policy"}));
  EXPECT_EQ(s["queue_depth"], 2);
  EXPECT_TRUE(s["mean_latency_ms"].is_null());  // NaN has no JSON form
  // Enrolled a/st1 online and recording, b/st1 enrolled but never heard, z/ghost heard only.
  std::map<std::string, nlohmann::json> by_id;
  for (const auto& st : list["stations"]) by_id[st["station"]] = st;
  EXPECT_EQ(by_id["a/st1"]["enrolled"], true);
  EXPECT_EQ(by_id["a/st1"]["online"], true);
  EXPECT_EQ(by_id["a/st1"]["state"], "recording");
  EXPECT_EQ(by_id["a/st1"]["frames_recorded"], 30);
  EXPECT_DOUBLE_EQ(by_id["a/st1"]["last_energy_score"].get<double>(), 0.31);
  EXPECT_EQ(by_id["b/st1"]["enrolled"], true);
  EXPECT_EQ(by_id["b/st1"]["online"], false);
  EXPECT_EQ(by_id["z/ghost"]["enrolled"], false);
  EXPECT_EQ(by_id["z/ghost"]["site"], "z");
  const auto live = status["progress"][0];
  ASSERT_EQ(live["site"], "a");
  EXPECT_EQ(live["live"]["policy"]["stations_online"], 1);
  EXPECT_EQ(live["live"]["policy"]["triggers_per_min"], 1);
  EXPECT_EQ(live["live"]["advantage"]["recorded"], 0);
  EXPECT_TRUE(live["live"]["advantage"]["ms_per_frame"].is_null());
  const auto triggers = admin("trigger.list")["triggers"];
  ASSERT_EQ(triggers.size(), 1u);
  EXPECT_EQ(triggers[0]["station"], "st1");
  EXPECT_EQ(triggers[0]["kind"], "policy");
  EXPECT_EQ(triggers[0]["frame"], 42);
  EXPECT_DOUBLE_EQ(triggers[0]["threshold"].get<double>(), 0.2);
}

// A round planned to start at a set time stays planned until then and then
// starts by itself, recorded as the coordinator's "scheduled start".
TEST_F(CoordinatorTest, AScheduledRoundStartsByItselfAtItsTime) {
  ASSERT_TRUE(AddSitesWithStations(*coordinator_, {"a", "b"}));
  RoundPlan p;
  p.task = "stack";
  p.budget = 10;
  p.sites = {"a", "b"};
  const int64_t at = transport::UnixNanos() + 1500 * 1000000LL;  // 1.5 s from now
  p.start_at_ns = at;
  auto r = coordinator_->Plan(p, kAdmin);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  std::this_thread::sleep_for(500ms);  // ten ticks of 50 ms before its time
  EXPECT_EQ(coordinator_->Round(*r)->phase, Phase::kPlanned);
  ASSERT_TRUE(WaitUntil([&] { return coordinator_->Round(*r)->phase == Phase::kCollecting; }))
      << PhaseName(coordinator_->Round(*r)->phase);
  const RoundInfo info = *coordinator_->Round(*r);
  EXPECT_GE(info.started_ns, at);
  EXPECT_LT(info.started_ns, at + 2000 * 1000000LL);  // within 2 s of its time (ticks of 50 ms)
  auto status = coordinator_->Admin(
      "round.status", "{\"token\": \"s3cret\", \"round\": " + std::to_string(*r) + "}", "test");
  ASSERT_TRUE(status.ok()) << status.status().ToString();
  const auto t = nlohmann::json::parse(*status)["transitions"].back();
  EXPECT_EQ(t["to"], "collecting");
  EXPECT_EQ(t["cause"], "scheduled start");
  EXPECT_EQ(t["actor"], "coordinator");
  EXPECT_GE(t["stamp_ns"].get<int64_t>(), at);
}

TEST_F(CoordinatorTest, ASegmentUploadedAgainIsAcknowledgedWithoutBeingCountedTwice) {
  const uint32_t round = PlanAndStart(40);
  auto sp = Join();
  StandInStation a(*sp, "a", "a/st1", dir_ + "/station");
  auto lease = a.Lease(round, msg::STREAM_ADVANTAGE, 10);
  ASSERT_TRUE(lease.ok());
  auto first = a.Upload(*lease, 6, "x");
  ASSERT_TRUE(first.ok()) << first.status().ToString();
  auto again = a.Upload(*lease, 6, "x");
  ASSERT_TRUE(again.ok()) << again.status().ToString();
  EXPECT_EQ(again->code(), msg::ACK_STORED);
  EXPECT_EQ(again->frames_counted(), 6u);
  EXPECT_EQ(coordinator_->Progress(round)->stored_advantage, 6u);
}

// The episode reader failing to start is not the segment's fault: the
// coordinator answers "not now", the receiver keeps the file, and the
// station's next announcement (about a second later) stores it.
TEST_F(CoordinatorTest, ASegmentTheReaderCouldNotCheckIsDeferredNotRejectedAndStoredLater) {
  const uint32_t round = PlanAndStart(40);
  auto sp = Join();
  StandInStation a(*sp, "a", "a/st1", dir_ + "/station");
  auto lease = a.Lease(round, msg::STREAM_ADVANTAGE, 10);
  ASSERT_TRUE(lease.ok());
  dataset::IsolatedReaderHooks broken;
  broken.reader_command = {"/nonexistent/hilumi-episode-reader"};
  dataset::SetIsolatedReaderHooks(broken);
  auto upload =
      std::async(std::launch::async, [&] { return a.Upload(*lease, 6, "later", -1, 30s); });
  const bool deferred = WaitUntil([&] { return coordinator_->stats().segments_deferred >= 1; });
  dataset::SetIsolatedReaderHooks({});
  ASSERT_TRUE(deferred);
  auto ack = upload.get();
  ASSERT_TRUE(ack.ok()) << ack.status().ToString();
  EXPECT_EQ(ack->code(), msg::ACK_STORED);
  EXPECT_EQ(ack->frames_counted(), 6u);
  EXPECT_EQ(coordinator_->stats().segments_rejected, 0u);
  EXPECT_EQ(coordinator_->stats().segments_stored, 1u);
  EXPECT_EQ(coordinator_->Progress(round)->stored_advantage, 6u);
}

TEST_F(CoordinatorTest, BadLeasesAndSegmentsAreRefusedWithTheReasonAndNothingIsCounted) {
  const uint32_t round = PlanAndStart(40);
  auto sp = Join();
  StandInStation ghost(*sp, "a", "a/ghost", dir_ + "/station");
  auto refused = ghost.Lease(round, msg::STREAM_ADVANTAGE, 5);
  ASSERT_FALSE(refused.ok());
  EXPECT_NE(refused.status().message().find("not enrolled"), std::string::npos)
      << refused.status().message();
  StandInStation a(*sp, "a", "a/st1", dir_ + "/station");
  auto unknown = a.Lease(round + 5, msg::STREAM_ADVANTAGE, 5);
  EXPECT_FALSE(unknown.ok());
  // A file whose attributes do not match its manifest (round 7 inside).
  auto lease = a.Lease(round, msg::STREAM_ADVANTAGE, 10);
  ASSERT_TRUE(lease.ok());
  auto wrong = a.Upload(*lease, 4, "wrong-round", 7);
  ASSERT_FALSE(wrong.ok());
  EXPECT_NE(wrong.status().message().find("the file's round is 7, its manifest says 1"),
            std::string::npos)
      << wrong.status().message();
  // More frames than the lease covers.
  auto over = a.Upload(*lease, 11, "too-long");
  ASSERT_FALSE(over.ok());
  EXPECT_NE(over.status().message().find("open lease covers 10 more"), std::string::npos)
      << over.status().message();
  EXPECT_EQ(coordinator_->Progress(round)->stored_advantage, 0u);
  EXPECT_EQ(coordinator_->stats().segments_rejected, 2u);
  EXPECT_GE(coordinator_->stats().leases_refused, 2u);
  // A good one still goes through.
  EXPECT_TRUE(a.Upload(*lease, 10, "good").ok());
}

TEST_F(CoordinatorTest, ARestartedCoordinatorKeepsLeasesAndSegmentsAndRaisesTheEpoch) {
  const uint32_t round = PlanAndStart(40);
  const uint64_t first_epoch = coordinator_->epoch();
  {
    auto sp = Join();
    StandInStation a(*sp, "a", "a/st1", dir_ + "/station");
    auto lease = a.Lease(round, msg::STREAM_ADVANTAGE, 10);
    ASSERT_TRUE(lease.ok());
    ASSERT_TRUE(a.Upload(*lease, 7, "before").ok());
  }
  StartCoordinator();
  EXPECT_EQ(coordinator_->epoch(), first_epoch + 1);
  auto p = coordinator_->Progress(round);
  ASSERT_TRUE(p.ok());
  EXPECT_EQ(p->stored_advantage, 7u);
  EXPECT_EQ(p->sites[0].advantage.reserved, 3u);  // the open lease's rest is still held
  auto sp = Join();
  StandInStation a(*sp, "a", "a/st1", dir_ + "/station");
  auto lease = a.Lease(round, msg::STREAM_ADVANTAGE, 20);
  ASSERT_TRUE(lease.ok());
  EXPECT_EQ(lease->frames_granted(), 10u);  // 20 share - 7 stored - 3 held = 10
  EXPECT_EQ(lease->epoch(), first_epoch + 1);
}

TEST_F(CoordinatorTest, ASecondCoordinatorOnTheSameLedgerIsRefusedNamingTheFirst) {
  auto p = Join();
  CoordinatorOptions o;
  o.ledger_path = dir_ + "/ledger.db";
  o.data_dir = dir_ + "/data2";
  auto second = Coordinator::Create(*p, o);
  ASSERT_FALSE(second.ok());
  EXPECT_EQ(second.status().code(), StatusCode::kFailedPrecondition);
  EXPECT_NE(second.status().message().find("is in use"), std::string::npos)
      << second.status().message();
  EXPECT_NE(second.status().message().find("process " + std::to_string(::getpid())),
            std::string::npos)
      << second.status().message();
  // Once the first is gone, the ledger can be opened again.
  coordinator_.reset();
  auto third = Coordinator::Create(*p, o);
  EXPECT_TRUE(third.ok()) << third.status().ToString();
}

// A crash between placing an upload in its round directory and recording it in the ledger
// leaves a file the ledger does not list (and a copy cut short leaves a ".partial"). Such
// files are moved to orphans/ at start-up and at sealing, so the round's dataset holds exactly
// what the ledger counted and the round still becomes ready.
TEST_F(CoordinatorTest, FilesTheLedgerDoesNotListAreMovedAsideAndTheRoundStillSeals) {
  const uint32_t round = PlanAndStart(4, 2);  // 2 frames per site and stream
  const fs::path site_a = fs::path(dir_) / "data/rounds" / std::to_string(round) / "advantage/a";
  {
    auto sp = Join();
    StandInStation a(*sp, "a", "a/st1", dir_ + "/station");
    auto lease = a.Lease(round, msg::STREAM_ADVANTAGE, 2);
    ASSERT_TRUE(lease.ok());
    ASSERT_TRUE(a.Upload(*lease, 2, "s1").ok());
  }
  const fs::path stored = site_a / "episode_a-st1-s1.hdf5";
  ASSERT_TRUE(fs::exists(stored));
  fs::copy_file(stored, site_a / "episode_ghost.hdf5");
  { std::ofstream(site_a / "episode_torn.hdf5.partial") << "half a file"; }
  StartCoordinator();
  EXPECT_EQ(coordinator_->stats().orphans_moved, 2u);
  const fs::path orphans =
      fs::path(dir_) / "data/orphans/rounds" / std::to_string(round) / "advantage/a";
  EXPECT_TRUE(fs::exists(orphans / "episode_ghost.hdf5"));
  EXPECT_TRUE(fs::exists(orphans / "episode_torn.hdf5.partial"));
  EXPECT_TRUE(fs::exists(stored));  // what the ledger lists stays
  // Another one appears while collecting (nothing makes one then; the seal must not count it).
  fs::copy_file(stored, site_a / "episode_ghost2.hdf5");
  auto sp = Join();
  StandInStation a(*sp, "a", "a/st1", dir_ + "/station");
  StandInStation b(*sp, "b", "b/st1", dir_ + "/station");
  int n = 1;
  for (msg::Stream stream : {msg::STREAM_ADVANTAGE, msg::STREAM_POLICY}) {
    for (StandInStation* st : {&a, &b}) {
      if (st == &a && stream == msg::STREAM_ADVANTAGE) continue;  // stored before the restart
      auto lease = st->Lease(round, stream, 2);
      ASSERT_TRUE(lease.ok()) << lease.status().ToString();
      ASSERT_EQ(lease->frames_granted(), 2u);
      ASSERT_TRUE(st->Upload(*lease, 2, "s" + std::to_string(++n)).ok());
    }
  }
  ASSERT_TRUE(WaitUntil([&] { return coordinator_->Round(round)->phase == Phase::kReady; }))
      << PhaseName(coordinator_->Round(round)->phase);
  EXPECT_EQ(coordinator_->stats().orphans_moved, 3u);
  EXPECT_TRUE(fs::exists(orphans / "episode_ghost2.hdf5"));
  auto summary =
      ReadFileBytes(dir_ + "/data/rounds/" + std::to_string(round) + "/round.json", 1 << 20);
  ASSERT_TRUE(summary.ok());
  const auto j = nlohmann::json::parse(*summary);
  EXPECT_EQ(j["advantage"]["frames"], 4);
  EXPECT_EQ(j["advantage"]["sites"]["a"]["episodes"], 1);
}

// Three sites, the advantage stream then the policy stream (the paper's order), B = 30 (10 per
// site and stream): a records at once, b takes 150 ms per segment, c stores one segment,
// takes another lease (3 frames, 8 s) and goes silent. Nobody takes another site's share by
// being fast; after 5 s of silence c's unused share moves to a and b (4 advantage frames, 10
// policy), and once its lease expires, the lease's 3 frames follow; each move is recorded
// with the cause; both streams end with exactly B frames.
TEST_F(CoordinatorTest, SitesOfVeryDifferentSpeedAndOneThatDiesFillTheRoundExactly) {
  ASSERT_TRUE(AddSitesWithStations(*coordinator_, {"a", "b", "c"}));
  RoundPlan plan;
  plan.task = "stack";
  plan.budget = 30;
  plan.sites = {"a", "b", "c"};
  plan.order = StreamOrder::kSequential;
  plan.lease_frames = 3;
  plan.lease_ttl_ms = 8000;        // c's second lease expires 3 s after the first move
  plan.rebalance_after_ms = 5000;  // far above a's and b's gaps, even under TSan
  auto r = coordinator_->Plan(plan, kAdmin);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  const uint32_t round = *r;
  ASSERT_TRUE(coordinator_->Start(round, kAdmin).ok());
  auto sp = Join();
  StandInStation a(*sp, "a", "a/st1", dir_ + "/station");
  StandInStation b(*sp, "b", "b/st1", dir_ + "/station");
  StandInStation c(*sp, "c", "c/st1", dir_ + "/station");
  {
    auto first = c.Lease(round, msg::STREAM_ADVANTAGE, 3);
    ASSERT_TRUE(first.ok());
    ASSERT_TRUE(c.Upload(*first, 3, "only").ok());
    auto dies_holding = c.Lease(round, msg::STREAM_ADVANTAGE, 3);
    ASSERT_TRUE(dies_holding.ok());
    ASSERT_EQ(dies_holding->frames_granted(), 3u);
  }
  auto ready = [&] { return coordinator_->Round(round)->phase == Phase::kReady; };
  auto collect = [&](StandInStation& st, std::chrono::milliseconds per_segment, std::string tag) {
    const auto end = std::chrono::steady_clock::now() + 30s;
    int n = 0;
    while (!ready() && std::chrono::steady_clock::now() < end) {
      bool got = false;
      for (msg::Stream stream : {msg::STREAM_ADVANTAGE, msg::STREAM_POLICY}) {
        auto lease = st.Lease(round, stream, 3);
        if (!lease.ok() || lease->frames_granted() == 0) continue;
        got = true;
        std::this_thread::sleep_for(per_segment);  // recording takes this long
        EXPECT_TRUE(st.Upload(*lease, lease->frames_granted(), tag + std::to_string(++n)).ok());
      }
      if (!got) std::this_thread::sleep_for(20ms);
    }
  };
  std::thread fast([&] { collect(a, 0ms, "f"); });
  std::thread slow([&] { collect(b, 150ms, "s"); });
  fast.join();
  slow.join();
  ASSERT_TRUE(ready()) << PhaseName(coordinator_->Round(round)->phase);
  auto p = coordinator_->Progress(round);
  ASSERT_TRUE(p.ok());
  EXPECT_EQ(p->stored_advantage, 30u);
  EXPECT_EQ(p->stored_policy, 30u);
  ASSERT_EQ(p->sites.size(), 3u);
  const SiteProgressInfo &pa = p->sites[0], &pb = p->sites[1], &pc = p->sites[2];
  EXPECT_EQ(pc.advantage.stored, 3u);
  EXPECT_EQ(pc.advantage.share, 3u);  // what it stored; the rest went to a and b
  EXPECT_EQ(pc.policy.share, 0u);
  for (const SiteProgressInfo* site : {&pa, &pb}) {
    EXPECT_EQ(site->advantage.stored, site->advantage.share) << site->site;
    EXPECT_EQ(site->policy.stored, site->policy.share) << site->site;
  }
  // c's 17 frames (7 advantage, 10 policy) split equally between a and b (a gets the odd
  // one), except that no site is left a single frame to lease (a segment needs 2): the
  // expired lease's 3 advantage frames split 2 + 1, or all go to a when b has nothing left
  // to lease by then (b is the slow one), which makes 15 + 12 instead of 14 + 13.
  EXPECT_EQ(pa.advantage.share + pb.advantage.share, 27u);
  EXPECT_TRUE(pa.advantage.share == 14u || pa.advantage.share == 15u) << pa.advantage.share;
  EXPECT_EQ(pa.policy.share, 15u);
  EXPECT_EQ(pb.policy.share, 15u);
  EXPECT_EQ(coordinator_->stats().frames_rebalanced, 17u);
  auto status = coordinator_->Admin(
      "round.status", "{\"token\": \"s3cret\", \"round\": " + std::to_string(round) + "}", "test");
  ASSERT_TRUE(status.ok()) << status.status().ToString();
  const auto j = nlohmann::json::parse(*status);
  ASSERT_FALSE(j["rebalances"].empty());
  uint32_t moved = 0;
  std::map<int64_t, uint32_t> advantage_by_time;  // one tick's moves share a stamp
  for (const auto& m : j["rebalances"]) {
    EXPECT_EQ(m["from"], "c");
    EXPECT_NE(m["cause"].get<std::string>().find("site c sent no lease request or upload for"),
              std::string::npos);
    moved += m["frames"].get<uint32_t>();
    if (m["stream"] == "advantage") {
      advantage_by_time[m["stamp_ns"].get<int64_t>()] += m["frames"].get<uint32_t>();
    }
  }
  EXPECT_EQ(moved, 17u);
  // The unused 4 first; the 3 of the lease c held only once it expired, in a later tick.
  ASSERT_EQ(advantage_by_time.size(), 2u);
  EXPECT_EQ(advantage_by_time.begin()->second, 4u);
  EXPECT_EQ(advantage_by_time.rbegin()->second, 3u);
}

TEST_F(CoordinatorTest, MetricsAndHealthAreServedOverHttp) {
  coordinator_.reset();  // this one serves HTTP, under the same id
  CoordinatorOptions o;
  o.ledger_path = dir_ + "/http.db";
  o.data_dir = dir_ + "/http";
  o.http_port = 0;
  auto p = Join();
  auto c = Coordinator::Create(*p, o);
  ASSERT_TRUE(c.ok()) << c.status().ToString();
  const std::string url = (*c)->http_url();
  ASSERT_EQ(url.rfind("http://127.0.0.1:", 0), 0u) << url;
  ASSERT_TRUE(AddSitesWithStations(**c, {"a", "b"}));
  RoundPlan plan;
  plan.task = "stack";
  plan.budget = 20;
  plan.sites = {"a", "b"};
  plan.order = StreamOrder::kParallel;
  auto r = (*c)->Plan(plan, kAdmin);
  ASSERT_TRUE(r.ok());
  ASSERT_TRUE((*c)->Start(*r, kAdmin).ok());
  StandInStation a(*p, "a", "a/st1", dir_ + "/station");
  auto lease = a.Lease(*r, msg::STREAM_ADVANTAGE, 4);
  ASSERT_TRUE(lease.ok());
  ASSERT_TRUE(a.Upload(*lease, 4, "m1").ok());
  EXPECT_FALSE(a.Lease(99, msg::STREAM_ADVANTAGE, 4).ok());  // an unknown round: refused

  httplib::Client http("127.0.0.1", std::stoi(url.substr(url.rfind(':') + 1)));
  auto health = http.Get("/healthz");
  ASSERT_TRUE(health);
  EXPECT_EQ(health->status, 200);
  auto m = http.Get("/metrics");
  ASSERT_TRUE(m);
  EXPECT_EQ(m->status, 200);
  for (const char* line :
       {"hilumi_coordinator_grants_total{frames=\"some\"} 1",
        "hilumi_coordinator_leases_refused_total 1",
        "hilumi_coordinator_segments_total{outcome=\"stored\"} 1",
        "hilumi_coordinator_segments_total{outcome=\"rejected\"} 0",
        "hilumi_coordinator_active_round 1", "hilumi_coordinator_round_budget_frames 20",
        "hilumi_coordinator_round_stored_frames{stream=\"advantage\"} 4",
        "hilumi_coordinator_round_stored_frames{stream=\"policy\"} 0",
        "hilumi_coordinator_epoch 1"}) {
    EXPECT_NE(m->body.find(std::string("\n") + line + "\n"), std::string::npos)
        << line << " not in:\n"
        << m->body;
  }
}

// The dashboard's API: every call needs the admin token (as a Bearer header);
// with it, the admin verbs answer as over DDS. GET / is the page itself.
TEST_F(CoordinatorTest, TheDashboardApiNeedsTheTokenAndAnswersTheAdminVerbs) {
  coordinator_.reset();
  CoordinatorOptions o;
  o.ledger_path = dir_ + "/dash.db";
  o.data_dir = dir_ + "/dash";
  o.http_port = 0;
  o.admin_token = "s3cret";
  auto p = Join();
  auto c = Coordinator::Create(*p, o);
  ASSERT_TRUE(c.ok()) << c.status().ToString();
  ASSERT_TRUE(AddSitesWithStations(**c, {"a", "b"}));
  const std::string url = (*c)->http_url();
  httplib::Client http("127.0.0.1", std::stoi(url.substr(url.rfind(':') + 1)));
  const std::string plan =
      R"({"verb": "round.plan", "args": {"task": "stack", "budget": 8, "sites": ["a", "b"]}})";
  auto no_token = http.Post("/api/admin", plan, "application/json");
  ASSERT_TRUE(no_token);
  EXPECT_EQ(no_token->status, 403);
  EXPECT_NE(no_token->body.find("wrong or missing admin token"), std::string::npos)
      << no_token->body;
  const httplib::Headers wrong = {{"Authorization", "Bearer nope"}};
  auto wrong_token = http.Post("/api/admin", wrong, plan, "application/json");
  ASSERT_TRUE(wrong_token);
  EXPECT_EQ(wrong_token->status, 403);
  const httplib::Headers auth = {{"Authorization", "Bearer s3cret"}};
  auto planned = http.Post("/api/admin", auth, plan, "application/json");
  ASSERT_TRUE(planned);
  EXPECT_EQ(planned->status, 200) << planned->body;
  EXPECT_EQ(planned->body, R"({"phase":"planned","round":1})");
  auto status = http.Post("/api/admin", auth, R"({"verb": "round.status", "args": {"round": 1}})",
                          "application/json");
  ASSERT_TRUE(status);
  ASSERT_EQ(status->status, 200) << status->body;
  auto j = nlohmann::json::parse(status->body);
  EXPECT_EQ(j["phase"], "planned");
  EXPECT_EQ(j["budget_frames"], 8);
  EXPECT_EQ(j["transitions"][0]["actor"], "admin:http:127.0.0.1");
  for (const auto& [body, words] : std::vector<std::pair<std::string, std::string>>{
           {"not json", "request body"},
           {R"({"args": {}})", R"(expected {\"verb\")"},  // as JSON escapes it
           {R"({"verb": "round.status", "args": {"round": 7}})", "there is no round 7"},
           {R"({"verb": "round.fly"})", "unknown admin verb 'round.fly'"}}) {
    auto bad = http.Post("/api/admin", auth, body, "application/json");
    ASSERT_TRUE(bad);
    EXPECT_EQ(bad->status, 400) << body;
    EXPECT_NE(bad->body.find(words), std::string::npos) << body << " -> " << bad->body;
  }
  auto page = http.Get("/");
  ASSERT_TRUE(page);
  EXPECT_EQ(page->status, 200);
  EXPECT_EQ(page->get_header_value("Content-Type"), "text/html; charset=utf-8");
  EXPECT_NE(page->body.find("<title>hilumi coordinator</title>"), std::string::npos);
  EXPECT_EQ(page->body.find("src=\"http"), std::string::npos);  // no external assets
  EXPECT_GE((*c)->stats().admin_refused, 2u);
}

// A site heard from long before a round starts is not idle in it: the idle clocks start
// afresh with each round (b's lease request 3.5 s before the start would otherwise count).
TEST_F(CoordinatorTest, IdleClocksStartAfreshWithEachRound) {
  ASSERT_TRUE(AddSitesWithStations(*coordinator_, {"a", "b"}));
  RoundPlan plan;
  plan.task = "stack";
  plan.budget = 20;
  plan.sites = {"a", "b"};
  plan.order = StreamOrder::kParallel;
  plan.rebalance_after_ms = 3000;
  auto r = coordinator_->Plan(plan, kAdmin);
  ASSERT_TRUE(r.ok());
  auto sp = Join();
  StandInStation a(*sp, "a", "a/st1", dir_ + "/station");
  StandInStation b(*sp, "b", "b/st1", dir_ + "/station");
  auto early = b.Lease(*r, msg::STREAM_ADVANTAGE, 5);  // planned, not started: 0 frames
  ASSERT_TRUE(early.ok()) << early.status().ToString();
  EXPECT_EQ(early->frames_granted(), 0u);
  std::this_thread::sleep_for(3500ms);
  ASSERT_TRUE(coordinator_->Start(*r, kAdmin).ok());
  auto lease = a.Lease(*r, msg::STREAM_ADVANTAGE, 5);
  ASSERT_TRUE(lease.ok());
  EXPECT_EQ(lease->frames_granted(), 5u);
  std::this_thread::sleep_for(500ms);  // ten ticks, far short of b's 3 s in this round
  EXPECT_EQ(coordinator_->stats().frames_rebalanced, 0u);
  EXPECT_EQ(coordinator_->Progress(*r)->sites[1].advantage.share, 10u);
}

TEST_F(CoordinatorTest, AReturnedLeasesUnusedFramesCanBeLeasedAgain) {
  const uint32_t round = PlanAndStart(20, 10);  // 10 per site and stream
  auto sp = Join();
  StandInStation a(*sp, "a", "a/st1", dir_ + "/station");
  auto lease = a.Lease(round, msg::STREAM_POLICY, 10);
  ASSERT_TRUE(lease.ok());
  ASSERT_EQ(lease->frames_granted(), 10u);
  ASSERT_TRUE(a.Upload(*lease, 4, "p1").ok());
  a.Return(*lease, 4);
  ASSERT_TRUE(WaitUntil([&] { return coordinator_->stats().returns == 1; }));
  auto next = a.Lease(round, msg::STREAM_POLICY, 10);
  ASSERT_TRUE(next.ok());
  EXPECT_EQ(next->frames_granted(), 6u);
}

TEST_F(CoordinatorTest, AdminCommandsOverDdsNeedTheTokenAndDriveARound) {
  for (const char* site : {"a", "b"}) {
    SiteSpec s;
    s.name = site;
    ASSERT_TRUE(coordinator_->AddSite(s).ok());
  }
  auto ap = Join();
  auto admin = transport::Requester<msg::AdminCommand, msg::AdminReply>::Create(
      *ap, {"alice", topics::kAdminCommand, topics::kAdminReply});
  ASSERT_TRUE(admin.ok());
  auto call = [&](const std::string& verb, nlohmann::json args) -> Result<nlohmann::json> {
    msg::AdminCommand c;
    c.verb(verb);
    c.args_json(args.dump());
    HILUMI_ASSIGN_OR_RETURN(msg::AdminReply r, (*admin)->Call(c, "coordinator", 5000ms));
    return ParseJson(r.result_json(), "reply");
  };
  auto refused = call("round.list", {{"token", "guess"}});
  ASSERT_FALSE(refused.ok());
  EXPECT_NE(refused.status().message().find("wrong or missing admin token"), std::string::npos);
  EXPECT_EQ(coordinator_->stats().admin_refused, 1u);

  auto planned = call("round.plan", {{"token", "s3cret"},
                                     {"task", "stack"},
                                     {"budget", 10},
                                     {"sites", {"a", "b"}},
                                     {"order", "parallel"}});
  ASSERT_TRUE(planned.ok()) << planned.status().ToString();
  const uint32_t round = (*planned)["round"];
  auto started = call("round.start", {{"token", "s3cret"}, {"round", round}});
  ASSERT_TRUE(started.ok()) << started.status().ToString();
  EXPECT_EQ((*started)["phase"], "collecting");
  auto paused =
      call("round.pause", {{"token", "s3cret"}, {"round", round}, {"cause", "lunch break"}});
  ASSERT_TRUE(paused.ok());
  EXPECT_EQ((*paused)["phase"], "paused");
  auto status = call("round.status", {{"token", "s3cret"}, {"round", round}});
  ASSERT_TRUE(status.ok());
  EXPECT_EQ((*status)["budget_frames"], 10);
  EXPECT_EQ((*status)["progress"][0]["advantage"]["share"], 5);
  const auto& t = (*status)["transitions"];
  ASSERT_EQ(t.size(), 3u);
  EXPECT_EQ(t[2]["cause"], "lunch break");
  EXPECT_EQ(t[2]["actor"], "admin:alice");
  // Bad arguments name what is wrong.
  auto typo = call("round.plan", {{"token", "s3cret"}, {"budget", "ten"}});
  ASSERT_FALSE(typo.ok());
  EXPECT_NE(typo.status().message().find("argument 'budget' must be a whole number in "
                                         "0..4294967295, got \"ten\""),
            std::string::npos)
      << typo.status().message();
  auto wrong_type = call("round.plan", {{"token", "s3cret"}, {"task", 7}});
  ASSERT_FALSE(wrong_type.ok());
  EXPECT_NE(wrong_type.status().message().find("argument 'task' has the wrong type"),
            std::string::npos);
  auto negative =
      call("round.plan",
           {{"token", "s3cret"}, {"task", "stack"}, {"budget", -5}, {"sites", {"a", "b"}}});
  ASSERT_FALSE(negative.ok());
  EXPECT_NE(negative.status().message().find("argument 'budget' must be a whole number"),
            std::string::npos)
      << negative.status().message();
  auto unknown = call("round.dance", {{"token", "s3cret"}});
  EXPECT_NE(unknown.status().message().find("unknown admin verb 'round.dance'"), std::string::npos);
  auto abort_no_cause = call("round.abort", {{"token", "s3cret"}, {"round", round}});
  EXPECT_FALSE(abort_no_cause.ok());
  // The trainer bridge's verbs move only a ready round on (the demo's integration test runs
  // ready -> training -> done): a paused round is refused, and round.ready needs a cause and
  // a training round, never a way around the coordinator's own sealing.
  auto training = call("round.training", {{"token", "s3cret"}, {"round", round}});
  ASSERT_FALSE(training.ok());
  EXPECT_NE(training.status().message().find("is paused; it cannot become training"),
            std::string::npos)
      << training.status().message();
  auto done = call("round.done", {{"token", "s3cret"}, {"round", round}});
  EXPECT_FALSE(done.ok());
  auto ready_no_cause = call("round.ready", {{"token", "s3cret"}, {"round", round}});
  ASSERT_FALSE(ready_no_cause.ok());
  EXPECT_NE(ready_no_cause.status().message().find("needs a cause"), std::string::npos);
  auto ready = call("round.ready", {{"token", "s3cret"}, {"round", round}, {"cause", "x"}});
  ASSERT_FALSE(ready.ok());
  EXPECT_NE(ready.status().message().find("round.ready only hands a training round back"),
            std::string::npos)
      << ready.status().message();
  auto after = call("round.status", {{"token", "s3cret"}, {"round", round}});
  ASSERT_TRUE(after.ok());
  EXPECT_EQ((*after)["phase"], "paused");
}

}  // namespace
}  // namespace hilumi::coordinator
