#include "score_energy.h"

#include <cmath>
#include <sstream>

#include "hilumi/base/file_util.h"
#include "hilumi/base/json.h"

namespace hilumi::cli {
namespace {

using nlohmann::json;

std::string TypeName(const json& j) { return j.type_name(); }

Result<math::Chunk> ParseChunk(const json& j, const std::string& where) {
  if (!j.is_array()) {
    return InvalidArgumentError(where + ": is " + TypeName(j) + ", expected an array of T actions");
  }
  if (j.empty()) return InvalidArgumentError(where + ": is empty, expected T >= 1 actions");
  math::Chunk chunk;
  chunk.reserve(j.size());
  for (size_t k = 0; k < j.size(); ++k) {
    const std::string at = where + "[" + std::to_string(k) + "]";
    const json& a = j[k];
    if (!a.is_array() || a.size() != 8) {
      return InvalidArgumentError(
          at +
          ": expected an array of 8 numbers "
          "[px,py,pz,qw,qx,qy,qz,g], got " +
          (a.is_array() ? std::to_string(a.size()) + " elements" : TypeName(a)));
    }
    double flat[8];
    for (size_t i = 0; i < 8; ++i) {
      if (!a[i].is_number()) {
        return InvalidArgumentError(at + "[" + std::to_string(i) + "]: is " + TypeName(a[i]) +
                                    ", expected a number");
      }
      flat[i] = a[i].get<double>();
    }
    HILUMI_ASSIGN_OR_RETURN(math::Action action, math::MakeAction(flat, at));
    chunk.push_back(action);
  }
  return chunk;
}

}  // namespace

Result<math::ChunkWeights> ParseWeights(const std::string& text) {
  std::vector<std::string> parts;
  std::stringstream in(text);
  std::string part;
  while (std::getline(in, part, ',')) parts.push_back(part);
  if (parts.size() != 3) {
    return InvalidArgumentError("--weights: '" + text +
                                "' must be three comma-separated numbers lp,lR,lg");
  }
  double values[3];
  for (size_t i = 0; i < 3; ++i) {
    try {
      size_t used = 0;
      values[i] = std::stod(parts[i], &used);
      if (used != parts[i].size()) throw std::invalid_argument(parts[i]);
    } catch (const std::exception&) {
      return InvalidArgumentError("--weights: '" + parts[i] + "' is not a number");
    }
  }
  math::ChunkWeights w{values[0], values[1], values[2]};
  HILUMI_RETURN_IF_ERROR(math::ValidateWeights(w).WithContext("--weights"));
  return w;
}

Result<json> ScoreEnergy(const json& input, double tau_p, const math::ChunkWeights& weights) {
  if (!std::isfinite(tau_p)) return InvalidArgumentError("--tau-p: expected a finite number");
  if (!input.is_object()) {
    return InvalidArgumentError("input: is " + TypeName(input) +
                                ", expected an object with \"human\" and \"samples\"");
  }
  for (const auto& [key, value] : input.items()) {
    if (key != "human" && key != "samples") {
      return InvalidArgumentError("input: unknown field \"" + key +
                                  "\", expected only \"human\" and \"samples\"");
    }
  }
  if (!input.contains("human")) return InvalidArgumentError("input: missing field \"human\"");
  if (!input.contains("samples")) return InvalidArgumentError("input: missing field \"samples\"");
  const json& h = input["human"];
  if (h.is_array() && h.size() > math::kMaxChunkLength) {
    return InvalidArgumentError("human: has " + std::to_string(h.size()) +
                                " actions, at most T = " + std::to_string(math::kMaxChunkLength) +
                                " are accepted");
  }
  HILUMI_ASSIGN_OR_RETURN(math::Chunk human, ParseChunk(h, "human"));
  const json& s = input["samples"];
  if (!s.is_array()) {
    return InvalidArgumentError("samples: is " + TypeName(s) + ", expected an array of N chunks");
  }
  if (s.size() > math::kMaxSamples) {
    return InvalidArgumentError("samples: has " + std::to_string(s.size()) +
                                " chunks, at most N = " + std::to_string(math::kMaxSamples) +
                                " are accepted");
  }
  std::vector<math::Chunk> samples;
  for (size_t n = 0; n < s.size(); ++n) {
    HILUMI_ASSIGN_OR_RETURN(math::Chunk c, ParseChunk(s[n], "samples[" + std::to_string(n) + "]"));
    samples.push_back(std::move(c));
  }
  HILUMI_ASSIGN_OR_RETURN(math::EnergyScoreResult es, math::EnergyScore(samples, human, weights));
  json out;
  out["energy_score"] = es.energy_score;
  out["fit_term"] = es.fit_term;
  out["spread_term"] = es.spread_term;
  out["tau_p"] = tau_p;
  out["triggered"] = math::PolicyOodTriggered(es.energy_score, tau_p);
  out["n_samples"] = samples.size();
  out["chunk_length"] = human.size();
  out["weights"] = {{"lambda_p", weights.position},
                    {"lambda_R", weights.rotation},
                    {"lambda_g", weights.gripper}};
  return out;
}

Result<json> ReadJsonFile(const std::string& path) {
  auto text = path == "-" ? ReadStdinBytes(kMaxScoreInputBytes, "--input -")
                          : ReadFileBytes(path, kMaxScoreInputBytes);
  if (!text.ok()) return text.status().WithContext("--input");
  return ParseJson(*text, "--input " + path);
}

Result<json> ScoreEnergyText(std::string_view text, const std::string& name, double tau_p,
                             const math::ChunkWeights& weights) {
  HILUMI_ASSIGN_OR_RETURN(json doc, ParseJson(text, name));
  auto out = ScoreEnergy(doc, tau_p, weights);
  if (!out.ok()) return out.status().WithContext(name);
  return out;
}

}  // namespace hilumi::cli
