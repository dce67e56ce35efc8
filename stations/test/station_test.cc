// Simulated stations (StationHost, two sites) against a reference-backend inference server
// and the coordinator, over real DDS (Fast DDS, domain 142), for one round. Every stored
// segment was triggered by a detector, its file is byte-identical to the one the station
// sealed from its spool (kept with keep_acked), the frames in the spool's log are the
// frames in the stored file, and `hilumi dataset check` passes on every stored directory.
#include "hilumi/stations/station.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <filesystem>
#include <iostream>
#include <map>
#include <mutex>
#include <thread>

#include "hilumi/base/file_util.h"
#include "hilumi/base/sha256.h"
#include "hilumi/coordinator/coordinator.h"
#include "hilumi/dataset/hdf5_episode.h"
#include "hilumi/dataset/manifest.h"
#include "hilumi/inference/backend.h"
#include "hilumi/inference/server.h"
#include "hilumi/testing/temp_dir.h"
#include "hilumi/transport/topics.h"
#include "services.h"
#include "tmpfs.h"

#ifndef HILUMI_BIN
#error "HILUMI_BIN (the hilumi executable) comes from stations/CMakeLists.txt"
#endif

namespace hilumi::stations {
namespace {

using namespace std::chrono_literals;
namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

// 147 for the bad-input test, 148 for the done mark, 149 for the streams, 151 for the full
// disk, 152 for the cut action tails
constexpr uint32_t kDomain = 142;
using testing::Services;

class StationEndToEnd : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new std::string(hilumi::testing::FreshTempDir("station_e2e_models"));
    error_ = new std::string(testing::MakeReferenceModels(*dir_));
  }
  static void TearDownTestSuite() {
    std::filesystem::remove_all(*dir_);
    delete dir_;
    delete error_;
  }
  static std::string* dir_;
  static std::string* error_;
};
std::string* StationEndToEnd::dir_ = nullptr;
std::string* StationEndToEnd::error_ = nullptr;

// A round of task "stack" with parallel streams in which every policy verdict triggers
// (every Energy Score is above tau_P).
coordinator::RoundPlan EveryVerdictTriggers(uint32_t budget) {
  coordinator::RoundPlan plan;
  plan.task = "stack";
  plan.budget = budget;
  plan.order = coordinator::StreamOrder::kParallel;
  plan.tau_p = -1.0;
  plan.tau_a = 0.227;
  return plan;
}

// Station a/pol on the policy stream, its spool in <work>/spool.
StationConfig PolicyStation(const std::string& work, uint32_t lease_frames) {
  StationConfig c;
  c.site = "a";
  c.station = "pol";
  c.stream = "policy";
  c.lease_frames = lease_frames;
  c.spool.dir = work + "/spool";
  c.spool.min_free_bytes = 1 << 20;
  return c;
}

// The scene n of a station's episode id "...-e<n>-f<t>" (the station numbers its scenes
// from 1 and a scene's frames from 0), or 0 if the id has no such part.
uint64_t SceneOf(const std::string& episode_id) {
  const size_t e_at = episode_id.rfind("-e"), f_at = episode_id.rfind("-f");
  if (e_at == std::string::npos || f_at == std::string::npos || f_at <= e_at + 2) return 0;
  return std::stoull(episode_id.substr(e_at + 2, f_at - e_at - 2));
}

