// Per-frame CPU cost of an operator station, rendering excluded (docs/performance.md,
// "Station per-frame cost"). The parts a station does for every 30 Hz frame, each measured
// on the same two JPEG images a simulated camera gives:
//   - BM_ObservationPublish: build msg::Observation and publish it on hilumi/observation
//     with one matched reader in the process (serialisation and the send included);
//   - BM_SpoolAppend/<policy>: one frame record into the spool (CRC-32C, write, fsync policy);
//   - BM_SpoolSealPerFrame: sealing a 60-frame segment to HDF5 (read back, write, SHA-256),
//     divided by 60;
//   - BM_PolicyDetectorPerFrame: the human-chunk bookkeeping every frame and one Energy Score
//     (N = 10, T = 20) every policy_stride = 10 frames, per frame.
// Baseline in the same run: BM_RenderAndEncodeBaseline, what the simulator spends to make
// the frame (not station cost); report the station parts as a ratio to it.
#include <benchmark/benchmark.h>
#include <unistd.h>

#include <atomic>
#include <filesystem>

#include "hilumi/inference.h"
#include "hilumi/inference/observation.h"
#include "hilumi/sim/renderer.h"
#include "hilumi/sim/world.h"
#include "hilumi/stations/detectors.h"
#include "hilumi/stations/spool.h"
#include "hilumi/transport/participant.h"
#include "hilumi/transport/topics.h"

