// `hilumi score energy`: the Energy Score of one human chunk against N policy
// samples, from JSON, for tuning tau_P offline.
//
// Input:  {"human": [[px,py,pz,qw,qx,qy,qz,g], ... T],
//          "samples": [[[...8 numbers...], ... T], ... N]}
// Output: {"energy_score", "fit_term", "spread_term", "tau_p", "triggered",
//          "n_samples", "chunk_length", "weights": {...}}
#ifndef HILUMI_CLI_SCORE_ENERGY_H_
#define HILUMI_CLI_SCORE_ENERGY_H_

#include <nlohmann/json.hpp>
#include <string>

#include "hilumi/base/status.h"
#include "hilumi/math/energy_score.h"

namespace hilumi::cli {

// Parses "lp,lR,lg" (three comma-separated numbers).
Result<math::ChunkWeights> ParseWeights(const std::string& text);

// Validates the document and computes the result object.
Result<nlohmann::json> ScoreEnergy(const nlohmann::json& input, double tau_p,
                                   const math::ChunkWeights& weights);

// Reads FILE ("-" = standard input) and parses it as JSON.
Result<nlohmann::json> ReadJsonFile(const std::string& path);

}  // namespace hilumi::cli

#endif  // HILUMI_CLI_SCORE_ENERGY_H_