TEST_F(StationEndToEnd, TriggeredSegmentsAreByteIdenticalFromSpoolToStoreAndPassTheDatasetCheck) {
  ASSERT_TRUE(error_->empty()) << *error_;
  const std::string work = hilumi::testing::FreshTempDir("station_e2e");
  Services services;
  ASSERT_TRUE(services.Start(kDomain, *dir_, work));
  auto& coord = services.coordinator;
  const auto& co = services.options;
  coordinator::RoundPlan plan;
  plan.task = "stack";
  plan.budget = 40;  // 20 frames per site and stream
  plan.order = coordinator::StreamOrder::kParallel;
  plan.tau_p = 0.05;  // low on purpose: the simulator's out-of-distribution scenes trigger
  plan.tau_a = 0.35;  // above kappa_0 / 2 = 0.227 of these base demos: more triggers
  plan.lease_frames = 15;
  const uint32_t round = services.StartRound({{"a", {"adv", "pol"}}, {"b", {"adv", "pol"}}}, plan);
  ASSERT_GT(round, 0u);

  auto stations_dds = transport::Participant::Create(testing::Dds(kDomain, "stations"));
  ASSERT_TRUE(stations_dds.ok());
  std::vector<StationConfig> configs;
  for (const char* site : {"a", "b"}) {
    for (const char* stream : {"advantage", "policy"}) {
      StationConfig c;
      c.site = site;
      c.station = std::string(stream).substr(0, 3);
      c.stream = stream;
      c.sim.seed = configs.size() + 1;
      c.sim.ood_share = 1.0;
      c.lease_frames = 15;
      c.spool.dir = work + "/spool-" + site + "-" + stream;
      c.spool.keep_acked = true;
      c.spool.min_free_bytes = 1 << 20;
      configs.push_back(c);
    }
  }
  HostOptions ho;
  ho.host_id = "stations";
  ho.fps = 60;  // twice real time: the simulator does not mind, the test takes half as long
  auto host = StationHost::Create(**stations_dds, ho, configs);
  ASSERT_TRUE(host.ok()) << host.status().ToString();
  (*host)->Start();

  const auto deadline = Clock::now() + 90s;
  coordinator::Phase phase = coordinator::Phase::kCollecting;
  while (Clock::now() < deadline) {
    auto info = coord->Round(round);
    ASSERT_TRUE(info.ok());
    phase = info->phase;
    if (phase == coordinator::Phase::kReady) break;
    std::this_thread::sleep_for(200ms);
  }
  (*host)->Stop();
  std::string views;
  {
    for (const StationView& v : (*host)->Views()) {
      views += v.key + " " + v.state + " (" + v.detail + ") stream=" + v.stream +
               " triggers=" + std::to_string(v.triggers) +
               " recorded=" + std::to_string(v.frames_recorded) +
               " acked=" + std::to_string(v.frames_acked) +
               " failed=" + std::to_string(v.requests_failed) + " es=" + std::to_string(v.last_es) +
               " a=" + std::to_string(v.last_advantage) + " frames=" + std::to_string(v.frames) +
               "\n";
    }
  }
  std::cout << views;
  ASSERT_EQ(phase, coordinator::Phase::kReady) << "round not ready in 90 s:\n" << views;

  // Every stored file: byte-identical to the sealed one in the spool, same frames as the
  // spool's log, triggered by the stream's detector.
  size_t files = 0;
  std::map<std::string, uint64_t> frames_per_dir;
  for (const char* site : {"a", "b"}) {
    for (const char* stream : {"advantage", "policy"}) {
      const std::string stored_dir =
          co.data_dir + "/rounds/" + std::to_string(round) + "/" + stream + "/" + site;
      const std::string acked = work + "/spool-" + site + "-" + stream + "/acked";
      ASSERT_TRUE(fs::is_directory(acked)) << acked << "\n" << views;
      for (const auto& entry : fs::directory_iterator(acked)) {
        const std::string spooled = entry.path().string() + "/segment.hdf5";
        const std::string name = entry.path().filename().string();
        const std::string stored = stored_dir + "/" + dataset::EpisodeFileName(name);
        ASSERT_TRUE(fs::exists(stored)) << stored << " missing (sealed in " << spooled << ")";
        auto a = ReadFileBytes(spooled, 1 << 28);
        auto b = ReadFileBytes(stored, 1 << 28);
        ASSERT_TRUE(a.ok() && b.ok());
        EXPECT_TRUE(*a == *b) << stored << " differs from " << spooled;
        SegmentHeader header;
        auto logged = Spool::ReadFrames(entry.path().string(), &header);
        ASSERT_TRUE(logged.ok()) << logged.status().ToString();
        auto e = dataset::ReadEpisodeFile(stored);
        ASSERT_TRUE(e.ok()) << e.status().ToString();
        ASSERT_EQ(e->size(), logged->size());
        // The segment's name and header give its first frame: the first frame it holds.
        EXPECT_EQ(name.substr(name.rfind("-f") + 2), std::to_string(e->frame_id.front())) << name;
        EXPECT_EQ(header.start_frame, static_cast<uint64_t>(e->frame_id.front())) << name;
        for (size_t t = 0; t < e->size(); ++t) {
          EXPECT_EQ(e->wrist[t], (*logged)[t].wrist);
          EXPECT_EQ(e->third[t], (*logged)[t].third);
          EXPECT_EQ(e->qpos[t], (*logged)[t].qpos);
          EXPECT_EQ(e->action[t], (*logged)[t].action);
          // The action of a frame is the next frame's pose (the last one's is the pose after
          // the segment when the operator ended it, else its own).
          if (t + 1 < e->size()) {
            EXPECT_EQ(e->action[t], e->qpos[t + 1]) << stored << " " << t;
          }
        }
        EXPECT_EQ(e->meta.trigger.kind,
                  std::string(stream) == "advantage" ? "advantage" : "policy_ood");
        if (std::string(stream) == "advantage") {
          EXPECT_LT(e->meta.trigger.score, plan.tau_a);
        } else {
          EXPECT_GT(e->meta.trigger.score, plan.tau_p);
        }
        frames_per_dir[stored_dir] += e->size();
        ++files;
      }
      const std::string check =
          testing::Shell(std::string(HILUMI_BIN) + " dataset check " + stored_dir);
      EXPECT_TRUE(check.empty()) << check;
    }
  }
  EXPECT_GT(files, 0u);
  // What the ledger counts is B per stream with equal site shares; the files hold at least
  // that (a segment's frames beyond its lease are stored but not counted).
  auto progress = coord->Progress(round);
  ASSERT_TRUE(progress.ok());
  EXPECT_EQ(progress->stored_advantage, plan.budget);
  EXPECT_EQ(progress->stored_policy, plan.budget);
  for (const auto& site : progress->sites) {
    EXPECT_EQ(site.advantage.stored, plan.budget / 2) << site.site;
    EXPECT_EQ(site.policy.stored, plan.budget / 2) << site.site;
  }
  for (const auto& [dir, frames] : frames_per_dir) EXPECT_GE(frames, 20u) << dir;
  EXPECT_TRUE((*host)->Drained());
}

