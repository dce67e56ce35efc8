// `hilumi station` as a process, killed with SIGKILL while it records a segment, then started
// again on the same spool. Against an in-process reference server and coordinator (Fast DDS,
// domain 144). Every frame the spool held at the kill reaches the store exactly once: the cut
// segment is sealed as truncated at its last whole frame and uploaded, nothing is counted
// twice, and `hilumi dataset check` passes on an indexed copy of the stored directory.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <thread>

#include "hilumi/base/file_util.h"
#include "hilumi/dataset/hdf5_episode.h"
#include "hilumi/stations/spool.h"
#include "services.h"

extern char** environ;

namespace hilumi::stations {
namespace {

using namespace std::chrono_literals;
namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

constexpr uint32_t kDomain = 144;

class StationProcess {
 public:
  StationProcess(std::string work, std::string log)
      : work_(std::move(work)), log_(std::move(log)) {}
  ~StationProcess() { Signal(SIGKILL); }

  void Start() {
    std::vector<std::string> args = {HILUMI_BIN,
                                     "station",
                                     "--sim",
                                     "--count",
                                     "1",
                                     "--sites",
                                     "a",
                                     "--stream",
                                     "policy",
                                     "--ood-share",
                                     "1",
                                     "--spool",
                                     work_ + "/spool",
                                     "--fps",
                                     "60",
                                     "--log-every-s",
                                     "1",
                                     "--domain",
                                     std::to_string(kDomain)};
    std::vector<char*> argv;
    for (auto& a : args) argv.push_back(a.data());
    argv.push_back(nullptr);
    posix_spawn_file_actions_t fa;
    posix_spawn_file_actions_init(&fa);
    posix_spawn_file_actions_addopen(&fa, STDOUT_FILENO, log_.c_str(),
                                     O_WRONLY | O_CREAT | O_APPEND, 0644);
    posix_spawn_file_actions_adddup2(&fa, STDOUT_FILENO, STDERR_FILENO);
    const int err = ::posix_spawn(&pid_, argv[0], &fa, nullptr, argv.data(), environ);
    posix_spawn_file_actions_destroy(&fa);
    ASSERT_EQ(err, 0) << "cannot start " << HILUMI_BIN;
  }

  // Sends `sig` and waits for the exit; the exit status.
  int Signal(int sig) {
    if (pid_ <= 0) return -1;
    ::kill(pid_, sig);
    int status = 0;
    ::waitpid(pid_, &status, 0);
    pid_ = -1;
    return status;
  }

