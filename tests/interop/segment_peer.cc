// One side of the multi-process segment transfer test and benchmark
// (run_segment_kill.sh, tests/bench/run_segment_bench.sh).
//
//   hilumi_segment_peer receive --dds cyclonedds --domain 140 --dir R --store S
//     Runs a SegmentReceiver in R. Its handler hard-links each complete
//     segment into S (idempotent: a segment already in S is not linked
//     again) and appends "linked <id>" or "again <id>" to S/handled.log on
//     every call.
//     Prints "stats chunks_stored=<n> segments_stored=<n>" every 20 ms until
//     SIGTERM / SIGINT (or SIGKILL, which is the point).
//
//   hilumi_segment_peer send --dds fastdds --domain 140 --files F [--prefix p/]
//     Sends every regular file in F, sorted by name, as segment "<prefix><name>"
//     and prints "stored <id> frames=<n>" for each. Exit 0 when all are stored,
//     1 on any other answer. --gap-ms N waits N ms after handing each file to
//     the sender before the next, so a whole run lasts at least (files-1)*N ms
//     however fast the link is (the kill test needs the run still going when
//     it kills a side). With --bench it prints one CSV line at the end:
//     "bench,<bytes>,<seconds>,<MB/s>,<chunks_sent>,<chunks_resent>,<publish_errors>".
#include <fcntl.h>
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <atomic>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <filesystem>
#include <future>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "hilumi/transport/participant.h"
#include "hilumi/transport/segment_transfer.h"

namespace hilumi::interop {
namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;

std::atomic<bool> g_stop{false};

std::string FileName(const std::string& id) {
  std::string n = id;
  for (char& c : n) c = c == '/' ? '_' : c;
  return n;
}

Result<std::unique_ptr<transport::Participant>> Join(const std::string& dds, uint32_t domain,
                                                     const std::string& name) {
  HILUMI_ASSIGN_OR_RETURN(transport::Vendor vendor, transport::ParseVendor(dds));
  transport::ParticipantOptions o;
  o.vendor = vendor;
  o.domain_id = domain;
  o.name = name;
  return transport::Participant::Create(o);
}

int Receive(const std::string& dds, uint32_t domain, const std::string& dir,
            const std::string& store) {
  std::signal(SIGTERM, [](int) { g_stop = true; });
  std::signal(SIGINT, [](int) { g_stop = true; });
  auto participant = Join(dds, domain, "segment-receiver");
  if (!participant.ok()) {
    std::fprintf(stderr, "receiver: %s\n", participant.status().ToString().c_str());
    return 1;
  }
  std::error_code ec;
  fs::create_directories(store, ec);
  transport::SegmentReceiver::Options o;
  o.dir = dir;
  auto receiver = transport::SegmentReceiver::Create(
      **participant, o,
      [store](const msg::SegmentManifest& m, const std::string& path) -> Result<uint32_t> {
        const fs::path to = fs::path(store) / FileName(m.segment_id());
        std::error_code e;
        // Every call is logged ("linked" the first time, "again" after), so
        // the test sees a handler called twice for one upload.
        const bool again = fs::exists(to, e);
        if (!again) {
          fs::create_hard_link(path, to, e);
          if (e) return InternalError("cannot link " + to.string() + ": " + e.message());
        }
        const std::string line = (again ? "again " : "linked ") + m.segment_id() + "\n";
        const int fd = ::open((store + "/handled.log").c_str(),
                              O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
        if (fd < 0 || ::write(fd, line.data(), line.size()) != static_cast<ssize_t>(line.size())) {
          if (fd >= 0) ::close(fd);
          return InternalError("cannot append to handled.log");
        }
        ::fdatasync(fd);
        ::close(fd);
        return static_cast<uint32_t>(m.byte_size() / 4096);
      });
  if (!receiver.ok()) {
    std::fprintf(stderr, "receiver: %s\n", receiver.status().ToString().c_str());
    return 1;
  }
  while (!g_stop) {
    const auto s = (*receiver)->stats();
    std::printf("stats chunks_stored=%llu segments_stored=%llu corrupt=%llu dropped=%llu\n",
                static_cast<unsigned long long>(s.chunks_stored),
                static_cast<unsigned long long>(s.segments_stored),
                static_cast<unsigned long long>(s.chunks_corrupt),
                static_cast<unsigned long long>(s.chunks_dropped));
    std::fflush(stdout);
    std::this_thread::sleep_for(20ms);
  }
  return 0;
}

int Send(const std::string& dds, uint32_t domain, const std::string& files,
         const std::string& prefix, bool bench, int timeout_s, int gap_ms,
         transport::SegmentSender::Options options) {
  auto participant = Join(dds, domain, "segment-sender");
  if (!participant.ok()) {
    std::fprintf(stderr, "sender: %s\n", participant.status().ToString().c_str());
    return 1;
  }
  auto sender = transport::SegmentSender::Create(**participant, options);
  if (!sender.ok()) {
    std::fprintf(stderr, "sender: %s\n", sender.status().ToString().c_str());
    return 1;
  }
  std::vector<fs::path> paths;
  uint64_t bytes = 0;
  for (const auto& e : fs::directory_iterator(files)) {
    if (!e.is_regular_file()) continue;
    paths.push_back(e.path());
    bytes += e.file_size();
  }
  std::sort(paths.begin(), paths.end());
  std::mutex mu;
  size_t done = 0;
  bool failed = false;
  std::promise<void> all;
  const auto start = std::chrono::steady_clock::now();
  for (const fs::path& path : paths) {
    if (gap_ms > 0 && &path != &paths.front()) {
      std::this_thread::sleep_for(std::chrono::milliseconds(gap_ms));
    }
    msg::SegmentManifest m;
    m.segment_id(prefix + path.filename().string());
    m.site("site-a");
    m.station("st-1");
    const std::string id = m.segment_id();
    Status s = (*sender)->Send(m, path.string(), [&, id](Result<msg::SegmentAck> r) {
      std::lock_guard<std::mutex> lock(mu);
      if (r.ok() && r->code() == msg::ACK_STORED) {
        std::printf("stored %s frames=%u\n", id.c_str(), r->frames_counted());
      } else {
        std::printf("FAILED %s: %s\n", id.c_str(),
                    r.ok() ? r->error().c_str() : r.status().ToString().c_str());
        failed = true;
      }
      std::fflush(stdout);
      if (++done == paths.size()) all.set_value();
    });
    if (!s.ok()) {
      std::fprintf(stderr, "sender: %s\n", s.ToString().c_str());
      return 1;
    }
  }
  if (paths.empty()) all.set_value();
  if (all.get_future().wait_for(std::chrono::seconds(timeout_s)) != std::future_status::ready) {
    std::printf("TIMEOUT after %d s: %s", timeout_s, (*sender)->DebugState().c_str());
    return 1;
  }
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  if (bench) {
    const auto st = (*sender)->stats();
    std::printf("bench,%llu,%.3f,%.1f,%llu,%llu,%llu\n", static_cast<unsigned long long>(bytes),
                seconds, static_cast<double>(bytes) / seconds / 1e6,
                static_cast<unsigned long long>(st.chunks_sent),
                static_cast<unsigned long long>(st.chunks_resent),
                static_cast<unsigned long long>(st.publish_errors));
  }
  return failed ? 1 : 0;
}

}  // namespace
}  // namespace hilumi::interop

