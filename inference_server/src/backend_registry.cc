// CreateBackend(): the one place that knows every backend by name.
#include <functional>
#include <string>
#include <vector>

#include "backends.h"
#include "hilumi/inference/backend.h"

namespace hilumi::inference {
namespace {

struct Entry {
  const char* name;
  std::function<Result<std::unique_ptr<Backend>>(const YAML::Node&)> create;
};

const std::vector<Entry>& Registry() {
  static const std::vector<Entry> entries = {
      {"onnx", internal::CreateOnnxBackend},
      {"reference", internal::CreateReferenceBackend},
      {"openpi", internal::CreateOpenpiBackend},
      {"synthetic", internal::CreateSyntheticBackend},
  };
  return entries;
}

}  // namespace

std::vector<std::string> BackendNames() {
  std::vector<std::string> names;
  for (const Entry& e : Registry()) names.emplace_back(e.name);
  return names;
}

Result<std::unique_ptr<Backend>> CreateBackend(const std::string& name, const YAML::Node& config) {
  for (const Entry& e : Registry()) {
    if (name != e.name) continue;
    if (config && !config.IsNull() && !config.IsMap()) {
      return InvalidArgumentError("backend " + name + ": its config must be a map");
    }
    try {
      return e.create(config);
    } catch (const YAML::Exception& ex) {
      return InvalidArgumentError("backend " + name + " config: " + ex.what());
    }
  }
  std::string known;
  for (const std::string& n : BackendNames()) known += (known.empty() ? "" : ", ") + n;
  return InvalidArgumentError("unknown backend '" + name + "' (known: " + known + ")");
}

}  // namespace hilumi::inference