// The simulator's frames, with a bad one put in when the test asks: 1 = a NaN pose, 2 = a
// pose 1 m above the last one (for one frame: the next is back where it was), 3 = a frame
// without a wrist image.
// The simulator without its script's "subtask done" marks: only the operator ends a segment.
class NoScriptDone final : public FrameSource {
 public:
  explicit NoScriptDone(std::unique_ptr<FrameSource> inner) : inner_(std::move(inner)) {}
  Result<CapturedFrame> Next() override {
    auto f = inner_->Next();
    if (f.ok()) f->subtask_done = false;
    return f;
  }
  std::string Describe() const override { return "simulator, operator ends segments"; }

 private:
  std::unique_ptr<FrameSource> inner_;
};

// The simulator's scenes as one endless scene (no episode start after the first frame), so
// a segment lasts until something else ends it; the jump at each scene's reset must then be
// allowed (max_pose_jump_m).
class OneLongScene final : public FrameSource {
 public:
  explicit OneLongScene(std::unique_ptr<FrameSource> inner) : inner_(std::move(inner)) {}
  Result<CapturedFrame> Next() override {
    auto f = inner_->Next();
    if (f.ok()) {
      f->episode_start = first_;
      first_ = false;
    }
    return f;
  }
  std::string Describe() const override { return "simulator, one endless scene"; }

 private:
  std::unique_ptr<FrameSource> inner_;
  bool first_ = true;
};

class FaultySource final : public FrameSource {
 public:
  // `spoiled`, when given, is set to the frame index t (counted the way the station counts,
  // from 0 at each episode start) of the last frame this source spoiled.
  FaultySource(std::unique_ptr<FrameSource> inner, std::shared_ptr<std::atomic<int>> ask,
               std::shared_ptr<std::atomic<int64_t>> spoiled = nullptr)
      : inner_(std::move(inner)), ask_(std::move(ask)), spoiled_(std::move(spoiled)) {}
  Result<CapturedFrame> Next() override {
    auto f = inner_->Next();
    if (!f.ok()) return f;
    t_ = f->episode_start ? 0 : t_ + 1;
    // With a `spoiled` record, only frames well inside a scene (5..60), so that the frames
    // on both sides of the spoiled one belong to its scene.
    const bool inside = !spoiled_ || (t_ >= 5 && t_ <= 60);
    const int kind = inside ? ask_->exchange(0) : 0;
    if (kind != 0 && spoiled_) spoiled_->store(t_);
    switch (kind) {
      case 1:
        f->pose[0] = std::nanf("");
        break;
      case 2:
        f->pose[2] += 1.0f;
        break;
      case 3:
        f->wrist.clear();
        break;
      default:
        break;
    }
    return f;
  }
  std::string Describe() const override { return "faulty simulator"; }

 private:
  std::unique_ptr<FrameSource> inner_;
  std::shared_ptr<std::atomic<int>> ask_;
  std::shared_ptr<std::atomic<int64_t>> spoiled_;
  int64_t t_ = -1;
};