int main(int argc, char** argv) {
  CLI::App app{"One side of the multi-process segment transfer test"};
  app.require_subcommand(1);
  std::string dds, dir, store, files, prefix = "kill/";
  uint32_t domain = 0;
  bool bench = false;
  int timeout_s = 120;
  int gap_ms = 0;
  hilumi::transport::SegmentSender::Options options;
  uint32_t chunk_kib = options.chunk_size / 1024;
  auto* receive = app.add_subcommand("receive", "run a receiver until SIGTERM");
  receive->add_option("--dds", dds, "fastdds or cyclonedds")->required();
  receive->add_option("--domain", domain, "DDS domain id")->required();
  receive->add_option("--dir", dir, "receiver state directory")->required();
  receive->add_option("--store", store, "where complete segments are linked")->required();
  auto* send = app.add_subcommand("send", "send every file of a directory, wait for the acks");
  send->add_option("--dds", dds, "fastdds or cyclonedds")->required();
  send->add_option("--domain", domain, "DDS domain id")->required();
  send->add_option("--files", files, "directory of files to send")->required();
  send->add_option("--prefix", prefix, "segment id prefix");
  send->add_option("--timeout", timeout_s, "seconds to wait for every ack");
  send->add_option("--gap-ms", gap_ms, "pause between handing files to the sender (default 0)")
      ->check(CLI::Range(0, 60000));
  send->add_flag("--bench", bench, "print a CSV line with the transfer rate");
  send->add_option("--chunk-kib", chunk_kib, "chunk size in KiB (default 64)");
  send->add_option("--window", options.window, "chunks in flight (default 32)");
  CLI11_PARSE(app, argc, argv);
  if (*receive) return hilumi::interop::Receive(dds, domain, dir, store);
  options.chunk_size = chunk_kib * 1024;
  return hilumi::interop::Send(dds, domain, files, prefix, bench, timeout_s, gap_ms, options);
}
