// Chunk distance rho and the empirical Energy Score of HIL-UMI's policy OOD
// trigger (SPEC.md, "Policy OOD trigger").
//
//   rho^2(A,B) = 1/T sum_k [ lp |p_k^A - p_k^B|^2 + lR dR(R_k^A,R_k^B)^2 + lg |g_k^A - g_k^B|^2 ]
//   ES(H)      = 1/N sum_n rho(A_n, H) - 1/(2N(N-1)) sum_{n != m} rho(A_n, A_m)
//
// The first ES term is reported as `fit_term`, the subtracted second term as
// `spread_term` (>= 0), so energy_score = fit_term - spread_term.
//
// Invariants: every function validates its inputs (weights finite and >= 0,
// not all zero; 2 <= N <= kMaxSamples; every chunk has the human chunk's
// length 1 <= T <= kMaxChunkLength) and returns INVALID_ARGUMENT naming the
// offending input otherwise. The bounds keep one call's cost bounded (N^2 T
// action distances). Actions are assumed valid (built by MakeAction(), whose
// position bound keeps every distance finite); a result that is still not
// finite is returned as an error, never as a number.
// Threading: pure functions; thread-safe.
#ifndef HILUMI_MATH_ENERGY_SCORE_H_
#define HILUMI_MATH_ENERGY_SCORE_H_

#include <cstddef>
#include <span>
#include <vector>

#include "hilumi/base/status.h"
#include "hilumi/math/action.h"

namespace hilumi::math {

// Weights (lambda_p, lambda_R, lambda_g) of the chunk distance.
struct ChunkWeights {
  double position = 0.5;   // lambda_p, per m^2
  double rotation = 0.25;  // lambda_R, per rad^2
  double gripper = 0.25;   // lambda_g, per gripper-unit^2
};

// At most this many policy samples N and actions per chunk T (the paper uses N = 10, T = 20).
inline constexpr size_t kMaxSamples = 256;
inline constexpr size_t kMaxChunkLength = 256;

// The policy OOD threshold tau_P shared across tasks in the paper.
inline constexpr double kDefaultTauP = 1.2;

// The largest weight accepted. With sound actions (positions within
// kMaxPositionMetres, T <= kMaxChunkLength) every weighted distance, and so
// the Energy Score, stays finite below it.
inline constexpr double kMaxWeight = 1e6;

// Checks that weights are finite, in [0, kMaxWeight] and not all zero.
Status ValidateWeights(const ChunkWeights& weights);

// rho^2(a, b). Chunks must have equal, non-zero length.
Result<double> ChunkDistanceSquared(const Chunk& a, const Chunk& b,
                                    const ChunkWeights& weights = {});

// rho(a, b) = sqrt(rho^2(a, b)).
Result<double> ChunkDistance(const Chunk& a, const Chunk& b, const ChunkWeights& weights = {});

struct EnergyScoreResult {
  double energy_score = 0.0;  // fit_term - spread_term
  double fit_term = 0.0;      // 1/N sum_n rho(A_n, H)
  double spread_term = 0.0;   // 1/(2N(N-1)) sum_{n != m} rho(A_n, A_m)
};

// Empirical Energy Score of the human chunk against 2 <= N <= kMaxSamples policy samples.
Result<EnergyScoreResult> EnergyScore(const std::vector<Chunk>& samples, const Chunk& human,
                                      const ChunkWeights& weights = {});

// The policy OOD trigger delta^P = 1[ES > tau_P] (strictly greater).
inline bool PolicyOodTriggered(double energy_score, double tau_p) { return energy_score > tau_p; }

// The q-quantile of `values` (0 <= q <= 1), interpolated linearly between order statistics:
// with the values sorted as v_0 <= ... <= v_{n-1}, h = q (n - 1), the result is
// v_floor(h) + (h - floor(h)) (v_floor(h)+1 - v_floor(h)) (numpy.quantile's default). Used to
// calibrate tau_P from the Energy Scores of held-out base frames. Values must be finite.
Result<double> Quantile(std::span<const double> values, double q);

}  // namespace hilumi::math

#endif  // HILUMI_MATH_ENERGY_SCORE_H_
