// Strict reading of YAML config files: every component's config (server,
// station, coordinator) goes through these, so a typo in a key or a value of
// the wrong type is an error naming the file position, never a silent default.
//
//   YAML::Node node = ...;
//   HILUMI_RETURN_IF_ERROR(config::OnlyKeys(node, "server", {"capacity", "max_batch"}));
//   HILUMI_RETURN_IF_ERROR(config::Get(node, "capacity", &options.capacity, "server"));
//
// Threading: free functions, no shared state.
#ifndef HILUMI_CONFIG_YAML_H_
#define HILUMI_CONFIG_YAML_H_

#include <yaml-cpp/yaml.h>

#include <cmath>
#include <initializer_list>
#include <limits>
#include <string>
#include <type_traits>

#include "hilumi/base/status.h"

namespace hilumi::config {

// Parses the YAML file at `path` (at most 1 MiB). A missing or unreadable
// file is NOT_FOUND / INVALID_ARGUMENT with the path and the parser's line.
Result<YAML::Node> LoadFile(const std::string& path);
Result<YAML::Node> LoadString(const std::string& text, const std::string& name);

// INVALID_ARGUMENT if `node` (a map, or null) has a key not in `allowed`, or
// is neither a map nor null. `where` names the section in the message.
Status OnlyKeys(const YAML::Node& node, const std::string& where,
                std::initializer_list<const char*> allowed);

// "<where>.<key> (line L)": how messages name a field.
std::string FieldName(const YAML::Node& parent, const std::string& where, const std::string& key);

// Reads `key` of map `node` into `out` if present (absent: `out` keeps its
// default). Integers must be whole and in range of T, doubles finite, bools
// true/false. INVALID_ARGUMENT names the field and what was expected.
template <typename T>
Status Get(const YAML::Node& node, const std::string& key, T* out, const std::string& where) {
  if (!node || node.IsNull()) return Status::Ok();
  const YAML::Node value = node[key];
  if (!value) return Status::Ok();
  const std::string field = FieldName(node, where, key);
  if (!value.IsScalar()) return InvalidArgumentError(field + " must be a single value");
  try {
    if constexpr (std::is_same_v<T, bool>) {
      *out = value.as<bool>();
    } else if constexpr (std::is_integral_v<T>) {
      // Through long double so that 1.5 and -1 are refused, not truncated or wrapped.
      const long double v = value.as<long double>();
      if (!(v == std::floor(v)) || v < static_cast<long double>(std::numeric_limits<T>::min()) ||
          v > static_cast<long double>(std::numeric_limits<T>::max())) {
        return InvalidArgumentError(field + " must be a whole number in " +
                                    std::to_string(std::numeric_limits<T>::min()) + ".." +
                                    std::to_string(std::numeric_limits<T>::max()) + ", got '" +
                                    value.Scalar() + "'");
      }
      *out = static_cast<T>(v);
    } else if constexpr (std::is_floating_point_v<T>) {
      const double v = value.as<double>();
      if (!std::isfinite(v)) {
        return InvalidArgumentError(field + " must be a finite number, got '" + value.Scalar() +
                                    "'");
      }
      *out = static_cast<T>(v);
    } else {
      *out = value.as<T>();
    }
  } catch (const YAML::Exception&) {
    return InvalidArgumentError(field + ": cannot read '" + value.Scalar() + "' as the expected " +
                                (std::is_same_v<T, bool>   ? "true/false"
                                 : std::is_arithmetic_v<T> ? "number"
                                                           : "value"));
  }
  return Status::Ok();
}

}  // namespace hilumi::config

#endif  // HILUMI_CONFIG_YAML_H_