TEST_F(StationEndToEnd, BadFramesAreReportedCutTheSegmentAndNeverReachAFile) {
  ASSERT_TRUE(error_->empty()) << *error_;
  const std::string work = hilumi::testing::FreshTempDir("station_bad_input");
  Services services;
  ASSERT_TRUE(services.Start(kDomain + 5, *dir_, work));
  const uint32_t round = services.StartRound({{"a", {"pol"}}}, EveryVerdictTriggers(2000));
  ASSERT_GT(round, 0u);
  auto dds = transport::Participant::Create(testing::Dds(kDomain + 5, "stations"));
  ASSERT_TRUE(dds.ok());
  StationConfig c = PolicyStation(work, 500);
  auto ask = std::make_shared<std::atomic<int>>(0);
  // Without the script's done marks, a segment being recorded lasts until something cuts it.
  c.make_source = [ask]() -> Result<std::unique_ptr<FrameSource>> {
    SimSourceOptions so;
    so.seed = 5;
    HILUMI_ASSIGN_OR_RETURN(auto inner, MakeSimSource(so));
    return std::unique_ptr<FrameSource>(
        new FaultySource(std::make_unique<NoScriptDone>(std::move(inner)), ask));
  };
  std::mutex mu;
  std::vector<std::string> warnings;
  HostOptions ho;
  ho.fps = 60;
  ho.on_event = [&](const std::string&, msg::OperatorEventKind kind, const std::string& m) {
    std::lock_guard<std::mutex> lock(mu);
    if (kind == msg::EVENT_WARNING || kind == msg::EVENT_SEGMENT_SEALED) warnings.push_back(m);
  };
  auto host = StationHost::Create(**dds, ho, {c});
  ASSERT_TRUE(host.ok()) << host.status().ToString();
  (*host)->Start();
  // Each bad frame once the station records (the third whatever it does), waiting for it
  // to be counted.
  const auto deadline = Clock::now() + 60s;
  auto wait_for = [&](auto done) {
    while (Clock::now() < deadline && !done((*host)->Views()[0])) {
      std::this_thread::sleep_for(5ms);
    }
    return done((*host)->Views()[0]);
  };
  uint64_t bad = 0;
  for (int kind : {1, 2, 3}) {
    const uint64_t sealed = (*host)->Views()[0].segments_sealed;
    if (kind != 3) {
      ASSERT_TRUE(wait_for([](const StationView& sv) { return sv.state == "recording"; }));
      std::this_thread::sleep_for(100ms);  // a few frames into the segment (60 fps)
    }
    ask->store(kind);
    bad += kind == 2 ? 2 : 1;  // the jump up, and the jump back down the frame after
    ASSERT_TRUE(wait_for([bad](const StationView& sv) { return sv.frames_bad >= bad; }));
    // The segment the bad frame cut is sealed before the next one may start.
    if (kind != 3) {
      ASSERT_TRUE(
          wait_for([sealed](const StationView& sv) { return sv.segments_sealed > sealed; }));
    }
  }
  (*host)->Stop();
  const StationView v = (*host)->Views()[0];
  EXPECT_EQ(v.frames_bad, 4u);
  EXPECT_EQ(v.uploads_pending, 0u);
  std::string all;
  for (const std::string& w : warnings) all += w + "\n";
  EXPECT_NE(all.find("frame not usable: pose"), std::string::npos) << all;
  EXPECT_NE(all.find("pose jumped"), std::string::npos) << all;
  EXPECT_NE(all.find("a camera gave no image"), std::string::npos) << all;
  // Both segments being recorded when a bad frame came (the NaN and the jump) were cut.
  size_t cuts = 0;
  for (size_t at = all.find("truncated: bad frame"); at != std::string::npos;
       at = all.find("truncated: bad frame", at + 1)) {
    ++cuts;
  }
  EXPECT_GE(cuts, 2u) << all;
  // Every stored frame is sound and none is the raised one.
  const std::string stored_dir =
      services.options.data_dir + "/rounds/" + std::to_string(round) + "/policy/a";
  size_t files = 0;
  for (const auto& entry : fs::directory_iterator(stored_dir)) {
    if (entry.path().extension() != ".hdf5") continue;
    ++files;
    EXPECT_TRUE(dataset::FindEpisodeDefects(entry.path().string()).empty()) << entry.path();
    auto e = dataset::ReadEpisodeFile(entry.path().string());
    ASSERT_TRUE(e.ok());
    for (const auto& q : e->qpos) EXPECT_LT(q[2], 0.6f) << entry.path();
  }
  EXPECT_GE(files, 2u);
}

