// Factories of the built-in backends, for the registry (backend_registry.cc).
// Each takes the `backend:` map of the server config (null = defaults) and
// refuses an unknown key or a bad value with INVALID_ARGUMENT naming it.
#ifndef HILUMI_INFERENCE_SRC_BACKENDS_H_
#define HILUMI_INFERENCE_SRC_BACKENDS_H_

#include <yaml-cpp/yaml.h>

#include <memory>

#include "hilumi/inference/backend.h"

namespace hilumi::inference::internal {

Result<std::unique_ptr<Backend>> CreateSyntheticBackend(const YAML::Node& config);
Result<std::unique_ptr<Backend>> CreateReferenceBackend(const YAML::Node& config);
Result<std::unique_ptr<Backend>> CreateOnnxBackend(const YAML::Node& config);
// hilumi/inference/openpi_backend.h documents its config.
Result<std::unique_ptr<Backend>> CreateOpenpiBackend(const YAML::Node& config);

}  // namespace hilumi::inference::internal

#endif  // HILUMI_INFERENCE_SRC_BACKENDS_H_
