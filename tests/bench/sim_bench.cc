// Cost of producing one station frame in the simulator: render both 224x224
// views and JPEG-encode them (what a simulated camera source does at 30 Hz),
// plus the feature extraction the reference models run on such a frame, and the
// reference policy's Sample() with and without its local correction.
//
// Machines here are shared and noisy, so compare within one run:
// BM_JpegEncodeOnly (encoding two prerendered views) is the baseline, and
// BM_RenderAndEncodeFrame / BM_JpegEncodeOnly is the figure to track.
#include <benchmark/benchmark.h>

#include <cstdio>
#include <cstdlib>

#include "hilumi/models/features.h"
#include "hilumi/models/reference_policy.h"
#include "hilumi/models/training_data.h"
#include "hilumi/sim/episodes.h"
#include "hilumi/sim/renderer.h"
#include "hilumi/sim/world.h"

namespace {

using hilumi::Result;
using hilumi::sim::Renderer;
using hilumi::sim::World;

World MidTaskWorld() {
  World w;
  w.Reset(3, hilumi::sim::Situations{.distractor = true});
  return w;
}

void BM_RenderAndEncodeFrame(benchmark::State& state) {
  const World w = MidTaskWorld();
  const Renderer r;
  size_t bytes = 0;
  for (auto _ : state) {
    auto wrist = hilumi::sim::EncodeJpeg(r.RenderWrist(w.state()));
    auto third = hilumi::sim::EncodeJpeg(r.RenderThird(w.state()));
    bytes = wrist.size() + third.size();
    benchmark::DoNotOptimize(bytes);
  }
  state.counters["jpeg_bytes"] = static_cast<double>(bytes);
  state.counters["frames_per_s"] =
      benchmark::Counter(static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_RenderAndEncodeFrame)->Unit(benchmark::kMicrosecond);

void BM_RenderOnly(benchmark::State& state) {
  const World w = MidTaskWorld();
  const Renderer r;
  // One view alive at a time, as in the encode loop (two live 150 KB images
  // would go through mmap on every iteration and measure page faults instead).
  for (auto _ : state) {
    benchmark::DoNotOptimize(r.RenderWrist(w.state()).at<uint8_t>(0));
    benchmark::DoNotOptimize(r.RenderThird(w.state()).at<uint8_t>(0));
  }
}
BENCHMARK(BM_RenderOnly)->Unit(benchmark::kMicrosecond);

void BM_JpegEncodeOnly(benchmark::State& state) {
  const World w = MidTaskWorld();
  const Renderer r;
  const cv::Mat wrist = r.RenderWrist(w.state());
  const cv::Mat third = r.RenderThird(w.state());
  for (auto _ : state) {
    auto a = hilumi::sim::EncodeJpeg(wrist);
    auto b = hilumi::sim::EncodeJpeg(third);
    benchmark::DoNotOptimize(a.data());
    benchmark::DoNotOptimize(b.data());
  }
}
BENCHMARK(BM_JpegEncodeOnly)->Unit(benchmark::kMicrosecond);

void BM_ObservationFeatures(benchmark::State& state) {
  const World w = MidTaskWorld();
  const Renderer r;
  const auto wrist = hilumi::sim::EncodeJpeg(r.RenderWrist(w.state()));
  const auto third = hilumi::sim::EncodeJpeg(r.RenderThird(w.state()));
  for (auto _ : state) {
    auto f = hilumi::models::ObservationFeatures(wrist, third, {0, 0, 0.1f, 1, 0, 0, 0, 1});
    benchmark::DoNotOptimize(f);
  }
}
BENCHMARK(BM_ObservationFeatures)->Unit(benchmark::kMicrosecond);

// Policy inference, N = 10 chunks from an index of 30 base demonstrations (about 3,700
// samples, D_0's size in the demo): Arg = L, the local correction's neighbours; L = 0 (the
// chunks as recorded) is the baseline, and BM_PolicySample/128 / BM_PolicySample/0 is the
// figure to track.
// Demonstration `i` of seed `seed`, recorded and with its features computed.
Result<hilumi::models::EpisodeData> DemoData(uint64_t seed, size_t i) {
  auto e = hilumi::sim::RecordDemonstration(
      hilumi::sim::EpisodeSeed(seed, i, hilumi::sim::SeedSalt::kDemos), {},
      "d" + std::to_string(i));
  if (!e.ok()) return e.status();
  return hilumi::models::ComputeEpisodeData(*e, "mem");
}

const std::vector<hilumi::models::EpisodeData>& ThirtyDemos() {
  static const auto* demos = [] {
    auto* out = new std::vector<hilumi::models::EpisodeData>();
    for (size_t i = 0; i < 30; ++i) {
      auto data = DemoData(5, i);
      if (!data.ok()) {
        std::fprintf(stderr, "demonstration %zu: %s\n", i, data.status().ToString().c_str());
        std::abort();
      }
      out->push_back(std::move(*data));
    }
    return out;
  }();
  return *demos;
}

void BM_PolicySample(benchmark::State& state) {
  std::vector<const hilumi::models::EpisodeData*> train;
  for (const auto& e : ThirtyDemos()) train.push_back(&e);
  hilumi::models::PolicyTrainOptions o;
  o.plain_bc = true;
  o.local_neighbours = static_cast<size_t>(state.range(0));
  auto policy = hilumi::models::ReferencePolicy::Train(train, {}, nullptr, o, nullptr);
  if (!policy.ok()) {
    state.SkipWithError(policy.status().ToString().c_str());
    return;
  }
  // A query off the index: a held-out demonstration's frame 40.
  auto data = DemoData(6, 0);
  if (!data.ok()) {
    state.SkipWithError(data.status().ToString().c_str());
    return;
  }
  const hilumi::models::EpisodeData& q = *data;
  const Eigen::VectorXd f = q.features.row(40).transpose();
  uint64_t seed = 0;
  for (auto _ : state) {
    auto chunks = policy->Sample(f, q.qpos[40], q.meta.task, 10, ++seed);
    benchmark::DoNotOptimize(chunks);
  }
  state.counters["index"] = static_cast<double>(policy->index_size());
}
BENCHMARK(BM_PolicySample)->Arg(0)->Arg(128)->Arg(256)->Unit(benchmark::kMicrosecond);

}  // namespace

BENCHMARK_MAIN();