// hilumi/observation and hilumi/action seen by a Cyclone DDS reader (the station writes with
// Fast DDS, domain 149): every action a_t received equals the state of observation t+1 of the
// same episode, and the frames on both sides of an unusable frame carry no action across it.
TEST(StationStreams, EachActionIsTheNextObservationsStateAndNoneCrossesAnUnusableFrame) {
  constexpr uint32_t kStreamsDomain = 149;
  const std::string work = hilumi::testing::FreshTempDir("station_streams");
  auto watcher_options = testing::Dds(kStreamsDomain, "watcher");
  watcher_options.vendor = transport::Vendor::kCycloneDds;
  auto watcher = transport::Participant::Create(watcher_options);
  ASSERT_TRUE(watcher.ok()) << watcher.status().ToString();
  using FrameKey = std::pair<std::string, uint64_t>;  // (episode, frame)
  std::mutex mu;
  std::map<FrameKey, msg::ActionPose> states, actions;
  auto obs_sub = (*watcher)->CreateSubscriber<msg::Observation>(
      transport::topics::kObservation,
      {.on_sample = [&](const msg::Observation& o, const transport::SampleInfo&) {
        std::lock_guard<std::mutex> lock(mu);
        states[{o.id().episode(), o.id().frame()}] = o.state();
      }});
  ASSERT_TRUE(obs_sub.ok()) << obs_sub.status().ToString();
  auto action_sub = (*watcher)->CreateSubscriber<msg::HumanAction>(
      transport::topics::kAction,
      {.on_sample = [&](const msg::HumanAction& a, const transport::SampleInfo&) {
        std::lock_guard<std::mutex> lock(mu);
        actions[{a.id().episode(), a.id().frame()}] = a.action();
      }});
  ASSERT_TRUE(action_sub.ok()) << action_sub.status().ToString();

  auto dds = transport::Participant::Create(testing::Dds(kStreamsDomain, "stations"));
  ASSERT_TRUE(dds.ok());
  StationConfig c;
  c.site = "a";
  c.station = "watched";
  c.spool.dir = work + "/spool";
  c.spool.min_free_bytes = 1 << 20;
  auto ask = std::make_shared<std::atomic<int>>(0);
  auto spoiled = std::make_shared<std::atomic<int64_t>>(-1);
  c.make_source = [ask, spoiled]() -> Result<std::unique_ptr<FrameSource>> {
    SimSourceOptions so;
    so.seed = 9;
    HILUMI_ASSIGN_OR_RETURN(auto inner, MakeSimSource(so));
    return std::unique_ptr<FrameSource>(new FaultySource(std::move(inner), ask, spoiled));
  };
  HostOptions ho;
  ho.fps = 60;
  auto host = StationHost::Create(**dds, ho, {c});
  ASSERT_TRUE(host.ok()) << host.status().ToString();
  (*host)->Start();
  auto wait_for_frames = [&](uint64_t n) {
    const auto deadline = Clock::now() + 30s;
    while (Clock::now() < deadline && (*host)->Views()[0].frames < n) {
      std::this_thread::sleep_for(5ms);
    }
  };
  wait_for_frames(60);
  ask->store(3);  // the next frame has no wrist image: not usable, not published
  wait_for_frames(180);
  (*host)->Stop();
  ASSERT_EQ((*host)->Views()[0].frames_bad, 1u);

  std::lock_guard<std::mutex> lock(mu);
  auto same = [](const msg::ActionPose& a, const msg::ActionPose& b) {
    return a.position().x() == b.position().x() && a.position().y() == b.position().y() &&
           a.position().z() == b.position().z() && a.orientation().w() == b.orientation().w() &&
           a.orientation().x() == b.orientation().x() &&
           a.orientation().y() == b.orientation().y() &&
           a.orientation().z() == b.orientation().z() && a.gripper() == b.gripper();
  };
  size_t compared = 0;
  for (const auto& [key, action] : actions) {
    auto next = states.find({key.first, key.second + 1});
    if (next == states.end()) continue;  // best effort: that observation was not received
    ++compared;
    EXPECT_TRUE(same(action, next->second)) << key.first << " frame " << key.second;
  }
  // Best effort on loopback loses few samples; most of the ~180 frames are compared.
  EXPECT_GE(compared, 120u) << actions.size() << " actions, " << states.size() << " observations";
  // The unusable frame b: its episode is the one whose frames b-1 and b+1 were received
  // and b not (the station publishes nothing of an unusable frame).
  const int64_t b = spoiled->load();
  ASSERT_GE(b, 1) << "the spoiled frame was an episode's first: nothing to check across";
  std::vector<std::string> episodes;
  for (const auto& [key, state] : states) {
    if (static_cast<int64_t>(key.second) == b - 1 && states.count({key.first, b + 1}) &&
        !states.count({key.first, b})) {
      episodes.push_back(key.first);
    }
  }
  ASSERT_EQ(episodes.size(), 1u) << "frame " << b << " is not the one gap among the observations";
  const uint64_t ub = static_cast<uint64_t>(b);
  EXPECT_FALSE(actions.count({episodes[0], ub - 1})) << "an action across unusable frame " << b;
  EXPECT_FALSE(actions.count({episodes[0], ub})) << "an action for unusable frame " << b;
  EXPECT_TRUE(actions.count({episodes[0], ub + 1})) << "actions resume after frame " << b;
  std::filesystem::remove_all(work);
}

