// Cost of the per-request math on a station: chunk distance and the Energy
// Score at the paper's N = 10, T = 20. One ES costs 55 chunk distances
// (10 sample-to-human + 45 pairs); compare BM_EnergyScore/10/20 with 55 x
// BM_ChunkDistance/20 from the same run to see the overhead.
#include <benchmark/benchmark.h>

#include <random>

#include "hilumi/math/energy_score.h"

namespace {

using hilumi::math::Action;
using hilumi::math::Chunk;

Chunk RandomChunk(std::mt19937_64& rng, int t) {
  std::normal_distribution<double> n(0.0, 1.0);
  Chunk c;
  for (int k = 0; k < t; ++k) {
    Action a;
    a.position = Eigen::Vector3d(0.1 * n(rng), 0.1 * n(rng), 0.1 * n(rng));
    a.orientation = Eigen::Quaterniond(n(rng), n(rng), n(rng), n(rng)).normalized();
    a.gripper = 0.04 + 0.01 * n(rng);
    c.push_back(a);
  }
  return c;
}

void BM_ChunkDistance(benchmark::State& state) {
  std::mt19937_64 rng(1);
  const int t = static_cast<int>(state.range(0));
  Chunk a = RandomChunk(rng, t), b = RandomChunk(rng, t);
  for (auto _ : state) benchmark::DoNotOptimize(hilumi::math::ChunkDistance(a, b));
}
BENCHMARK(BM_ChunkDistance)->Arg(20);

void BM_EnergyScore(benchmark::State& state) {
  std::mt19937_64 rng(2);
  const int n = static_cast<int>(state.range(0));
  const int t = static_cast<int>(state.range(1));
  Chunk human = RandomChunk(rng, t);
  std::vector<Chunk> samples;
  for (int i = 0; i < n; ++i) samples.push_back(RandomChunk(rng, t));
  for (auto _ : state) benchmark::DoNotOptimize(hilumi::math::EnergyScore(samples, human));
  state.counters["distances"] = n + n * (n - 1) / 2;
}
BENCHMARK(BM_EnergyScore)
    ->Args({10, 20})
    ->Args({2, 20})
    ->Args({32, 20})
    ->Unit(benchmark::kMicrosecond);

}  // namespace

BENCHMARK_MAIN();
