#include "hilumi/math/advantage.h"

#include <algorithm>
#include <cmath>
#include <functional>

namespace hilumi::math {
namespace {

// k = ceil(eta * n) with near-integers snapped, clamped to [1, n].
size_t TopCount(size_t n, double eta) {
  const double x = eta * static_cast<double>(n);
  const double nearest = std::round(x);
  const double k = std::abs(x - nearest) <= 1e-9 ? nearest : std::ceil(x);
  return std::clamp<size_t>(static_cast<size_t>(k), 1, n);
}

}  // namespace

Result<double> TopFractionCutoff(std::span<const double> scores, double eta) {
  if (!std::isfinite(eta) || eta <= 0.0 || eta > 1.0) {
    return InvalidArgumentError("eta is " + std::to_string(eta) + ", expected 0 < eta <= 1");
  }
  if (scores.empty()) {
    return InvalidArgumentError("scores: empty, expected at least one advantage prediction");
  }
  for (size_t i = 0; i < scores.size(); ++i) {
    if (!std::isfinite(scores[i])) {
      return InvalidArgumentError("scores[" + std::to_string(i) + "] is " +
                                  std::to_string(scores[i]) + ", expected a finite value");
    }
  }
  const size_t k = TopCount(scores.size(), eta);
  std::vector<double> sorted(scores.begin(), scores.end());
  std::nth_element(sorted.begin(), sorted.begin() + static_cast<std::ptrdiff_t>(k - 1),
                   sorted.end(), std::greater<double>());
  return sorted[k - 1];
}

Result<BaseLabels> LabelBaseEpisodes(std::span<const BaseEpisodeScores> episodes, size_t horizon_k,
                                     double eta, UnscoredFrames unscored) {
  if (horizon_k == 0) return InvalidArgumentError("horizon K is 0, expected K >= 1");
  std::vector<double> pooled;
  for (size_t i = 0; i < episodes.size(); ++i) {
    const BaseEpisodeScores& e = episodes[i];
    const size_t expected = e.length > horizon_k ? e.length - horizon_k : 0;
    if (e.scores.size() != expected) {
      return InvalidArgumentError("episodes[" + std::to_string(i) + "]: has " +
                                  std::to_string(e.scores.size()) +
                                  " scores for L = " + std::to_string(e.length) +
                                  ", expected L - K = " + std::to_string(expected));
    }
    if (expected == 0 && unscored == UnscoredFrames::kInheritLast) {
      return InvalidArgumentError("episodes[" + std::to_string(i) +
                                  "]: L = " + std::to_string(e.length) +
                                  " <= K = " + std::to_string(horizon_k) +
                                  ", no frame can be scored and there is no label to inherit");
    }
    pooled.insert(pooled.end(), e.scores.begin(), e.scores.end());
  }
  HILUMI_ASSIGN_OR_RETURN(const double kappa, TopFractionCutoff(pooled, eta));

  BaseLabels out;
  out.kappa = kappa;
  out.labels.reserve(episodes.size());
  for (const BaseEpisodeScores& e : episodes) {
    std::vector<AcbcLabel> labels(e.length, AcbcLabel::kDropped);
    for (size_t t = 0; t < e.scores.size(); ++t) {
      labels[t] = e.scores[t] >= kappa ? AcbcLabel::kPositive : AcbcLabel::kNegative;
    }
    if (unscored == UnscoredFrames::kInheritLast) {
      const AcbcLabel last = labels[e.scores.size() - 1];
      for (size_t t = e.scores.size(); t < e.length; ++t) labels[t] = last;
    }
    for (AcbcLabel b : labels) {
      if (b == AcbcLabel::kPositive) ++out.positives;
      if (b == AcbcLabel::kNegative) ++out.negatives;
      if (b == AcbcLabel::kDropped) ++out.dropped;
    }
    out.labels.push_back(std::move(labels));
  }
  return out;
}

std::string TagPrompt(const std::string& instruction, bool positive) {
  return instruction + " " + (positive ? kPositiveTag : kNegativeTag);
}

}  // namespace hilumi::math