// Also the pre-roll: the segment begins at the frame of the probe whose verdict triggered it
// (a multiple of policy_stride, T or more frames before the verdict), with those frames'
// own poses.
TEST_F(StationEndToEnd, TheOperatorsDoneMarkEndsTheSegmentUntruncatedWithTheNextPosesAsItsTail) {
  ASSERT_TRUE(error_->empty()) << *error_;
  const std::string work = hilumi::testing::FreshTempDir("station_mark_done");
  Services services;
  ASSERT_TRUE(services.Start(kDomain + 6, *dir_, work));
  const uint32_t round = services.StartRound({{"a", {"pol"}}}, EveryVerdictTriggers(2000));
  ASSERT_GT(round, 0u);
  auto dds = transport::Participant::Create(testing::Dds(kDomain + 6, "stations"));
  ASSERT_TRUE(dds.ok());
  StationConfig c = PolicyStation(work, 500);
  c.max_segment_frames = 300;
  // At fps 60 a verdict may come T + 60 frames (the request budget) after its probe: keep
  // enough frames that the probe's is still there.
  c.pre_roll_frames = 120;
  c.make_source = []() -> Result<std::unique_ptr<FrameSource>> {
    HILUMI_ASSIGN_OR_RETURN(auto inner, MakeSimSource(SimSourceOptions{}));
    return std::unique_ptr<FrameSource>(new NoScriptDone(std::move(inner)));
  };
  HostOptions ho;
  ho.fps = 60;
  auto host = StationHost::Create(**dds, ho, {c});
  ASSERT_TRUE(host.ok()) << host.status().ToString();
  EXPECT_EQ((*host)->MarkDone("a/nobody").code(), StatusCode::kNotFound);
  (*host)->Start();
  const auto deadline = Clock::now() + 30s;
  while (Clock::now() < deadline && (*host)->Views()[0].state != "recording") {
    std::this_thread::sleep_for(5ms);
  }
  std::this_thread::sleep_for(200ms);  // about 12 frames recorded after the pre-roll
  ASSERT_TRUE((*host)->MarkDone("a/pol").ok());
  while (Clock::now() < deadline && (*host)->Views()[0].segments_acked == 0) {
    std::this_thread::sleep_for(5ms);
  }
  (*host)->Stop();
  const std::string stored_dir =
      services.options.data_dir + "/rounds/" + std::to_string(round) + "/policy/a";
  std::vector<dataset::Episode> stored;
  for (const auto& entry : fs::directory_iterator(stored_dir)) {
    auto e = dataset::ReadEpisodeFile(entry.path().string());
    ASSERT_TRUE(e.ok());
    stored.push_back(std::move(*e));
  }
  ASSERT_FALSE(stored.empty());
  // The first segment: ended by the mark, long before max_segment_frames, not truncated.
  std::sort(stored.begin(), stored.end(),
            [](const auto& a, const auto& b) { return a.timestamp.front() < b.timestamp.front(); });
  const dataset::Episode& first = stored[0];
  EXPECT_FALSE(first.meta.truncated);
  EXPECT_GE(first.size(), 2u);
  EXPECT_LT(first.size(), 100u);

  // Its action tail: the poses of the T - 1 frames after the one its last action came from
  // (fewer if the scene ended first), read from a second run of the same simulated source.
  const uint64_t scene = SceneOf(first.meta.episode_id);
  ASSERT_GT(scene, 0u) << first.meta.episode_id;
  const auto last = static_cast<uint64_t>(first.frame_id.back());
  auto replay = MakeSimSource(SimSourceOptions{});
  ASSERT_TRUE(replay.ok());
  std::vector<dataset::PoseVector> after;  // poses of frames last + 1 .. last + T of the scene
  std::map<uint64_t, dataset::PoseVector> in_scene;  // every pose of the scene up to last
  uint64_t n = 0, t = 0;
  while (n <= scene) {
    auto f = (*replay)->Next();
    ASSERT_TRUE(f.ok());
    if (f->episode_start) {
      ++n;
      t = 0;
    } else {
      ++t;
    }
    if (n == scene && t <= last) in_scene[t] = f->pose;
    if (n == scene && t > last && t <= last + c.chunk_length) after.push_back(f->pose);
    if (n == scene && t == last + c.chunk_length) break;
  }
  // Pre-roll: from the probe's frame, consecutive frames with the source's poses.
  const auto start = static_cast<uint64_t>(first.frame_id.front());
  EXPECT_EQ(start % c.policy_stride, 0u) << "not a probe's frame";
  EXPECT_GE(static_cast<uint64_t>(first.meta.trigger.frame), start + c.chunk_length);
  for (size_t i = 0; i < first.size(); ++i) {
    EXPECT_EQ(static_cast<uint64_t>(first.frame_id[i]), start + i);
    EXPECT_EQ(first.qpos[i], in_scene[start + i]) << "frame " << start + i;
  }
  ASSERT_FALSE(after.empty()) << "the scene ended at the segment's last frame";
  EXPECT_EQ(first.action.back(), after.front());
  const std::vector<dataset::PoseVector> tail(after.begin() + 1, after.end());
  EXPECT_EQ(first.action_tail.size(), c.chunk_length - 1) << "the scene ended within the tail";
  EXPECT_EQ(first.action_tail, tail);
}

// Spoils (NaN x) the pose of the frame `after` frames past each subtask done mark of the
// simulator's script, unless the scene ends first.
class SpoilAfterDone final : public FrameSource {
 public:
  SpoilAfterDone(std::unique_ptr<FrameSource> inner, int after)
      : inner_(std::move(inner)), after_(after) {}
  Result<CapturedFrame> Next() override {
    auto f = inner_->Next();
    if (!f.ok()) return f;
    if (f->episode_start) countdown_ = 0;
    if (countdown_ > 0 && --countdown_ == 0) f->pose[0] = std::nanf("");
    if (f->subtask_done) countdown_ = after_;
    return f;
  }
  std::string Describe() const override { return "simulator, a bad pose after each done mark"; }

 private:
  std::unique_ptr<FrameSource> inner_;
  int after_;
  int countdown_ = 0;
};

