// The Mix operator of SPEC.md:
//   Mix(new, hist) = alpha * Unif(new) + (1 - alpha) * Unif(hist)
// A draw first picks the new set with probability alpha (else the history),
// then a sample uniformly inside the chosen set. Datasets are referred to by
// size; the caller maps indices to samples.
//
// Invariants: alpha in [0, 1]; a set that can be chosen (alpha > 0 for new,
// alpha < 1 for history) must be non-empty. Violations are INVALID_ARGUMENT
// at Create(), so Draw() cannot fail.
// Threading: not thread-safe (owns a random engine); one sampler per thread.
#ifndef HILUMI_MATH_MIX_H_
#define HILUMI_MATH_MIX_H_

#include <cstddef>
#include <cstdint>
#include <random>

#include "hilumi/base/status.h"

namespace hilumi::math {

enum class MixSource : uint8_t { kNew = 0, kHistory = 1 };

struct MixDraw {
  MixSource source = MixSource::kNew;
  size_t index = 0;  // index inside the chosen set
};

class MixSampler {
 public:
  static Result<MixSampler> Create(size_t new_size, size_t history_size, double alpha,
                                   uint64_t seed);

  // A source and an index inside it.
  MixDraw Draw();
  // Only the source (for callers that draw inside the set themselves, e.g. ProgressPairSampler).
  MixSource DrawSource();

  double alpha() const { return alpha_; }

 private:
  MixSampler(size_t new_size, size_t history_size, double alpha, uint64_t seed);

  size_t new_size_;
  size_t history_size_;
  double alpha_;
  std::mt19937_64 engine_;
};

}  // namespace hilumi::math

#endif  // HILUMI_MATH_MIX_H_
