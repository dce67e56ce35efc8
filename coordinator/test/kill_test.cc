// The coordinator as a process (build/hilumi coordinator, Cyclone DDS, domain 134) killed
// with SIGKILL again and again while two stand-in stations lease frames and upload segments
// over DDS, and restarted on the same ledger each time. The stations retry what failed and
// go on; at the end every frame they were acknowledged is stored exactly once and the round
// becomes ready with exactly B frames per stream.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <nlohmann/json.hpp>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "hilumi/base/file_util.h"
#include "hilumi/dataset/manifest.h"
#include "hilumi/testing/temp_dir.h"
#include "hilumi/transport/participant.h"
#include "stand_in_station.h"

#ifndef HILUMI_BIN
#error "HILUMI_BIN (the hilumi executable) comes from coordinator/CMakeLists.txt"
#endif

extern char** environ;

namespace hilumi::coordinator {
namespace {

using namespace std::chrono_literals;
namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

constexpr int kDomain = 134;
constexpr uint32_t kBudget = 120;  // 60 frames per site and stream
constexpr uint32_t kLeaseFrames = 5;
constexpr int kKills = 4;

class CoordinatorProcess {
 public:
  explicit CoordinatorProcess(std::string dir) : dir_(std::move(dir)) {}
  ~CoordinatorProcess() { Kill(); }

  void Start() {
    const std::string log = dir_ + "/coordinator.log";
    std::vector<std::string> args = {
        HILUMI_BIN, "coordinator",       "--config", dir_ + "/coordinator.yaml",
        "--db",     dir_ + "/ledger.db", "--data",   dir_ + "/data",
        "--dds",    "cyclonedds",        "--domain", std::to_string(kDomain)};
    std::vector<char*> argv;
    for (auto& a : args) argv.push_back(a.data());
    argv.push_back(nullptr);
    posix_spawn_file_actions_t fa;
    posix_spawn_file_actions_init(&fa);
    posix_spawn_file_actions_addopen(&fa, STDOUT_FILENO, log.c_str(), O_WRONLY | O_CREAT | O_APPEND,
                                     0644);
    posix_spawn_file_actions_adddup2(&fa, STDOUT_FILENO, STDERR_FILENO);
    const int err = ::posix_spawn(&pid_, argv[0], &fa, nullptr, argv.data(), environ);
    posix_spawn_file_actions_destroy(&fa);
    ASSERT_EQ(err, 0) << "cannot start " << HILUMI_BIN;
  }

  void Kill() {
    if (pid_ <= 0) return;
    ::kill(pid_, SIGKILL);
    int status = 0;
    ::waitpid(pid_, &status, 0);
    pid_ = -1;
  }

