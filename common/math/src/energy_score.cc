#include "hilumi/math/energy_score.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

namespace hilumi::math {
namespace {

// rho^2 without validation; callers have checked lengths and weights.
double DistanceSquaredUnchecked(const Chunk& a, const Chunk& b, const ChunkWeights& w) {
  double sum = 0.0;
  const size_t t = a.size();
  for (size_t k = 0; k < t; ++k) {
    const Action& x = a[k];
    const Action& y = b[k];
    const double dp = (x.position - y.position).squaredNorm();
    const double dr = GeodesicDistance(x.orientation, y.orientation);
    const double dg = x.gripper - y.gripper;
    sum += w.position * dp + w.rotation * dr * dr + w.gripper * dg * dg;
  }
  return sum / static_cast<double>(t);
}

}  // namespace

Status ValidateWeights(const ChunkWeights& w) {
  const double values[3] = {w.position, w.rotation, w.gripper};
  static constexpr const char* kNames[3] = {"lambda_p", "lambda_R", "lambda_g"};
  for (int i = 0; i < 3; ++i) {
    if (!std::isfinite(values[i]) || values[i] < 0.0 || values[i] > kMaxWeight) {
      char text[80];
      std::snprintf(text, sizeof text, " is %g, expected a value in [0, %g]", values[i],
                    kMaxWeight);
      return InvalidArgumentError(std::string("weights: ") + kNames[i] + text);
    }
  }
  if (values[0] == 0.0 && values[1] == 0.0 && values[2] == 0.0) {
    return InvalidArgumentError("weights: all of lambda_p, lambda_R, lambda_g are 0");
  }
  return Status::Ok();
}

Result<double> ChunkDistanceSquared(const Chunk& a, const Chunk& b, const ChunkWeights& weights) {
  HILUMI_RETURN_IF_ERROR(ValidateWeights(weights));
  if (a.empty() || b.empty()) {
    return InvalidArgumentError("chunk distance: a chunk is empty, expected T >= 1 actions");
  }
  if (a.size() != b.size()) {
    return InvalidArgumentError("chunk distance: chunk lengths differ (" +
                                std::to_string(a.size()) + " vs " + std::to_string(b.size()) +
                                "), expected equal T");
  }
  return DistanceSquaredUnchecked(a, b, weights);
}

Result<double> ChunkDistance(const Chunk& a, const Chunk& b, const ChunkWeights& weights) {
  HILUMI_ASSIGN_OR_RETURN(const double squared, ChunkDistanceSquared(a, b, weights));
  return std::sqrt(squared);
}

Result<EnergyScoreResult> EnergyScore(const std::vector<Chunk>& samples, const Chunk& human,
                                      const ChunkWeights& weights) {
  HILUMI_RETURN_IF_ERROR(ValidateWeights(weights));
  const size_t n = samples.size();
  if (n < 2) {
    return InvalidArgumentError("samples: got " + std::to_string(n) +
                                " policy samples, the Energy Score needs N >= 2");
  }
  if (n > kMaxSamples) {
    return InvalidArgumentError("samples: got " + std::to_string(n) + " policy samples, at most " +
                                std::to_string(kMaxSamples) + " are accepted");
  }
  if (human.empty()) {
    return InvalidArgumentError("human: chunk is empty, expected T >= 1 actions");
  }
  if (human.size() > kMaxChunkLength) {
    return InvalidArgumentError("human: chunk has " + std::to_string(human.size()) +
                                " actions, at most T = " + std::to_string(kMaxChunkLength) +
                                " are accepted");
  }
  for (size_t i = 0; i < n; ++i) {
    if (samples[i].size() != human.size()) {
      return InvalidArgumentError(
          "samples[" + std::to_string(i) + "]: has " + std::to_string(samples[i].size()) +
          " actions, expected T = " + std::to_string(human.size()) + " like the human chunk");
    }
  }

  double fit_sum = 0.0;
  for (const Chunk& sample : samples) {
    fit_sum += std::sqrt(DistanceSquaredUnchecked(sample, human, weights));
  }
  // sum over ordered pairs n != m is twice the sum over n < m.
  double pair_sum = 0.0;
  for (size_t i = 0; i < n; ++i) {
    for (size_t j = i + 1; j < n; ++j) {
      pair_sum += std::sqrt(DistanceSquaredUnchecked(samples[i], samples[j], weights));
    }
  }
  const double dn = static_cast<double>(n);
  EnergyScoreResult result;
  result.fit_term = fit_sum / dn;
  result.spread_term = (2.0 * pair_sum) / (2.0 * dn * (dn - 1.0));
  result.energy_score = result.fit_term - result.spread_term;
  if (!std::isfinite(result.energy_score)) {
    return InvalidArgumentError(
        "energy score is not finite (fit term " + std::to_string(result.fit_term) +
        ", spread term " + std::to_string(result.spread_term) +
        "): some action is not finite or out of range; build actions with MakeAction()");
  }
  return result;
}

Result<double> Quantile(std::span<const double> values, double q) {
  if (!(q >= 0.0 && q <= 1.0)) {
    return InvalidArgumentError("quantile " + std::to_string(q) + ": expected 0 <= q <= 1");
  }
  if (values.empty()) return InvalidArgumentError("quantile of no values");
  for (size_t i = 0; i < values.size(); ++i) {
    if (!std::isfinite(values[i])) {
      return InvalidArgumentError("values[" + std::to_string(i) + "] is not finite");
    }
  }
  std::vector<double> v(values.begin(), values.end());
  std::sort(v.begin(), v.end());
  const double h = q * static_cast<double>(v.size() - 1);
  const size_t lo = static_cast<size_t>(std::floor(h));
  if (lo + 1 >= v.size()) return v.back();
  return v[lo] + (h - static_cast<double>(lo)) * (v[lo + 1] - v[lo]);
}

}  // namespace hilumi::math