// A segment ended by the script's done mark at frame d (its last frame; d + 1 when the mark
// came where one frame more was needed to use up the lease) takes the next frame's pose as
// its last action and the poses after that as its action tail; the unusable frame 15 frames
// after the mark ends the tail (13 actions of T - 1 = 19 when the segment ends at the
// mark), and a scene that ends sooner (the simulator's last frame is 9 frames after the
// stacking's done mark) ends it at the scene's last pose. Every stored tail is compared
// with a second run of the same simulated source.
TEST_F(StationEndToEnd, AnUnusableFrameOrTheScenesEndCutsTheActionTailAtTheLastGoodPose) {
  ASSERT_TRUE(error_->empty()) << *error_;
  const std::string work = hilumi::testing::FreshTempDir("station_tail_cut");
  Services services;
  ASSERT_TRUE(services.Start(kDomain + 10, *dir_, work));
  const uint32_t round = services.StartRound({{"a", {"pol"}}}, EveryVerdictTriggers(2000));
  ASSERT_GT(round, 0u);
  auto dds = transport::Participant::Create(testing::Dds(kDomain + 10, "stations"));
  ASSERT_TRUE(dds.ok());
  StationConfig c = PolicyStation(work, 500);
  c.max_segment_frames = 300;
  c.pre_roll_frames = 120;
  constexpr int kSpoilAfter = 15;
  c.make_source = []() -> Result<std::unique_ptr<FrameSource>> {
    HILUMI_ASSIGN_OR_RETURN(auto inner, MakeSimSource(SimSourceOptions{}));
    return std::unique_ptr<FrameSource>(new SpoilAfterDone(std::move(inner), kSpoilAfter));
  };
  HostOptions ho;
  ho.fps = 60;
  auto host = StationHost::Create(**dds, ho, {c});
  ASSERT_TRUE(host.ok()) << host.status().ToString();
  (*host)->Start();
  const auto deadline = Clock::now() + 60s;
  while (Clock::now() < deadline && (*host)->Views()[0].segments_acked < 6) {
    std::this_thread::sleep_for(5ms);
  }
  (*host)->Stop();
  const std::string stored_dir =
      services.options.data_dir + "/rounds/" + std::to_string(round) + "/policy/a";
  std::vector<dataset::Episode> done;  // the segments a done mark ended
  for (const auto& entry : fs::directory_iterator(stored_dir)) {
    auto e = dataset::ReadEpisodeFile(entry.path().string());
    ASSERT_TRUE(e.ok());
    if (!e->meta.truncated) done.push_back(std::move(*e));
  }
  ASSERT_FALSE(done.empty());
  // The source's poses and done marks per scene, scenes numbered from 1 as the station
  // numbers them.
  std::map<uint64_t, std::vector<dataset::PoseVector>> scenes;
  std::map<uint64_t, std::vector<bool>> marks;
  uint64_t last_scene = 0;
  for (const auto& e : done) {
    ASSERT_GT(SceneOf(e.meta.episode_id), 0u) << e.meta.episode_id;
    last_scene = std::max(last_scene, SceneOf(e.meta.episode_id));
  }
  auto replay = MakeSimSource(SimSourceOptions{});
  ASSERT_TRUE(replay.ok());
  for (uint64_t n = 0;;) {
    auto f = (*replay)->Next();
    ASSERT_TRUE(f.ok());
    if (f->episode_start && ++n > last_scene + 1) break;
    if (n >= 1) {
      scenes[n].push_back(f->pose);
      marks[n].push_back(f->subtask_done);
    }
  }
  size_t cut_by_the_bad_frame = 0, cut_by_the_scene_end = 0;
  for (const auto& e : done) {
    const std::string& id = e.meta.episode_id;
    const uint64_t scene = SceneOf(id);
    const auto& poses = scenes[scene];
    const auto d = static_cast<size_t>(e.frame_id.back());
    ASSERT_LT(d + 1, poses.size()) << id;
    ASSERT_TRUE(marks[scene][d] || (d > 0 && marks[scene][d - 1])) << id << ": no mark at " << d;
    const size_t mark = marks[scene][d] ? d : d - 1;
    EXPECT_EQ(e.action.back(), poses[d + 1]) << id;
    // Tail: the poses of d + 2 up to the bad frame at mark + kSpoilAfter or the scene's end.
    const size_t bad = mark + kSpoilAfter;
    const size_t end = std::min(bad, poses.size());
    const std::vector<dataset::PoseVector> want(poses.begin() + static_cast<long>(d + 2),
                                                poses.begin() + static_cast<long>(end));
    EXPECT_EQ(e.action_tail, want)
        << id << ": tail " << e.action_tail.size() << ", frame " << d << " of " << poses.size();
    if (bad < poses.size()) ++cut_by_the_bad_frame;
    if (poses.size() < bad) ++cut_by_the_scene_end;
  }
  EXPECT_GE(cut_by_the_bad_frame, 1u);
  EXPECT_GE(cut_by_the_scene_end, 1u);
}

