// Cost of producing one station frame in the simulator: render both 224x224
// views and JPEG-encode them (what a simulated camera source does at 30 Hz),
// plus the feature extraction the reference models run on such a frame.
//
// Machines here are shared and noisy, so compare within one run:
// BM_JpegEncodeOnly (encoding two prerendered views) is the baseline, and
// BM_RenderAndEncodeFrame / BM_JpegEncodeOnly is the figure to track.
#include <benchmark/benchmark.h>

#include "hilumi/models/features.h"
#include "hilumi/sim/renderer.h"
#include "hilumi/sim/world.h"

namespace {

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

}  // namespace

BENCHMARK_MAIN();
