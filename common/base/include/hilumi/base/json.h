// Strict JSON parsing for every JSON document hilumi reads from outside
// (score inputs, manifests, model headers).
//
// nlohmann::json::parse() alone keeps the last of two equal keys, throws an
// out_of_range exception for numbers beyond the double range (1e400), and
// nests as deep as the input does. ParseJson() returns a Status instead:
//   - syntax errors, with nlohmann's byte position;
//   - a key that appears twice in one object, named with its JSON path;
//   - a number that does not fit a double, named with its text;
//   - nesting deeper than max_depth.
// Input size is the caller's to bound (read it with ReadFileBytes()).
// Threading: a pure function.
#ifndef HILUMI_BASE_JSON_H_
#define HILUMI_BASE_JSON_H_

#include <cstddef>
#include <nlohmann/json.hpp>
#include <string>
#include <string_view>

#include "hilumi/base/status.h"

namespace hilumi {

inline constexpr size_t kDefaultMaxJsonDepth = 64;

// Parses `text`; errors are INVALID_ARGUMENT and start with `name` (e.g. a file path).
Result<nlohmann::json> ParseJson(std::string_view text, const std::string& name,
                                 size_t max_depth = kDefaultMaxJsonDepth);

}  // namespace hilumi

#endif  // HILUMI_BASE_JSON_H_
