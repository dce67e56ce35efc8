// Advantage thresholds, ACBC labels and prompt tags (SPEC.md, "Advantage
// trigger" and "Policy update (ACBC)").
//
// Top-eta cutoff convention (used for kappa_0 and kappa_r):
//   n scores s_1..s_n (n >= 1), eta in (0, 1].
//   k = ceil(eta * n), where eta * n within 1e-9 of an integer counts as that
//       integer (so eta = 0.3, n = 10 gives k = 3, not 4 from rounding);
//       k >= 1 always.
//   kappa = the k-th largest score (order statistic, no interpolation).
//   Labels b = 1[s >= kappa]: every score tied with kappa is positive, so the
//   positive fraction is exactly k/n without ties and larger only by ties.
//
// Advantage trigger: tau_A = kappa_0 / 2, delta^A = 1[A_t < tau_A] (strict).
//
// Base samples without a score (t + K >= L, the last K frames of an episode):
// they are the end of a successful expert demonstration; dropping them would
// teach the policy nothing about finishing, and a negative label would teach
// it that finishing is bad. By default (kInheritLast) they take the label of
// the last scored frame of the same episode (t = L - K - 1). kDrop leaves
// them out of the policy dataset instead. An episode with L <= K has no
// scored frame at all and is an error under kInheritLast.
//
// Threading: pure functions; thread-safe.
#ifndef HILUMI_MATH_ADVANTAGE_H_
#define HILUMI_MATH_ADVANTAGE_H_

#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "hilumi/base/status.h"

namespace hilumi::math {

inline constexpr double kDefaultEta = 0.3;      // top fraction labelled positive
inline constexpr size_t kDefaultHorizonK = 50;  // frames between o_u and o_v online
inline constexpr double kDefaultAlpha = 0.5;    // Mix weight of the new data

// kappa: the top-eta cutoff of `scores` (convention above). Scores must be finite.
Result<double> TopFractionCutoff(std::span<const double> scores, double eta = kDefaultEta);

// tau_A = kappa_0 / 2.
inline double AdvantageThreshold(double kappa0) { return kappa0 / 2.0; }

// The advantage trigger delta^A = 1[A < tau_A] (strictly less).
inline bool AdvantageTriggered(double advantage, double tau_a) { return advantage < tau_a; }

enum class UnscoredFrames {
  kInheritLast,  // frames with t + K >= L take the label of frame L - K - 1
  kDrop,         // frames with t + K >= L get no label and leave the dataset
};

// Label of one base frame for ACBC.
enum class AcbcLabel : uint8_t { kNegative = 0, kPositive = 1, kDropped = 2 };

// One base episode's advantage scores A_t = f(o_t, o_{t+K}, c), t = 0..L-K-1.
struct BaseEpisodeScores {
  size_t length = 0;           // L, frames in the episode
  std::vector<double> scores;  // size max(0, L - K)
};

struct BaseLabels {
  double kappa = 0.0;                          // the top-eta cutoff of all scores
  std::vector<std::vector<AcbcLabel>> labels;  // per episode, per frame (size L)
  size_t positives = 0;
  size_t negatives = 0;
  size_t dropped = 0;
};

// ACBC labels for the base data D_0: b = 1[A >= kappa] over all scored frames
// of all episodes pooled, unscored frames handled by `unscored`.
Result<BaseLabels> LabelBaseEpisodes(std::span<const BaseEpisodeScores> episodes, size_t horizon_k,
                                     double eta = kDefaultEta,
                                     UnscoredFrames unscored = UnscoredFrames::kInheritLast);

// Tags appended to the instruction c to form c^b.
inline constexpr const char* kPositiveTag = "Advantage: positive";
inline constexpr const char* kNegativeTag = "Advantage: negative";

// c^b: the instruction followed by one space and the tag. Inference always
// uses positive = true.
std::string TagPrompt(const std::string& instruction, bool positive);

}  // namespace hilumi::math

#endif  // HILUMI_MATH_ADVANTAGE_H_