 private:
  std::string dir_;
  pid_t pid_ = -1;
};

// `hilumi admin ARGS` with the test's token; its standard output.
std::string Admin(const std::string& args) {
  const std::string cmd = std::string("HILUMI_ADMIN_TOKEN=kill-test ") + HILUMI_BIN +
                          " admin --dds cyclonedds --domain " + std::to_string(kDomain) +
                          " --timeout-ms 3000 " + args + " 2>/dev/null";
  std::string out;
  if (FILE* p = ::popen(cmd.c_str(), "r")) {
    char buf[4096];
    size_t n;
    while ((n = std::fread(buf, 1, sizeof buf, p)) > 0) out.append(buf, n);
    ::pclose(p);
  }
  return out;
}

// Retries an admin command until it prints something (the coordinator may be starting).
std::string AdminRetry(const std::string& args, std::chrono::seconds limit = 30s) {
  const auto end = Clock::now() + limit;
  std::string out;
  while (out.empty() && Clock::now() < end) {
    out = Admin(args);
    if (out.empty()) std::this_thread::sleep_for(200ms);
  }
  return out;
}

TEST(CoordinatorKill, SigkillDuringCollectionLosesAndDoubleCountsNothing) {
  const std::string dir = hilumi::testing::FreshTempDir("coordinator_kill");
  fs::create_directories(dir + "/station");
  {
    std::ofstream(dir + "/token") << "kill-test\n";
    std::ofstream y(dir + "/coordinator.yaml");
    y << "coordinator:\n  tick_ms: 50\n  admin_token_file: " << dir << "/token\n"
      << "sites:\n  - {name: a, utc_offset_min: 0}\n  - {name: b, utc_offset_min: 0}\n"
      << "stations:\n  - {id: a/st1, site: a}\n  - {id: b/st1, site: b}\n";
  }
  CoordinatorProcess coordinator(dir);
  coordinator.Start();
  ASSERT_NE(AdminRetry("round list"), "") << "the coordinator did not answer";
  const std::string planned = Admin("round plan --task stack --budget " + std::to_string(kBudget) +
                                    " --sites a,b --order parallel --lease-frames " +
                                    std::to_string(kLeaseFrames) + " --lease-ttl-ms 4000");
  ASSERT_EQ(planned, "planned round 1\n");
  ASSERT_EQ(Admin("round start 1"), "round 1 is collecting\n");

  transport::ParticipantOptions po;
  po.vendor = transport::Vendor::kCycloneDds;
  po.domain_id = kDomain;
  auto participant = transport::Participant::Create(po);
  ASSERT_TRUE(participant.ok()) << participant.status().ToString();

  std::atomic<bool> collecting{true};
  std::atomic<int> kills_while_collecting{0};
  std::thread killer([&] {
    for (int k = 0; k < kKills && collecting.load(); ++k) {
      std::this_thread::sleep_for(std::chrono::milliseconds(700 + 150 * k));
      if (!collecting.load()) break;
      coordinator.Kill();
      ++kills_while_collecting;
      std::this_thread::sleep_for(300ms);
      coordinator.Start();
    }
  });

  std::mutex mu;
  std::set<uint64_t> epochs;  // seen on grants and acks
  int across_restart = 0;     // uploads acknowledged by a later coordinator than their grant
  std::vector<std::string> failures;
  uint32_t acked[2][2] = {};  // [site][stream]: frames acknowledged as stored
  auto run_station = [&](int site_index) {
    const std::string site = site_index == 0 ? "a" : "b";
    testing::StandInStation st(**participant, site, site + "/st1", dir + "/station");
    const auto end = Clock::now() + 120s;
    int n = 0;
    for (int s = 0; s < 2; ++s) {
      const msg::Stream stream = s == 0 ? msg::STREAM_ADVANTAGE : msg::STREAM_POLICY;
      while (acked[site_index][s] < kBudget / 2 && Clock::now() < end) {
        auto lease = st.Lease(1, stream, kLeaseFrames, 1000ms);
        if (!lease.ok() || lease->frames_granted() == 0) {
          // The coordinator is down, or a lease of a grant whose answer was lost still
          // holds the frames until it expires.
          std::this_thread::sleep_for(100ms);
          continue;
        }
        {
          std::lock_guard<std::mutex> lock(mu);
          epochs.insert(lease->epoch());
        }
        auto ack = st.Upload(*lease, lease->frames_granted(), "k" + std::to_string(++n), -1, 60s);
        std::lock_guard<std::mutex> lock(mu);
        if (!ack.ok() || ack->code() != msg::ACK_STORED) {
          failures.push_back(site + ": " + (ack.ok() ? "not stored" : ack.status().ToString()));
          return;
        }
        if (ack->frames_counted() != lease->frames_granted()) {
          failures.push_back(site + ": counted " + std::to_string(ack->frames_counted()) + " of " +
                             std::to_string(lease->frames_granted()));
          return;
        }
        epochs.insert(ack->epoch());
        if (ack->epoch() != lease->epoch()) ++across_restart;
        acked[site_index][s] += ack->frames_counted();
      }
    }
  };
  std::thread a([&] { run_station(0); });
  std::thread b([&] { run_station(1); });
  a.join();
  b.join();
  collecting = false;
  killer.join();
  ASSERT_TRUE(failures.empty()) << failures.front();
  EXPECT_GE(kills_while_collecting.load(), 3);
  EXPECT_GE(epochs.size(), 2u);  // the stations went on with a restarted coordinator
  // At least one kill hit a segment between its grant and its ack (most do: uploading is most
  // of a station's time), so an upload survived a restart of its receiver.
  EXPECT_GE(across_restart, 1);
  std::printf("kills while collecting: %d, epochs seen: %zu, uploads across a restart: %d\n",
              kills_while_collecting.load(), epochs.size(), across_restart);
  for (int site = 0; site < 2; ++site) {
    for (int s = 0; s < 2; ++s) EXPECT_EQ(acked[site][s], kBudget / 2) << site << "/" << s;
  }

  // The last coordinator seals the round from its ledger: exactly B per stream, each site
  // directory a dataset that passes the dataset checks.
  std::string phase;
  nlohmann::json status;
  const auto end = Clock::now() + 30s;
  while (phase != "ready" && Clock::now() < end) {
    const std::string out = AdminRetry("--json round status 1");
    status = nlohmann::json::parse(out, nullptr, /*allow_exceptions=*/false);
    phase = status.is_object() ? status.value("phase", "") : "";
    if (phase != "ready") std::this_thread::sleep_for(200ms);
  }
  ASSERT_EQ(phase, "ready") << status.dump();
  EXPECT_EQ(status["stored_advantage"], kBudget);
  EXPECT_EQ(status["stored_policy"], kBudget);
  auto round = ReadFileBytes(dir + "/data/rounds/1/round.json", 1 << 20);
  ASSERT_TRUE(round.ok()) << round.status().ToString();
  const auto j = nlohmann::json::parse(*round);
  for (const char* stream : {"advantage", "policy"}) {
    EXPECT_EQ(j[stream]["frames"], kBudget) << stream;
    for (const char* site : {"a", "b"}) {
      const std::string site_dir = dir + "/data/rounds/1/" + stream + "/" + site;
      const dataset::DatasetReport report = dataset::CheckDataset(site_dir);
      EXPECT_TRUE(report.defects.empty()) << site_dir << ": " << report.defects.front();
      EXPECT_EQ(j[stream]["sites"][site]["frames"], kBudget / 2) << stream << " " << site;
    }
  }
}

}  // namespace
}  // namespace hilumi::coordinator