// The station's spool on a 4 MiB tmpfs (root only): a segment over endless scenes grows in
// the log until the disk is nearly full, and its seal (the HDF5 copy needs as much room
// again) does not fit. The failed
// seal is warned about with the frames kept, shown in the station's status, and the frames
// stay counted as spooled (not drained). Once the disk is bigger the station seals that
// segment on its own and uploads it; the stored file is the same bytes and holds every
// frame the log kept.
TEST_F(StationEndToEnd, AFailedSealOnAFullSpoolDiskIsReportedAndRetriedUntilTheSegmentIsStored) {
  ASSERT_TRUE(error_->empty()) << *error_;
  const std::string work = hilumi::testing::FreshTempDir("station_disk_full");
  testing::Tmpfs disk(work + "/spool", "4m");
  if (!disk.ok()) GTEST_SKIP() << "needs a tmpfs mount: " << disk.error();
  Services services;
  ASSERT_TRUE(services.Start(kDomain + 9, *dir_, work));
  const uint32_t round = services.StartRound({{"a", {"pol"}}}, EveryVerdictTriggers(4000));
  ASSERT_GT(round, 0u);
  auto dds = transport::Participant::Create(testing::Dds(kDomain + 9, "stations"));
  ASSERT_TRUE(dds.ok());
  StationConfig c = PolicyStation(work, 2000);
  c.max_segment_frames = 2000;  // the full disk ends the segment, not its length
  c.max_pose_jump_m = 10.0;     // scenes follow each other within one (OneLongScene)
  c.spool.keep_acked = true;
  c.make_source = []() -> Result<std::unique_ptr<FrameSource>> {
    HILUMI_ASSIGN_OR_RETURN(auto inner, MakeSimSource(SimSourceOptions{}));
    return std::unique_ptr<FrameSource>(
        new NoScriptDone(std::make_unique<OneLongScene>(std::move(inner))));
  };
  std::mutex mu;
  std::vector<std::string> events;
  HostOptions ho;
  ho.fps = 60;
  ho.on_event = [&](const std::string&, msg::OperatorEventKind, const std::string& m) {
    std::lock_guard<std::mutex> lock(mu);
    events.push_back(m);
  };
  auto find_event = [&](const std::string& part) {
    std::lock_guard<std::mutex> lock(mu);
    for (const std::string& e : events) {
      if (e.find(part) != std::string::npos) return e;
    }
    return std::string();
  };
  auto host = StationHost::Create(**dds, ho, {c});
  ASSERT_TRUE(host.ok()) << host.status().ToString();
  (*host)->Start();
  auto deadline = Clock::now() + 60s;
  while (Clock::now() < deadline && (*host)->Views()[0].segments_unsealed == 0) {
    std::this_thread::sleep_for(5ms);
  }
  const StationView full = (*host)->Views()[0];
  ASSERT_EQ(full.segments_unsealed, 1u) << full.state << ": " << full.detail;
  EXPECT_NE(full.detail.find("1 segment not sealed"), std::string::npos) << full.detail;
  EXPECT_FALSE((*host)->Drained());
  // "cannot seal <dir> (<n> frames kept in its log, sealing again every 5 s): <why>"
  const std::string warning = find_event("cannot seal ");
  ASSERT_FALSE(warning.empty());
  const std::string seg_dir = warning.substr(12, warning.find(" (") - 12);
  const uint64_t kept = std::stoull(warning.substr(warning.find(" (") + 2));
  EXPECT_GE(kept, 20u) << warning;
  EXPECT_GE(full.frames_spooled, kept);
  EXPECT_EQ(full.segments_sealed, 0u);

  ASSERT_TRUE(disk.Resize("256m"));
  deadline = Clock::now() + 30s;
  while (Clock::now() < deadline && (*host)->Views()[0].segments_unsealed > 0) {
    std::this_thread::sleep_for(5ms);
  }
  EXPECT_EQ((*host)->Views()[0].segments_unsealed, 0u);
  const std::string later = find_event("sealed on a later try");
  EXPECT_NE(later.find(std::to_string(kept) + " frames"), std::string::npos) << later;
  (*host)->Stop();  // uploads what is sealed (drain_ms)
  // acked/<episode id>/ holds the segment once the coordinator stored it.
  const std::string acked = c.spool.dir + "/acked/" + fs::path(seg_dir).filename().string();
  ASSERT_TRUE(fs::exists(acked + "/segment.hdf5")) << acked << " not acknowledged";
  auto sha = Sha256File(acked + "/segment.hdf5");
  ASSERT_TRUE(sha.ok());
  auto logged = Spool::ReadFrames(acked);
  ASSERT_TRUE(logged.ok());
  EXPECT_EQ(logged->size(), kept);
  const std::string stored_dir =
      services.options.data_dir + "/rounds/" + std::to_string(round) + "/policy/a";
  bool found = false;
  for (const auto& entry : fs::directory_iterator(stored_dir)) {
    if (entry.path().extension() != ".hdf5" || *Sha256File(entry.path().string()) != *sha) {
      continue;
    }
    found = true;
    auto e = dataset::ReadEpisodeFile(entry.path().string());
    ASSERT_TRUE(e.ok());
    EXPECT_EQ(e->size(), kept);
    EXPECT_TRUE(e->meta.truncated);
  }
  EXPECT_TRUE(found) << "the resealed segment is not among the stored files";
}

}  // namespace
}  // namespace hilumi::stations
