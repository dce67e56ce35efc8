// Simulated stations (StationHost, two sites) against a reference-backend inference server
// and the coordinator, over real DDS (Fast DDS, domain 142), for one round. Every stored
// segment was triggered by a detector, its file is byte-identical to the one the station
// sealed from its spool (kept with keep_acked), the frames in the spool's log are the
// frames in the stored file, and `hilumi dataset check` passes on every stored directory.
#include "hilumi/stations/station.h"

#include <gtest/gtest.h>

#include <chrono>
#include <filesystem>
#include <iostream>
#include <map>
#include <thread>

#include "hilumi/base/file_util.h"
#include "hilumi/base/sha256.h"
#include "hilumi/coordinator/coordinator.h"
#include "hilumi/dataset/hdf5_episode.h"
#include "hilumi/dataset/manifest.h"
#include "hilumi/inference/backend.h"
#include "hilumi/inference/server.h"
#include "hilumi/testing/temp_dir.h"
#include "services.h"

#ifndef HILUMI_BIN
#error "HILUMI_BIN (the hilumi executable) comes from stations/CMakeLists.txt"
#endif

namespace hilumi::stations {
namespace {

using namespace std::chrono_literals;
namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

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
  plan.tau_p = 0.05;   // low on purpose: the simulator's out-of-distribution scenes trigger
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
               " triggers=" + std::to_string(v.triggers) + " recorded=" +
               std::to_string(v.frames_recorded) + " acked=" + std::to_string(v.frames_acked) +
               " failed=" + std::to_string(v.requests_failed) +
               " es=" + std::to_string(v.last_es) + " a=" + std::to_string(v.last_advantage) +
               " frames=" + std::to_string(v.frames) + "\n";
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
      const std::string check = testing::Shell(std::string(HILUMI_BIN) + " dataset check " + stored_dir);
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

}  // namespace
}  // namespace hilumi::stations
