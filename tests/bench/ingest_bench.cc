// The station side of the coordinator's segment ingest benchmark (run_ingest_bench.sh).
//
//   hilumi_ingest_bench make --dir D --segments N --frames F
//       writes N episode files of F frames (two 224x224 JPEG views per frame) as station
//       a/st1 of site a would record them for round 1, advantage stream.
//   hilumi_ingest_bench send --dir D --dds V --domain K
//       leases F frames per file from the coordinator (before the clock starts), then uploads
//       every file at once with the transport's segment sender and times from the first
//       Send() to the last ACK_STORED. Prints one CSV line:
//       "ingest,<bytes>,<seconds>,<MB/s>,<segments stored>".
#include <CLI/CLI.hpp>
#include <algorithm>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <mutex>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "hilumi/dataset/hdf5_episode.h"
#include "hilumi/transport/participant.h"
#include "hilumi/transport/request_reply.h"
#include "hilumi/transport/segment_transfer.h"
#include "hilumi/transport/topics.h"

namespace {

using namespace std::chrono_literals;
namespace fs = std::filesystem;
namespace ds = hilumi::dataset;
namespace tp = hilumi::transport;
namespace msg = hilumi::msg;
using Clock = std::chrono::steady_clock;

// A camera frame with texture (gradient plus noise), so its JPEG is about as large as a
// real 224x224 view's (15-25 KB at quality 95).
std::vector<uint8_t> Frame(std::mt19937& rng, int t, int cam) {
  cv::Mat img(224, 224, CV_8UC3);
  std::uniform_int_distribution<int> noise(0, 40);
  for (int y = 0; y < img.rows; ++y) {
    for (int x = 0; x < img.cols; ++x) {
      img.at<cv::Vec3b>(y, x) = cv::Vec3b(static_cast<uint8_t>((x + t) % 200 + noise(rng)),
                                          static_cast<uint8_t>((y * 2 + cam * 60) % 200),
                                          static_cast<uint8_t>((x + y) % 150 + noise(rng)));
    }
  }
  std::vector<uint8_t> out;
  cv::imencode(".jpg", img, out, {cv::IMWRITE_JPEG_QUALITY, 95});
  return out;
}

int Make(const std::string& dir, int segments, int frames) {
  fs::create_directories(dir);
  std::mt19937 rng(7);
  for (int i = 0; i < segments; ++i) {
    ds::Episode e;
    e.meta.episode_id = "ib-" + std::to_string(i);
    e.meta.task = "stack";
    e.meta.site = "a";
    e.meta.station = "a/st1";
    e.meta.round = 1;
    e.meta.stream = ds::EpisodeStream::kAdvantage;
    e.meta.trigger.kind = "manual";
    for (int t = 0; t < frames; ++t) {
      const float x = 0.001f * static_cast<float>(t);
      e.qpos.push_back({x, 0.1f, 0.2f, 1, 0, 0, 0, 0.5f});
      e.action.push_back({x + 0.001f, 0.1f, 0.2f, 1, 0, 0, 0, 0.5f});
      e.timestamp.push_back(1.7e9 + t / 30.0);
      e.frame_id.push_back(t);
      e.wrist.push_back(Frame(rng, t, 0));
      e.third.push_back(Frame(rng, t, 1));
    }
    const std::string path = dir + "/" + ds::EpisodeFileName(e.meta.episode_id);
    if (auto s = ds::WriteEpisodeFile(path, e); !s.ok()) {
      std::fprintf(stderr, "make: %s\n", s.ToString().c_str());
      return 1;
    }
  }
  return 0;
}

int Send(const std::string& dir, const std::string& dds, int domain) {
  tp::ParticipantOptions po;
  po.vendor = dds == "fastdds" ? tp::Vendor::kFastDds : tp::Vendor::kCycloneDds;
  po.domain_id = domain;
  auto participant = tp::Participant::Create(po);
  if (!participant.ok()) {
    std::fprintf(stderr, "send: %s\n", participant.status().ToString().c_str());
    return 1;
  }
  auto leases = tp::Requester<msg::LeaseRequest, msg::LeaseGrant>::Create(
      **participant, {"lease/a/st1", tp::topics::kLeaseRequest, tp::topics::kLeaseGrant});
  tp::SegmentSender::Options so;
  so.max_transfers = 4096;
  auto sender = tp::SegmentSender::Create(**participant, so);
  if (!leases.ok() || !sender.ok()) {
    std::fprintf(stderr, "send: cannot create the endpoints\n");
    return 1;
  }
  std::vector<fs::path> files;
  for (const auto& f : fs::directory_iterator(dir)) files.push_back(f.path());
  std::sort(files.begin(), files.end());
  // Every file's lease first, outside the clock (the coordinator may still be starting).
  std::vector<msg::SegmentManifest> manifests;
  uint64_t bytes = 0;
  for (const fs::path& f : files) {
    auto header = ds::ReadEpisodeHeader(f.string());
    if (!header.ok()) {
      std::fprintf(stderr, "send: %s\n", header.status().ToString().c_str());
      return 1;
    }
    msg::LeaseRequest r;
    r.site("a");
    r.station("a/st1");
    r.stream(msg::STREAM_ADVANTAGE);
    r.round(1);
    r.frames(static_cast<uint32_t>(header->frames));
    hilumi::Result<msg::LeaseGrant> g = hilumi::UnavailableError("not asked");
    for (const auto end = Clock::now() + 30s; Clock::now() < end;) {
      g = (*leases)->Call(r, "coordinator", 2000ms);
      if (g.ok()) break;
    }
    if (!g.ok() || g->frames_granted() != header->frames) {
      std::fprintf(stderr, "send: lease for %s: %s\n", f.c_str(),
                   g.ok() ? ("granted " + std::to_string(g->frames_granted())).c_str()
                          : g.status().ToString().c_str());
      return 1;
    }
    msg::SegmentManifest m;
    m.segment_id("a/a/st1/" + header->meta.episode_id);
    m.lease_id(g->lease_id());
    m.site("a");
    m.station("a/st1");
    m.episode(header->meta.episode_id);
    m.round(1);
    m.stream(msg::STREAM_ADVANTAGE);
    m.task("stack");
    m.frame_count(static_cast<uint32_t>(header->frames));
    manifests.push_back(m);
    bytes += fs::file_size(f);
  }
  // Shared with the callbacks, which may outlive an early return.
  struct Answers {
    std::mutex mu;
    std::condition_variable cv;
    size_t done = 0, stored = 0;
  };
  auto answers = std::make_shared<Answers>();
  const auto start = Clock::now();
  for (size_t i = 0; i < files.size(); ++i) {
    auto s = (*sender)->Send(
        manifests[i], files[i].string(), [answers](hilumi::Result<msg::SegmentAck> a) {
          std::lock_guard<std::mutex> lock(answers->mu);
          ++answers->done;
          if (a.ok() && a->code() == msg::ACK_STORED) {
            ++answers->stored;
          } else {
            std::fprintf(stderr, "send: %s\n",
                         a.ok() ? "not stored" : a.status().ToString().c_str());
          }
          answers->cv.notify_all();
        });
    if (!s.ok()) {
      std::fprintf(stderr, "send: %s\n", s.ToString().c_str());
      return 1;
    }
  }
  std::unique_lock<std::mutex> lock(answers->mu);
  if (!answers->cv.wait_for(lock, 600s, [&] { return answers->done == files.size(); })) {
    std::fprintf(stderr, "send: %zu of %zu answered within 600 s\n", answers->done, files.size());
    return 1;
  }
  const size_t stored = answers->stored;
  const double seconds = std::chrono::duration<double>(Clock::now() - start).count();
  std::printf("ingest,%llu,%.3f,%.1f,%zu\n", static_cast<unsigned long long>(bytes), seconds,
              static_cast<double>(bytes) / seconds / 1e6, stored);
  return stored == files.size() ? 0 : 1;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"Station side of the coordinator ingest benchmark (run_ingest_bench.sh)"};
  app.require_subcommand(1);
  std::string dir, dds = "cyclonedds";
  int segments = 16, frames = 300, domain = 224;
  auto* make = app.add_subcommand("make", "write the episode files");
  make->add_option("--dir", dir)->required();
  make->add_option("--segments", segments)->capture_default_str();
  make->add_option("--frames", frames)->capture_default_str();
  auto* send = app.add_subcommand("send", "lease and upload every file in --dir, timed");
  send->add_option("--dir", dir)->required();
  send->add_option("--dds", dds)->check(CLI::IsMember({"fastdds", "cyclonedds"}));
  send->add_option("--domain", domain)->capture_default_str();
  CLI11_PARSE(app, argc, argv);
  if (make->parsed()) return Make(dir, segments, frames);
  return Send(dir, dds, domain);
}