namespace {

using namespace hilumi;
namespace fs = std::filesystem;

struct Frame {
  std::vector<uint8_t> wrist, third;
  dataset::PoseVector pose;
};

const Frame& TestFrame() {
  static const Frame f = [] {
    sim::World w;
    w.Reset(3, sim::Situations{.distractor = true});
    sim::Renderer r;
    Frame out;
    out.wrist = sim::EncodeJpeg(r.RenderWrist(w.state()));
    out.third = sim::EncodeJpeg(r.RenderThird(w.state()));
    out.pose = w.Pose();
    return out;
  }();
  return f;
}

void BM_RenderAndEncodeBaseline(benchmark::State& state) {
  sim::World w;
  w.Reset(3, sim::Situations{.distractor = true});
  const sim::Renderer r;
  for (auto _ : state) {
    auto wrist = sim::EncodeJpeg(r.RenderWrist(w.state()));
    auto third = sim::EncodeJpeg(r.RenderThird(w.state()));
    benchmark::DoNotOptimize(wrist.data());
    benchmark::DoNotOptimize(third.data());
  }
}
BENCHMARK(BM_RenderAndEncodeBaseline)->Unit(benchmark::kMicrosecond);

void BM_ObservationPublish(benchmark::State& state) {
  transport::ParticipantOptions o;
  o.domain_id = 226;
  o.name = "station-bench";
  auto p = transport::Participant::Create(o);
  if (!p.ok()) {
    state.SkipWithError(p.status().ToString().c_str());
    return;
  }
  auto pub = (*p)->CreatePublisher<msg::Observation>(transport::topics::kObservation);
  std::atomic<uint64_t> got{0};
  auto sub = (*p)->CreateSubscriber<msg::Observation>(
      transport::topics::kObservation,
      {.on_sample = [&got](const msg::Observation&, const transport::SampleInfo&) { ++got; }});
  if (!pub.ok() || !sub.ok()) {
    state.SkipWithError("cannot create the observation endpoints");
    return;
  }
  while ((*pub)->MatchedReaders() == 0) usleep(1000);
  const Frame& f = TestFrame();
  uint64_t t = 0;
  for (auto _ : state) {
    msg::Observation obs;
    obs.id().site("a");
    obs.id().station("st1");
    obs.id().episode("bench");
    obs.id().frame(t++);
    obs.task("stack");
    for (auto [img, bytes, name] : {std::tuple{&obs.wrist(), &f.wrist, "wrist"},
                                    std::tuple{&obs.third(), &f.third, "third"}}) {
      img->camera(name);
      img->encoding("jpeg");
      img->width(224);
      img->height(224);
      img->data(*bytes);
    }
    obs.state(inference::PoseToMsg(f.pose));
    benchmark::DoNotOptimize((*pub)->Publish(obs).ok());
  }
  state.counters["received"] = static_cast<double>(got.load());
}
BENCHMARK(BM_ObservationPublish)->Unit(benchmark::kMicrosecond)->UseRealTime();

stations::SegmentHeader Header(uint64_t n) {
  stations::SegmentHeader h;
  h.episode_id = "a-st1-bench-" + std::to_string(n);
  h.segment_id = "a/st1/bench/" + std::to_string(n);
  h.site = "a";
  h.station = "a/st1";
  h.task = "stack";
  h.trigger.kind = "policy_ood";
  return h;
}

stations::SpoolFrame SpoolFrameOf(const Frame& f, int64_t t) {
  stations::SpoolFrame s;
  s.frame_id = t;
  s.timestamp = 1.8e9 + static_cast<double>(t) / 30.0;
  s.qpos = f.pose;
  s.action = f.pose;
  s.wrist = f.wrist;
  s.third = f.third;
  return s;
}

void BM_SpoolAppend(benchmark::State& state) {
  const auto policy = static_cast<stations::FsyncPolicy>(state.range(0));
  const std::string dir = "/tmp/hilumi-station-bench-" + std::to_string(::getpid());
  fs::remove_all(dir);
  stations::SpoolOptions o;
  o.dir = dir;
  o.fsync = policy;
  auto spool = stations::Spool::Open(o);
  if (!spool.ok()) {
    state.SkipWithError(spool.status().ToString().c_str());
    return;
  }
  uint64_t n = 0;
  auto w = (*spool)->Begin(Header(n++));
  const Frame& f = TestFrame();
  int64_t t = 0;
  for (auto _ : state) {
    if ((*w)->frames() >= 300) {  // a segment at most max_segment_frames long
      state.PauseTiming();
      w = (*spool)->Begin(Header(n++));
      state.ResumeTiming();
    }
    benchmark::DoNotOptimize((*w)->Append(SpoolFrameOf(f, t++)).ok());
  }
  state.SetLabel(stations::FsyncPolicyName(policy));
  fs::remove_all(dir);
}
BENCHMARK(BM_SpoolAppend)
    ->Arg(static_cast<int>(stations::FsyncPolicy::kNever))
    ->Arg(static_cast<int>(stations::FsyncPolicy::kInterval))
    ->Arg(static_cast<int>(stations::FsyncPolicy::kEveryFrame))
    ->Unit(benchmark::kMicrosecond)
    ->UseRealTime();

void BM_SpoolSealPerFrame(benchmark::State& state) {
  const std::string dir = "/tmp/hilumi-station-bench-seal-" + std::to_string(::getpid());
  fs::remove_all(dir);
  stations::SpoolOptions o;
  o.dir = dir;
  auto spool = stations::Spool::Open(o);
  const Frame& f = TestFrame();
  uint64_t n = 0;
  constexpr int kFrames = 60;
  for (auto _ : state) {
    state.PauseTiming();
    auto w = (*spool)->Begin(Header(n++));
    for (int t = 0; t < kFrames; ++t) (void)(*w)->Append(SpoolFrameOf(f, t));
    state.ResumeTiming();
    benchmark::DoNotOptimize((*w)->Seal(false).ok());
  }
  state.SetItemsProcessed(state.iterations() * kFrames);  // items/s = frames sealed per second
  fs::remove_all(dir);
}
BENCHMARK(BM_SpoolSealPerFrame)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_PolicyDetectorPerFrame(benchmark::State& state) {
  stations::PolicyDetector::Options o;  // stride 10, T 20, N 10
  stations::PolicyDetector d(o);
  std::vector<math::Chunk> samples(o.samples, math::Chunk(o.chunk_length));
  for (size_t n = 0; n < samples.size(); ++n) {
    for (size_t k = 0; k < o.chunk_length; ++k) {
      samples[n][k].position = Eigen::Vector3d(0.01 * n, 0.001 * k, 0.1);
      samples[n][k].gripper = 0.5;
    }
  }
  uint64_t t = 0, verdicts = 0;
  for (auto _ : state) {
    if (d.Open(t)) d.OnSamples(t, samples);  // the reply, as soon as it is asked
    math::Action pose;
    pose.position = Eigen::Vector3d(0.001 * static_cast<double>(t % 100), 0.0, 0.1);
    pose.gripper = 0.5;
    d.OnPose(t, pose);
    verdicts += d.TakeVerdicts().size();
    ++t;
  }
  state.counters["verdicts_per_frame"] = static_cast<double>(verdicts) / static_cast<double>(t);
}
BENCHMARK(BM_PolicyDetectorPerFrame)->Unit(benchmark::kMicrosecond);

}  // namespace

BENCHMARK_MAIN();
