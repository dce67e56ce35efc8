#include "hilumi/trainer_bridge/config.h"

#include <filesystem>

#include "hilumi/base/file_util.h"
#include "hilumi/config/yaml.h"

namespace hilumi::trainer_bridge {

namespace fs = std::filesystem;

namespace {

std::string Resolve(const fs::path& base, const std::string& p) {
  if (p.empty() || fs::path(p).is_absolute()) return p;
  return (base / p).lexically_normal().string();
}

}  // namespace

Status ValidateBridgeConfig(const BridgeConfig& c) {
  if (c.task.empty()) return InvalidArgumentError("bridge.task is required (the instruction c)");
  if (c.base_data.empty()) return InvalidArgumentError("bridge.base_data (D_0) is required");
  if (c.work_dir.empty()) return InvalidArgumentError("bridge.work_dir is required");
  if (c.registry.empty()) return InvalidArgumentError("bridge.registry is required");
  if (!(c.alpha >= 0.0 && c.alpha <= 1.0))
    return InvalidArgumentError("training.alpha must be in [0, 1]");
  if (!(c.eta > 0.0 && c.eta <= 1.0)) return InvalidArgumentError("training.eta must be in (0, 1]");
  if (c.horizon_k < 1) return InvalidArgumentError("training.horizon_k must be >= 1");
  if (!(c.tau_p_quantile > 0.0 && c.tau_p_quantile < 1.0)) {
    return InvalidArgumentError("training.tau_p_quantile must be in (0, 1)");
  }
  if (!(c.fixed_tau_p >= 0.0)) return InvalidArgumentError("training.tau_p must be >= 0");
  if (c.positive_tag.empty() || c.negative_tag.empty() || c.positive_tag == c.negative_tag) {
    return InvalidArgumentError("bridge.tags: positive and negative must be two different strings");
  }
  if (c.kind == TrainerKind::kReference) {
    // The reference policy and the stations tag prompts with math::TagPrompt's strings.
    if (c.positive_tag != math::kPositiveTag || c.negative_tag != math::kNegativeTag) {
      return InvalidArgumentError(
          std::string("bridge.tags: the reference trainer is queried with the built-in tags ('") +
          math::kPositiveTag + "', '" + math::kNegativeTag +
          "'); other tags are for an external trainer (kind: command)");
    }
    HILUMI_RETURN_IF_ERROR(models::ValidateAdvantageTrainOptions(c.advantage));
    // Checked one at a time so the message names the key that is wrong.
    if (Status s = models::ValidateLocalCorrection(c.policy.local_neighbours, 1.0); !s.ok()) {
      return InvalidArgumentError("trainer.reference.local_neighbours: " + s.message());
    }
    if (Status s = models::ValidateLocalCorrection(0, c.policy.local_ridge); !s.ok()) {
      return InvalidArgumentError("trainer.reference.local_ridge: " + s.message());
    }
  } else {
    if (c.command.advantage.empty() || c.command.policy.empty()) {
      return InvalidArgumentError("trainer.command needs both advantage and policy commands");
    }
    if (!(c.fixed_tau_p > 0.0)) {
      return InvalidArgumentError(
          "training.tau_p is required with trainer.kind command: the bridge cannot calibrate "
          "tau_P without the policy in its process (use `hilumi score calibrate` or the "
          "openpi server's ES on held-out base data)");
    }
    if (c.command.time_limit_s < 1) {
      return InvalidArgumentError("trainer.command.time_limit_s must be >= 1");
    }
  }
  return Status::Ok();
}

Result<BridgeConfig> LoadBridgeConfig(const std::string& path) {
  HILUMI_ASSIGN_OR_RETURN(YAML::Node root, config::LoadFile(path));
  HILUMI_RETURN_IF_ERROR(config::OnlyKeys(root, path, {"bridge", "training", "trainer"}));
  BridgeConfig c;
  const fs::path base = fs::absolute(path).parent_path();
  const YAML::Node b = root["bridge"];
  HILUMI_RETURN_IF_ERROR(config::OnlyKeys(
      b, "bridge",
      {"id", "coordinator_id", "task", "coordinator_data", "base_data", "heldout_data", "work_dir",
       "registry", "admin_token_file", "version_prefix", "backend", "tags"}));
  std::string token_file;
  HILUMI_RETURN_IF_ERROR(config::Get(b, "id", &c.id, "bridge"));
  HILUMI_RETURN_IF_ERROR(config::Get(b, "coordinator_id", &c.coordinator_id, "bridge"));
  HILUMI_RETURN_IF_ERROR(config::Get(b, "task", &c.task, "bridge"));
  HILUMI_RETURN_IF_ERROR(config::Get(b, "coordinator_data", &c.coordinator_data, "bridge"));
  HILUMI_RETURN_IF_ERROR(config::Get(b, "base_data", &c.base_data, "bridge"));
  HILUMI_RETURN_IF_ERROR(config::Get(b, "heldout_data", &c.heldout_data, "bridge"));
  HILUMI_RETURN_IF_ERROR(config::Get(b, "work_dir", &c.work_dir, "bridge"));
  HILUMI_RETURN_IF_ERROR(config::Get(b, "registry", &c.registry, "bridge"));
  HILUMI_RETURN_IF_ERROR(config::Get(b, "admin_token_file", &token_file, "bridge"));
  HILUMI_RETURN_IF_ERROR(config::Get(b, "version_prefix", &c.version_prefix, "bridge"));
  HILUMI_RETURN_IF_ERROR(config::Get(b, "backend", &c.backend, "bridge"));
  const YAML::Node tags = b ? b["tags"] : YAML::Node();
  HILUMI_RETURN_IF_ERROR(config::OnlyKeys(tags, "bridge.tags", {"positive", "negative"}));
  HILUMI_RETURN_IF_ERROR(config::Get(tags, "positive", &c.positive_tag, "bridge.tags"));
  HILUMI_RETURN_IF_ERROR(config::Get(tags, "negative", &c.negative_tag, "bridge.tags"));
  c.coordinator_data = Resolve(base, c.coordinator_data);
  c.base_data = Resolve(base, c.base_data);
  c.heldout_data = Resolve(base, c.heldout_data);
  c.work_dir = Resolve(base, c.work_dir);
  c.registry = Resolve(base, c.registry);
  if (!token_file.empty()) {
    HILUMI_ASSIGN_OR_RETURN(c.admin_token, ReadTokenFile(Resolve(base, token_file)));
  }

  const YAML::Node t = root["training"];
  HILUMI_RETURN_IF_ERROR(config::OnlyKeys(
      t, "training", {"alpha", "eta", "horizon_k", "seed", "plain_bc", "tau_p", "tau_p_quantile"}));
  HILUMI_RETURN_IF_ERROR(config::Get(t, "alpha", &c.alpha, "training"));
  HILUMI_RETURN_IF_ERROR(config::Get(t, "eta", &c.eta, "training"));
  HILUMI_RETURN_IF_ERROR(config::Get(t, "horizon_k", &c.horizon_k, "training"));
  HILUMI_RETURN_IF_ERROR(config::Get(t, "seed", &c.seed, "training"));
  HILUMI_RETURN_IF_ERROR(config::Get(t, "plain_bc", &c.plain_bc, "training"));
  HILUMI_RETURN_IF_ERROR(config::Get(t, "tau_p", &c.fixed_tau_p, "training"));
  HILUMI_RETURN_IF_ERROR(config::Get(t, "tau_p_quantile", &c.tau_p_quantile, "training"));

  const YAML::Node tr = root["trainer"];
  HILUMI_RETURN_IF_ERROR(config::OnlyKeys(tr, "trainer", {"kind", "reference", "command"}));
  std::string kind = "reference";
  HILUMI_RETURN_IF_ERROR(config::Get(tr, "kind", &kind, "trainer"));
  if (kind == "reference") {
    c.kind = TrainerKind::kReference;
  } else if (kind == "command") {
    c.kind = TrainerKind::kCommand;
  } else {
    return InvalidArgumentError("trainer.kind must be reference or command, got '" + kind + "'");
  }
  const YAML::Node r = tr ? tr["reference"] : YAML::Node();
  HILUMI_RETURN_IF_ERROR(
      config::OnlyKeys(r, "trainer.reference",
                       {"advantage_steps", "advantage_batch", "advantage_lr", "hidden",
                        "neighbours", "other_label_weight", "local_neighbours", "local_ridge"}));
  HILUMI_RETURN_IF_ERROR(
      config::Get(r, "advantage_steps", &c.advantage.steps, "trainer.reference"));
  HILUMI_RETURN_IF_ERROR(
      config::Get(r, "advantage_batch", &c.advantage.batch, "trainer.reference"));
  HILUMI_RETURN_IF_ERROR(
      config::Get(r, "advantage_lr", &c.advantage.learning_rate, "trainer.reference"));
  HILUMI_RETURN_IF_ERROR(config::Get(r, "hidden", &c.advantage.hidden, "trainer.reference"));
  HILUMI_RETURN_IF_ERROR(config::Get(r, "neighbours", &c.policy.neighbours, "trainer.reference"));
  HILUMI_RETURN_IF_ERROR(
      config::Get(r, "other_label_weight", &c.policy.other_label_weight, "trainer.reference"));
  HILUMI_RETURN_IF_ERROR(
      config::Get(r, "local_neighbours", &c.policy.local_neighbours, "trainer.reference"));
  HILUMI_RETURN_IF_ERROR(config::Get(r, "local_ridge", &c.policy.local_ridge, "trainer.reference"));
  const YAML::Node cm = tr ? tr["command"] : YAML::Node();
  HILUMI_RETURN_IF_ERROR(
      config::OnlyKeys(cm, "trainer.command",
                       {"advantage", "policy", "time_limit_s", "policy_lr", "advantage_lr",
                        "warmup_steps", "batch", "weight_decay", "steps"}));
  const std::string w = "trainer.command";
  HILUMI_RETURN_IF_ERROR(config::Get(cm, "advantage", &c.command.advantage, w));
  HILUMI_RETURN_IF_ERROR(config::Get(cm, "policy", &c.command.policy, w));
  HILUMI_RETURN_IF_ERROR(config::Get(cm, "time_limit_s", &c.command.time_limit_s, w));
  HILUMI_RETURN_IF_ERROR(config::Get(cm, "policy_lr", &c.command.policy_lr, w));
  HILUMI_RETURN_IF_ERROR(config::Get(cm, "advantage_lr", &c.command.advantage_lr, w));
  HILUMI_RETURN_IF_ERROR(config::Get(cm, "warmup_steps", &c.command.warmup_steps, w));
  HILUMI_RETURN_IF_ERROR(config::Get(cm, "batch", &c.command.batch, w));
  HILUMI_RETURN_IF_ERROR(config::Get(cm, "weight_decay", &c.command.weight_decay, w));
  HILUMI_RETURN_IF_ERROR(config::Get(cm, "steps", &c.command.steps, w));
  HILUMI_RETURN_IF_ERROR(ValidateBridgeConfig(c));
  return c;
}

}  // namespace hilumi::trainer_bridge
