// Progress targets for advantage-model training (SPEC.md, "Advantage model
// training").
//
//   base episode i, length L_i:        z_{i,t}   = t / (L_i - 1)
//   mean base length:                  Lbar_0    = mean_i L_i
//   round segment j, length L_{r,j}:   z_{r,j,t} = t / (L_{r,j} - 1) * L_{r,j} / Lbar_0
//   pair target (u != v, same episode): y        = z_v - z_u   (signed)
//
// Invariants: lengths must be >= 2 (a single frame has no progress scale),
// Lbar_0 must be finite and > 0; violations are INVALID_ARGUMENT.
// Threading: pure functions; thread-safe. ProgressPairSampler is not
// thread-safe (it owns a random engine); use one per thread.
#ifndef HILUMI_MATH_PROGRESS_H_
#define HILUMI_MATH_PROGRESS_H_

#include <cstddef>
#include <cstdint>
#include <random>
#include <span>
#include <vector>

#include "hilumi/base/status.h"

namespace hilumi::math {

// z_t = t / (L - 1) for t = 0..L-1 of a base episode.
Result<std::vector<double>> BaseProgressTargets(size_t length);

// Lbar_0 = mean of the base episode lengths (non-empty, each >= 2).
Result<double> MeanBaseLength(std::span<const size_t> base_lengths);

// z_t = t / (L - 1) * L / Lbar_0 for t = 0..L-1 of a round segment.
Result<std::vector<double>> SegmentProgressTargets(size_t length, double mean_base_length);

// A pair (u, v), u != v, drawn from one episode/segment, and its target.
struct ProgressPair {
  size_t episode = 0;  // index of the episode in the sampler's set
  size_t u = 0;
  size_t v = 0;
  double target = 0.0;  // z_v - z_u
};

// The pair sampler of advantage training (SPEC: "pairs u != v drawn uniformly
// from the same episode/segment"), over one set of episodes with known
// progress targets: u is uniform over all frames of the set, so an episode is
// drawn with probability proportional to its length (Mix's Unif(D) is uniform
// over samples), and v is uniform over the other frames of u's episode. With
// one episode this is uniform over its ordered pairs u != v.
class ProgressPairSampler {
 public:
  // progress[i]: the targets z_t of episode i; at least one episode, each with >= 2 frames.
  static Result<ProgressPairSampler> Create(std::vector<std::vector<double>> progress,
                                            uint64_t seed);

  ProgressPair Draw();

  size_t episodes() const { return progress_.size(); }
  size_t frames() const { return ends_.back(); }

 private:
  ProgressPairSampler(std::vector<std::vector<double>> progress, uint64_t seed);

  std::vector<std::vector<double>> progress_;
  std::vector<size_t> ends_;  // prefix sums of the episode lengths
  std::mt19937_64 engine_;
};

}  // namespace hilumi::math

#endif  // HILUMI_MATH_PROGRESS_H_