 private:
  std::string work_, log_;
  pid_t pid_ = -1;
};

// Segment directories in the spool that are not sealed yet (a recording in progress).
std::vector<std::string> Recording(const std::string& spool) {
  std::vector<std::string> out;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(spool, ec)) {
    if (e.is_directory() && fs::exists(e.path() / "frames.log") &&
        !fs::exists(e.path() / "sealed.json") &&
        fs::file_size(e.path() / "frames.log", ec) > 100000) {
      out.push_back(e.path().string());
    }
  }
  return out;
}

std::string ReadAll(const std::string& path) {
  std::ifstream in(path);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

TEST(StationKill, SigkillMidSegmentLosesNoRecordedFrameAndCountsNoneTwice) {
  const std::string models = hilumi::testing::FreshTempDir("station_kill_models");
  const std::string made = testing::MakeReferenceModels(models);
  ASSERT_TRUE(made.empty()) << made;
  const std::string work = hilumi::testing::FreshTempDir("station_kill");
  testing::Services services;
  ASSERT_TRUE(services.Start(kDomain, models, work));
  coordinator::RoundPlan plan;
  plan.task = "stack";
  plan.budget = 2000;  // never filled here
  plan.order = coordinator::StreamOrder::kParallel;
  plan.tau_p = 0.05;
  plan.tau_a = 0.227;
  const uint32_t round = services.StartRound({{"a", {"sim-000"}}}, plan);
  ASSERT_GT(round, 0u);
  const std::string spool = work + "/spool/a-sim-000";
  const std::string log = work + "/station.log";

  StationProcess station(work, log);
  station.Start();
  // Kill it once it has been recording a segment for a while.
  std::vector<std::string> cut;
  const auto deadline = Clock::now() + 60s;
  while (Clock::now() < deadline && cut.empty()) {
    std::this_thread::sleep_for(20ms);
    cut = Recording(spool);
  }
  ASSERT_EQ(cut.size(), 1u) << "no segment recording within 60 s:\n" << ReadAll(log);
  const int status = station.Signal(SIGKILL);
  ASSERT_TRUE(WIFSIGNALED(status) && WTERMSIG(status) == SIGKILL);

  // What the spool holds now is what must arrive: every whole frame of every segment.
  std::map<std::string, std::vector<SpoolFrame>> held;  // episode id -> frames
  for (const auto& e : fs::directory_iterator(spool)) {
    if (!e.is_directory() || !fs::exists(e.path() / "frames.log")) continue;
    if (fs::exists(e.path() / "acked.json")) continue;  // acknowledged already
    auto frames = Spool::ReadFrames(e.path().string());
    ASSERT_TRUE(frames.ok()) << frames.status().ToString();
    held[e.path().filename().string()] = std::move(*frames);
  }
  ASSERT_GT(held[fs::path(cut[0]).filename().string()].size(), 0u);
  auto before = services.coordinator->Progress(round);
  ASSERT_TRUE(before.ok());
  const std::string stored_dir =
      services.options.data_dir + "/rounds/" + std::to_string(round) + "/policy/a";
  // Held segments the coordinator had not stored yet when the station died.
  uint64_t held_new = 0;
  for (const auto& [id, frames] : held) {
    if (!fs::exists(stored_dir + "/" + dataset::EpisodeFileName(id))) held_new += frames.size();
  }

  // Start again on the same spool: the cut segment is sealed and uploaded.
  station.Start();
  auto all_stored = [&] {
    for (const auto& [id, frames] : held) {
      if (!fs::exists(stored_dir + "/" + dataset::EpisodeFileName(id))) return false;
    }
    return true;
  };
  const auto deadline2 = Clock::now() + 60s;
  while (Clock::now() < deadline2 && !all_stored()) std::this_thread::sleep_for(50ms);
  const int term = station.Signal(SIGTERM);
  EXPECT_TRUE(WIFEXITED(term) && WEXITSTATUS(term) == 0) << ReadAll(log);
  const std::string out = ReadAll(log);
  EXPECT_NE(out.find("sealed now from a cut recording"), std::string::npos) << out;
  ASSERT_TRUE(all_stored()) << out;

  // Each held segment is stored once, with exactly the frames the spool held.
  for (const auto& [id, frames] : held) {
    auto e = dataset::ReadEpisodeFile(stored_dir + "/" + dataset::EpisodeFileName(id));
    ASSERT_TRUE(e.ok()) << e.status().ToString();
    ASSERT_EQ(e->size(), frames.size()) << id;
    for (size_t t = 0; t < frames.size(); ++t) {
      EXPECT_EQ(e->wrist[t], frames[t].wrist) << id << " " << t;
      EXPECT_EQ(e->qpos[t], frames[t].qpos) << id << " " << t;
    }
    if (id == fs::path(cut[0]).filename().string()) {
      EXPECT_TRUE(e->meta.truncated);
    }
  }
  // Counted once: the ledger's stored frames equal the frames of the files in the store.
  uint64_t file_frames = 0;
  for (const auto& e : fs::directory_iterator(stored_dir)) {
    if (e.path().extension() != ".hdf5") continue;
    auto h = dataset::ReadEpisodeHeader(e.path().string());
    ASSERT_TRUE(h.ok());
    file_frames += h->frames;
  }
  auto after = services.coordinator->Progress(round);
  ASSERT_TRUE(after.ok());
  EXPECT_EQ(after->stored_policy, file_frames);
  EXPECT_GE(after->stored_policy, before->stored_policy + held_new);
  // The round is still collecting (no manifest yet): check a copy indexed here.
  const std::string copy = work + "/check";
  fs::copy(stored_dir, copy, fs::copy_options::recursive);
  const std::string bin = HILUMI_BIN;
  const std::string index = testing::Shell(bin + " dataset index " + copy);
  EXPECT_TRUE(index.empty()) << index;
  const std::string check = testing::Shell(bin + " dataset check " + copy);
  EXPECT_TRUE(check.empty()) << check;
  fs::remove_all(models);
}

}  // namespace
}  // namespace hilumi::stations
