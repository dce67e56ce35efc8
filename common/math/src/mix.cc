#include "hilumi/math/mix.h"

#include <cmath>
#include <string>

namespace hilumi::math {

MixSampler::MixSampler(size_t new_size, size_t history_size, double alpha, uint64_t seed)
    : new_size_(new_size), history_size_(history_size), alpha_(alpha), engine_(seed) {}

Result<MixSampler> MixSampler::Create(size_t new_size, size_t history_size, double alpha,
                                      uint64_t seed) {
  if (!std::isfinite(alpha) || alpha < 0.0 || alpha > 1.0) {
    return InvalidArgumentError("mix: alpha is " + std::to_string(alpha) +
                                ", expected 0 <= alpha <= 1");
  }
  if (alpha > 0.0 && new_size == 0) {
    return InvalidArgumentError("mix: the new dataset is empty but alpha = " +
                                std::to_string(alpha) + " > 0 would draw from it");
  }
  if (alpha < 1.0 && history_size == 0) {
    return InvalidArgumentError("mix: the historical dataset is empty but 1 - alpha = " +
                                std::to_string(1.0 - alpha) + " > 0 would draw from it");
  }
  return MixSampler(new_size, history_size, alpha, seed);
}

MixSource MixSampler::DrawSource() {
  std::uniform_real_distribution<double> coin(0.0, 1.0);
  // coin() is in [0, 1), so alpha = 0 never picks new and alpha = 1 always does.
  return coin(engine_) < alpha_ ? MixSource::kNew : MixSource::kHistory;
}

MixDraw MixSampler::Draw() {
  MixDraw draw;
  draw.source = DrawSource();
  const size_t size = draw.source == MixSource::kNew ? new_size_ : history_size_;
  std::uniform_int_distribution<size_t> pick(0, size - 1);
  draw.index = pick(engine_);
  return draw;
}

}  // namespace hilumi::math
