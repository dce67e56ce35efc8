#include "hilumi/math/progress.h"

#include <algorithm>
#include <cmath>
#include <string>

namespace hilumi::math {
namespace {

Status CheckLength(size_t length, const char* what) {
  if (length < 2) {
    return InvalidArgumentError(std::string(what) + " length is " + std::to_string(length) +
                                ", expected at least 2 frames to define progress");
  }
  return Status::Ok();
}

}  // namespace

Result<std::vector<double>> BaseProgressTargets(size_t length) {
  HILUMI_RETURN_IF_ERROR(CheckLength(length, "base episode"));
  std::vector<double> z(length);
  const double denom = static_cast<double>(length - 1);
  for (size_t t = 0; t < length; ++t) z[t] = static_cast<double>(t) / denom;
  return z;
}

Result<double> MeanBaseLength(std::span<const size_t> base_lengths) {
  if (base_lengths.empty()) {
    return InvalidArgumentError("base lengths: no base episodes, expected at least one");
  }
  double sum = 0.0;
  for (size_t i = 0; i < base_lengths.size(); ++i) {
    HILUMI_RETURN_IF_ERROR(CheckLength(base_lengths[i], "base episode")
                               .WithContext("base lengths[" + std::to_string(i) + "]"));
    sum += static_cast<double>(base_lengths[i]);
  }
  return sum / static_cast<double>(base_lengths.size());
}

Result<std::vector<double>> SegmentProgressTargets(size_t length, double mean_base_length) {
  HILUMI_RETURN_IF_ERROR(CheckLength(length, "segment"));
  if (!std::isfinite(mean_base_length) || mean_base_length <= 0.0) {
    return InvalidArgumentError("mean base length is " + std::to_string(mean_base_length) +
                                ", expected a finite value > 0");
  }
  std::vector<double> z(length);
  const double l = static_cast<double>(length);
  const double scale = l / mean_base_length;
  for (size_t t = 0; t < length; ++t) z[t] = static_cast<double>(t) / (l - 1.0) * scale;
  return z;
}

ProgressPairSampler::ProgressPairSampler(std::vector<std::vector<double>> progress, uint64_t seed)
    : progress_(std::move(progress)), engine_(seed) {
  size_t sum = 0;
  for (const auto& z : progress_) ends_.push_back(sum += z.size());
}

Result<ProgressPairSampler> ProgressPairSampler::Create(std::vector<std::vector<double>> progress,
                                                        uint64_t seed) {
  if (progress.empty()) {
    return InvalidArgumentError("progress pair sampler: no episodes, expected at least one");
  }
  for (size_t i = 0; i < progress.size(); ++i) {
    if (progress[i].size() < 2) {
      return InvalidArgumentError("progress pair sampler: episode " + std::to_string(i) + " has " +
                                  std::to_string(progress[i].size()) +
                                  " frames, expected at least 2 to draw u != v");
    }
  }
  return ProgressPairSampler(std::move(progress), seed);
}

ProgressPair ProgressPairSampler::Draw() {
  // u uniform over every frame of the set, then v uniform over the other L - 1 frames of its
  // episode: within an episode that is uniform over the ordered pairs u != v.
  std::uniform_int_distribution<size_t> frame(0, ends_.back() - 1);
  const size_t global = frame(engine_);
  ProgressPair pair;
  pair.episode =
      static_cast<size_t>(std::upper_bound(ends_.begin(), ends_.end(), global) - ends_.begin());
  const std::vector<double>& z = progress_[pair.episode];
  pair.u = global - (pair.episode == 0 ? 0 : ends_[pair.episode - 1]);
  std::uniform_int_distribution<size_t> other(0, z.size() - 2);
  const size_t v = other(engine_);
  pair.v = v >= pair.u ? v + 1 : v;
  pair.target = z[pair.v] - z[pair.u];
  return pair;
}

}  // namespace hilumi::math
