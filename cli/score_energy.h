// `hilumi score energy`: the Energy Score of one human chunk against N policy
// samples, from JSON, for tuning tau_P offline.
//
// Input:  {"human": [[px,py,pz,qw,qx,qy,qz,g], ... T],
//          "samples": [[[...8 numbers...], ... T], ... N]}
//         at most kMaxScoreInputBytes of strict JSON (no repeated keys, no
//         other fields); 2 <= N <= math::kMaxSamples, 1 <= T <= math::kMaxChunkLength;
//         every action obeys math::ActionDefect() (gripper in [0, 1], |p| <= 1000 m).
// Output: {"energy_score", "fit_term", "spread_term", "tau_p", "triggered",
//          "n_samples", "chunk_length", "weights": {...}}, all numbers finite.
#ifndef HILUMI_CLI_SCORE_ENERGY_H_
#define HILUMI_CLI_SCORE_ENERGY_H_

#include <nlohmann/json.hpp>
#include <string>
#include <string_view>

#include "hilumi/base/status.h"
#include "hilumi/math/energy_score.h"

namespace hilumi::cli {

// Parses "lp,lR,lg" (three comma-separated numbers).
Result<math::ChunkWeights> ParseWeights(const std::string& text);

// Validates the document and computes the result object.
Result<nlohmann::json> ScoreEnergy(const nlohmann::json& input, double tau_p,
                                   const math::ChunkWeights& weights);

// The largest --input accepted (N = T = 256 chunks of 8 long numbers fit comfortably).
inline constexpr size_t kMaxScoreInputBytes = size_t{16} << 20;

// Reads FILE ("-" = standard input), at most kMaxScoreInputBytes, and parses it strictly
// (base/json.h).
Result<nlohmann::json> ReadJsonFile(const std::string& path);

// ParseJson() + ScoreEnergy() on a document's text; `name` labels errors.
Result<nlohmann::json> ScoreEnergyText(std::string_view text, const std::string& name, double tau_p,
                                       const math::ChunkWeights& weights);

}  // namespace hilumi::cli

#endif  // HILUMI_CLI_SCORE_ENERGY_H_
